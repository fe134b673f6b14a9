"""Camera-track <-> phone matching over time (ViTag-style windows, plus memory).

Every frame, `PhoneMatcher.update`:
1. turns the tracks' layouts into ranges from the FTM receiver and ground-plane positions
   (trackfuse.geometry; only frames the camera saw count as evidence),
2. computes the cost terms of association.costs for all track x phone pairs at once over the
   last `window_frames` frames (range vs FTM, starts/stops vs gait energy, turns vs the
   phone's heading change, RSSI vs range) and over `bias_window_s` (systematic range
   offset), and combines them into a log-likelihood-ratio score per pair,
3. explains away: a pair's score is reduced by a fraction of its best rival's (another
   track for the phone, another phone for the track), so a passer-by who fits no better than
   the owner gains little, then adds the result to a decaying evidence total,
4. assigns phones to tracks by one Hungarian assignment (association.assignment) over the
   evidence, where leaving a track or a phone unmatched has an explicit cost (passers-by have
   no phone; a hidden person's phone has no track), an established pair gets a hysteresis
   bonus, a pair whose current window is clearly wrong is gated out, and a track that
   vanished while holding a phone keeps a claim on it (its evidence decaying) until another
   track out-evidences it: a hidden person's phone is not handed to the next lookalike.

`reidentify` answers, for tracks that just started, whether their evidence points to a phone
whose previous track was lost; such a new track is the old one coming back, whatever the
length of the occlusion (claims and lost owners are kept for `forget_after_s`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse import geometry as geo
from trackfuse.association import calibration
from trackfuse.association import costs as C
from trackfuse.association import imu_features as imf
from trackfuse.association.assignment import linear_assignment
from trackfuse.channels import N_FTM, N_IMU
from trackfuse.config import Config, bounded
from trackfuse.types import PhoneFrame, State

if TYPE_CHECKING:  # the tracker imports this package: no runtime import back
    from trackfuse.tracker import ReidCandidates, TrackSnapshot

F64 = NDArray[np.float64]


@runtime_checkable
class LearnedCost(Protocol):
    """A learned track-phone cost over one window (association.xtranslator.XTranslatorCost).

    `window_cost(window)` gets the matcher's buffered history, H frames ending now:
    "times" (H,) s, "track_range" (N, H) m, "track_pos" (N, H, 2) ground-plane m (NaN where
    the track was not seen), "imu" (P, H, 19), "ftm" (P, H, 2) m, "rssi" (P, H) dBm,
    "wifi_age" (P, H) s, and "window_frames" W (the evidence window is the last W frames;
    earlier ones serve as motion baselines); it returns a `TermCost` (N, P) over the window
    (cost NaN / count 0: no evidence).
    """

    def window_cost(self, window: Mapping[str, F64]) -> C.TermCost: ...


#: the least value of a field that must be > 0
_POS = 1e-9


def window_frames_at(frames_at_10hz: int, frame_rate: float) -> int:
    """A count of frames at 10 Hz (the matcher's window, the gate's evidence) as frames at
    `frame_rate`, the same seconds: round(n x rate / 10), at least 1 (n itself at 10 Hz)."""
    return max(1, int(round(frames_at_10hz * float(frame_rate) / 10.0)))


@dataclass(frozen=True, kw_only=True)
class MatcherConfig(Config):
    """Phone matcher settings.

    Attributes:
        window_frames: W, frames per cost window at 10 Hz (ViTag uses 10): the window is
            W / 10 seconds at any frame rate (round(W x rate / 10) frames). Longer windows
            separate people at similar ranges better but follow changes of owner later.
        evidence_half_life_s: seconds for a pair's accumulated evidence to halve. Longer
            resists noisy windows and occlusions better, but a wrong early match takes longer
            to undo. 0 makes every frame's decision from its window alone (ViTag): the
            evidence is then the window's total score (set accept_score and hysteresis to 0
            for ViTag's plain per-window Hungarian).
        accept_score: evidence (log-likelihood-ratio units, about one good frame each) a new
            pair needs; this is the cost of leaving a track or phone unmatched. Raising it
            gives fewer wrong matches and a later first match.
        hysteresis: evidence bonus for the pair already matched; another track must beat it
            by this much to take the phone. Raising it means fewer flips, slower correction.
        gate_cost: a pair whose current window's mean range loss exceeds this (with at least
            `gate_min_frames` frames of range evidence; 3.0 is about 4.4 sigma with the
            default loss scale) may not pair this frame, whatever its history. Lowering it
            releases wrong pairs (a tracker's identity swap) faster but lets noise break
            true ones.
        gate_min_frames: see gate_cost (frames at 10 Hz, scaled to the frame rate like W).
        reid_score: evidence a new track needs for `reidentify` to hand it a lost track's id.
            Lower re-identifies returning people sooner online, and more often as a stranger
            who fits the phone for a second or two: at 3, 38 of 77 re-identifications on
            simulated tune scenes joined two different people (`trackfuse.metrics.joins`);
            at 20 (chosen there) 1 of 7, and the offline phone paths join the rest
            (docs/phone-identity.md, "Joins").
        distinct_margin: a new pair must lead the runner-up track for that phone, and the
            runner-up phone for that track, by this much evidence. Raising it avoids coin-flip
            matches among people walking together, at the price of later matches for them.
        competition: in [0, 1]. Each frame, a pair's gain is reduced by this fraction of the
            best rival's score (another track for the phone, another phone for the track):
            explaining away. At 1, a passer-by who fits no better than the phone's owner gains
            nothing (few wrong matches, few matches in crowds); at 0 every pair scores on its
            own (ViTag-like).
        motion_window_s: seconds for gait energy, the ground-speed baseline and the heading
            change lag (about two steps).
        weight_range, weight_bias, weight_motion, weight_turn, weight_rssi: relative term
            weights (0 switches a term off).
        bias_window_s: seconds over which the range-bias term averages (at least the
            window): longer separates people at similar ranges better and follows a change of
            owner later. Its evidence is scaled to that of one W-frame window.
        receiver_height_m: height of the FTM receiver above the ground when it is not at the
            camera centre but on its vertical (needs the camera height); None: at the camera.
        range_loss_scale: Cauchy scale of the range residual (in standard deviations); smaller
            punishes moderate range disagreement harder (separates crowds better) and trusts
            the reported FTM std more.
        null_range: range loss at which a frame favours neither "same person" nor "someone
            else"; lowering it demands closer range agreement before a pair gains evidence.
        forget_after_s: buffers and evidence of tracks and phones unseen this long are dropped
            (lost-track memory for re-identification is kept separately).
        weight_learned: weight of the learned X-Translator distance (association.xtranslator);
            used only when the matcher is given a `learned_cost`. 0 switches it off.
        null_learned: learned distance at which a window favours neither hypothesis (the
            distance is scaled so that 1 is about the midpoint between owners and others).
        nlos_excess_m: extra FTM std (m, in quadrature) when the FTM range is longer than
            the track's (a blocked line of sight lengthens FTM): `costs.range_cost`.
            Raising it tolerates more blocking and tells a nearer lookalike from the owner
            less well (on the simulator's train split, 1.5 m -> 0.75 m together with
            nlos_bias_m 2.0 -> 0.25 m raised IDP from 0.895 to 0.928 on campus and from 0.759
            to 0.845 on crowd; 0 / 0.5 was slightly better still, but assumes no blocking).
        nlos_bias_m: systematic FTM lengthening (m) the range-bias term tolerates
            (`costs.range_bias_cost`); the same trade-off over the bias window.
        ftm_offset_range_m: (lo, hi) metres: the phones' FTM ranging may carry an unknown
            constant offset in this interval (uncalibrated Android phones range 1.5-2.5 m
            long); the range terms remove it per pair (`association.calibration`) and each
            phone's interval narrows to its online estimate +- `offset_half_width_m` once it
            has held one track for `offset_min_s`. None: offsets are 0 (as before).
        depth_rel_std_per_m: the camera range's relative std grows by this per metre
            (`RangeCostConfig.track_rel_std_per_m`).
        birth_range_sigmas: for `birth_support`, how close (in combined standard deviations)
            a free phone's FTM range must be to a low-scored detection's range to vouch for a
            new track there. Raising it vouches for more detections (more partly visible
            people tracked again sooner, more clutter tracked at a phone's range).
    """

    window_frames: int = bounded(10, 1, 1000, "frames per cost window", integer=True)
    evidence_half_life_s: float = bounded(10.0, 0.0, 1e9, "evidence half-life, s")
    accept_score: float = bounded(3.0, 0.0, 1e9, "evidence a new pair needs")
    hysteresis: float = bounded(1.0, 0.0, 1e9, "evidence bonus of the current pair")
    gate_cost: float = bounded(3.0, _POS, 1e9, "window range loss that gates a pair out")
    gate_min_frames: int = bounded(3, 1, 10**9, "range frames the gate needs", integer=True)
    reid_score: float = bounded(20.0, 0.0, 1e9, "evidence a re-identification needs")
    distinct_margin: float = bounded(0.0, 0.0, 1e9, "lead over the runner-up")
    competition: float = bounded(0.85, 0.0, 1.0, "fraction of the best rival's score removed")
    motion_window_s: float = bounded(1.0, _POS, 1e9, "gait / turn window, s")
    weight_range: float = bounded(C.DEFAULT_WEIGHTS["range"], 0.0, 1e6, "term weight")
    weight_bias: float = bounded(C.DEFAULT_WEIGHTS["bias"], 0.0, 1e6, "term weight")
    bias_window_s: float = bounded(5.0, _POS, 1e9, "range-bias window, s")
    weight_motion: float = bounded(C.DEFAULT_WEIGHTS["motion"], 0.0, 1e6, "term weight")
    weight_turn: float = bounded(C.DEFAULT_WEIGHTS["turn"], 0.0, 1e6, "term weight")
    weight_rssi: float = bounded(C.DEFAULT_WEIGHTS["rssi"], 0.0, 1e6, "term weight")
    receiver_height_m: float | None = None
    range_loss_scale: float = bounded(1.0, _POS, 1e9, "Cauchy scale of the range term")
    null_range: float = bounded(C.NULL_COSTS["range"], _POS, 1e9, "range loss of no evidence")
    forget_after_s: float = bounded(600.0, _POS, 1e9, "memory of unseen tracks and phones, s")
    weight_learned: float = bounded(0.0, 0.0, 1e6, "term weight")
    nlos_excess_m: float = bounded(0.75, 0.0, 1e6, "extra std of a longer FTM range, m")
    nlos_bias_m: float = bounded(0.25, 0.0, 1e6, "tolerated mean FTM lengthening, m")
    null_learned: float = bounded(
        C.NULL_COSTS["learned"], _POS, 1e9, "learned distance of no evidence"
    )
    birth_range_sigmas: float = bounded(1.5, _POS, 1e9, "range agreement that vouches, sigma")
    ftm_offset_range_m: tuple[float, float] | None = None
    offset_min_s: float = bounded(8.0, 0.0, 1e9, "matched seconds before a phone's offset is known")
    offset_half_width_m: float = bounded(0.5, 0.0, 1e6, "half width of a known offset, m")
    depth_rel_std_per_m: float = bounded(0.0, 0.0, 1.0, "growth of the relative depth std / m")

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        o = self.ftm_offset_range_m
        if o is not None:
            if len(o) != 2 or not all(math.isfinite(float(v)) for v in o) or not o[0] <= o[1]:
                raise ValueError(
                    f"MatcherConfig.ftm_offset_range_m must be (lo, hi) with lo <= hi, got {o}"
                )
            object.__setattr__(self, "ftm_offset_range_m", (float(o[0]), float(o[1])))
        if self.receiver_height_m is not None and not (
            math.isfinite(self.receiver_height_m) and self.receiver_height_m >= 0
        ):
            raise ValueError(
                f"MatcherConfig.receiver_height_m must be >= 0 or None, "
                f"got {self.receiver_height_m}"
            )

    @property
    def weights(self) -> dict[str, float]:
        return {
            "range": self.weight_range,
            "bias": self.weight_bias,
            "motion": self.weight_motion,
            "turn": self.weight_turn,
            "rssi": self.weight_rssi,
            "learned": self.weight_learned,
        }


#: MatcherConfig overrides for phones whose FTM may read a constant offset (Android RTT
#: without a per-device calibration reads 1.5-2.5 m long, trackfuse.sim.ftm_error): the
#: offset's prior interval and the camera range std's growth with distance, chosen on the
#: real-trajectory corpus' tune split (docs/phone-identity.md). `trackfuse track
#: --uncalibrated-phones` applies them.
UNCALIBRATED_PHONES: dict[str, object] = {
    "ftm_offset_range_m": (-0.3, 3.0),
    "depth_rel_std_per_m": 0.005,
}


def range_cost_configs(cfg: MatcherConfig) -> tuple[C.RangeCostConfig, C.RangeCostConfig]:
    """The `costs.RangeCostConfig` of the range term and of the range-bias term for matcher
    settings `cfg`: the range term with `range_loss_scale` and `nlos_excess_m`, the bias term
    with `nlos_bias_m` (and the default loss scale)."""
    g = cfg.depth_rel_std_per_m
    return (
        C.RangeCostConfig(
            loss_scale=cfg.range_loss_scale, nlos_excess_m=cfg.nlos_excess_m, track_rel_std_per_m=g
        ),
        C.RangeCostConfig(nlos_bias_m=cfg.nlos_bias_m, track_rel_std_per_m=g),
    )


def phone_frame_from_arrays(
    t: float,
    ids: ArrayLike,
    imu: ArrayLike,
    ftm: ArrayLike,
    rssi: ArrayLike,
    wifi_age: ArrayLike | None = None,
) -> PhoneFrame:
    """Build a PhoneFrame from raw per-reading arrays, merging duplicate phone ids.

    PhoneFrame rejects duplicate ids; raw feeds can repeat a phone within one frame. Rows of
    one id are merged by the NaN-ignoring mean of each channel (the smallest age for
    `wifi_age`), with a warning naming the ids.

    Args:
        t: seconds. ids (R,), imu (R, 19), ftm (R, 2), rssi (R,), wifi_age (R,) or None.
    """
    ids_a = np.asarray(ids, dtype=str).reshape(-1)
    r = len(ids_a)
    imu_a = np.asarray(imu, dtype=np.float64).reshape(r, N_IMU)
    ftm_a = np.asarray(ftm, dtype=np.float64).reshape(r, N_FTM)
    rssi_a = np.asarray(rssi, dtype=np.float64).reshape(r)
    age_a = np.zeros(r) if wifi_age is None else np.asarray(wifi_age, dtype=np.float64).reshape(r)
    uniq, inverse, counts = np.unique(ids_a, return_inverse=True, return_counts=True)
    if len(uniq) == r:
        return PhoneFrame(t, ids_a, imu_a, ftm_a, rssi_a, age_a)
    warnings.warn(
        f"duplicate phone ids in one frame at t={t:g}: {uniq[counts > 1].tolist()}; "
        "merging their readings by the mean",
        stacklevel=2,
    )
    vals = np.concatenate([imu_a, ftm_a, rssi_a[:, None]], axis=1)
    ok = np.isfinite(vals)
    s = np.zeros((len(uniq), vals.shape[1]))
    n = np.zeros_like(s)
    np.add.at(s, inverse, np.where(ok, vals, 0.0))
    np.add.at(n, inverse, ok)
    with np.errstate(invalid="ignore", divide="ignore"):
        merged = np.where(n > 0, s / np.maximum(n, 1), np.nan)
    age = np.full(len(uniq), np.inf)
    np.minimum.at(age, inverse, np.where(np.isfinite(age_a), age_a, np.inf))
    age[~np.isfinite(age)] = np.nan
    return PhoneFrame(
        t, uniq, merged[:, :N_IMU], merged[:, N_IMU : N_IMU + N_FTM], merged[:, -1], age
    )


class _Ring:
    """Per-id ring buffers of H frames: `values[name]` is (H, *shape), `stamp` (H,) the frame
    counter each slot holds (-1 = empty)."""

    def __init__(self, history: int, fields: dict[str, tuple[int, ...]]) -> None:
        self.history = history
        self.stamp = np.full(history, -1, dtype=np.int64)
        self.values = {k: np.full((history, *s), np.nan) for k, s in fields.items()}
        self.last_seen = -1

    def put(self, counter: int, **vals: ArrayLike) -> None:
        slot = counter % self.history
        self.stamp[slot] = counter
        for k, v in vals.items():
            self.values[k][slot] = v
        self.last_seen = counter

    def gather(self, counters: NDArray[np.int64], name: str) -> F64:
        """Values at frame `counters` (T,) -> (T, *shape), NaN where not stored."""
        slots = counters % self.history
        out = self.values[name][slots].copy()
        missing = self.stamp[slots] != counters
        out[missing] = np.nan
        return out


class PhoneMatcher:
    """Matches camera tracks to phones, frame by frame, and re-identifies returning tracks.

    Implements the tracker's `trackfuse.tracker.IdentityHook` (`on_frame`, `reidentify`);
    `update` and `reidentify_ids` are the same on plain arrays.

    Args:
        config: MatcherConfig.
        camera: pinhole intrinsics (`trackfuse.io.datasets.CameraModel` or any object with fx,
            fy, cx, cy and optionally height_m, pitch_deg); None uses the default camera for
            `image_size` and warns once.
        image_size: (width, height) pixels.
        frame_rate: frames per second (converts the config's seconds into frames).
        learned_cost: optional learned cost term (`association.xtranslator.XTranslatorCost`,
            or anything with `window_cost(window: dict[str, ndarray]) -> TermCost`), weighed
            by `config.weight_learned`.
    """

    def __init__(
        self,
        config: MatcherConfig | None = None,
        *,
        camera: geo.CameraLike | None = None,
        image_size: tuple[float, float] = (1280.0, 720.0),
        frame_rate: float = 10.0,
        learned_cost: LearnedCost | None = None,
    ) -> None:
        if not (math.isfinite(frame_rate) and frame_rate > 0):
            raise ValueError(f"frame_rate must be positive, got {frame_rate}")
        self.config = config or MatcherConfig()
        self.camera = geo.resolve_camera(camera, image_size)
        self.frame_rate = float(frame_rate)
        self.learned_cost = learned_cost
        cfg = self.config
        self._motion_frames = max(2, round(cfg.motion_window_s * frame_rate))
        # the window and the gate's evidence in seconds (their counts are 10 Hz frames)
        self._window = window_frames_at(cfg.window_frames, frame_rate)
        self._gate_min = window_frames_at(cfg.gate_min_frames, frame_rate)
        self._bias_frames = max(self._window, round(cfg.bias_window_s * frame_rate))
        self._history = max(self._window + 2 * self._motion_frames, self._bias_frames) + 1
        hl = cfg.evidence_half_life_s * frame_rate
        self._decay = 0.0 if hl == 0 else 0.5 ** (1.0 / hl)
        self._forget_frames = max(self._history, round(cfg.forget_after_s * frame_rate))
        self._range_cfg, self._bias_cfg = range_cost_configs(cfg)
        self._counter = -1
        self._times = np.full(self._history, np.nan)
        self._tracks: dict[int, _Ring] = {}
        self._phones: dict[str, _Ring] = {}
        self._evidence: dict[int, dict[str, float]] = {}
        self._assignment: dict[int, str] = {}  # track id -> phone id (current)
        self._owner_of_phone: dict[str, int] = {}  # phone id -> last track it was matched to
        self._released_by: dict[str, int] = {}  # phone id -> last track that vanished holding it
        # Tracks that vanished while holding a phone keep their claim (with decaying evidence)
        # until another track out-evidences them: a hidden person's phone is not up for grabs.
        self._absent_holders: dict[int, str] = {}
        self._range_term: C.TermCost | None = None  # this frame's range term (for the gate)
        self._last_t: float | None = None
        self._observed: set[int] = set()  # tracks observed in the last update
        self._offsets = (
            None
            if cfg.ftm_offset_range_m is None
            else calibration.OffsetEstimator(
                cfg.ftm_offset_range_m, min_s=cfg.offset_min_s,
                half_width_m=cfg.offset_half_width_m,
            )
        )  # fmt: skip

    # -- public ---------------------------------------------------------------------------
    @property
    def assignment(self) -> dict[int, str]:
        """Current track id -> phone id."""
        return dict(self._assignment)

    def evidence(self, track_id: int, phone_id: str) -> float:
        """Accumulated log-likelihood-ratio evidence of one pair (0 where none)."""
        return self._evidence.get(int(track_id), {}).get(str(phone_id), 0.0)

    def evidence_of(self, track_id: int) -> dict[str, float]:
        """Every phone's accumulated evidence for one track ({} where none)."""
        return dict(self._evidence.get(int(track_id), {}))

    def last_owner(self, phone_id: str) -> int | None:
        """The track id the phone was last matched to, or None."""
        return self._owner_of_phone.get(str(phone_id))

    def update(
        self,
        t: float,
        track_ids: ArrayLike,
        layouts: ArrayLike,
        states: ArrayLike | None = None,
        phones: PhoneFrame | None = None,
    ) -> dict[int, str]:
        """Take one frame and return the current assignment track id -> phone id.

        Args:
            t: frame time, seconds (increasing).
            track_ids: (K,) ids of the tracks alive this frame (observed or hidden).
            layouts: (K, 5) [cx, cy, w, h, depth] pixels and metres (depth NaN where
                unknown; the ground plane stands in when the camera height is known).
            states: (K,) `State` codes; only OBSERVED frames give evidence. None = all observed.
            phones: this frame's readings, or None when no phone reported.
        Returns:
            {track_id: phone_id} for the matched tracks (each phone at most once).
        """
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        k = len(ids)
        lay = np.asarray(layouts, dtype=np.float64)
        if lay.size == 0:
            lay = lay.reshape(0, 5)
        if lay.shape != (k, 5):
            raise ValueError(
                f"layouts must have shape ({k}, 5) to match track_ids, got {lay.shape}"
            )
        if len(set(ids.tolist())) != k:
            raise ValueError(f"track_ids must be unique, got {ids.tolist()}")
        st = (
            np.full(k, State.OBSERVED, dtype=np.int64)
            if states is None
            else np.asarray(states, dtype=np.int64).reshape(-1)
        )
        if len(st) != k:
            raise ValueError(f"states must have shape ({k},), got {st.shape}")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if self._last_t is not None and t <= self._last_t:
            raise ValueError(f"frame times must increase: got t={t} after {self._last_t}")
        if phones is not None and not isinstance(phones, PhoneFrame):
            raise TypeError(
                "phones must be a PhoneFrame or None (build one from raw arrays with "
                "phone_frame_from_arrays)"
            )
        self._last_t = float(t)
        self._counter += 1
        n_frame = self._counter
        self._times[n_frame % self._history] = t

        # 1. geometry of what the camera saw this frame
        seen = st == State.OBSERVED
        rng = np.where(
            seen, geo.track_range(lay, self.camera, self.config.receiver_height_m), np.nan
        )
        pos = geo.ground_positions(lay, self.camera)
        pos[~seen] = np.nan
        for i, tid in enumerate(ids.tolist()):
            ring = self._tracks.get(tid)
            if ring is None:
                ring = self._tracks[tid] = _Ring(self._history, {"range": (), "pos": (2,)})
            ring.put(n_frame, range=rng[i], pos=pos[i])
        if phones is not None:
            for j, pid in enumerate(phones.ids.tolist()):
                ring = self._phones.get(pid)
                if ring is None:
                    ring = self._phones[pid] = _Ring(
                        self._history, {"imu": (N_IMU,), "ftm": (N_FTM,), "rssi": (), "age": ()}
                    )
                ring.put(
                    n_frame,
                    imu=phones.imu[j],
                    ftm=phones.ftm[j],
                    rssi=phones.rssi[j],
                    age=phones.wifi_age[j],
                )
        self._forget(n_frame, set(ids.tolist()))

        # 2. windowed costs for all pairs
        phone_ids = [p for p, r in self._phones.items() if n_frame - r.last_seen < self._history]
        combined = self._window_costs(ids, phone_ids, n_frame)

        # 3. decaying evidence
        # In units of "good frames at 10 fps", so the thresholds mean the same time at any
        # frame rate (a 30 Hz frame is a third of one). With memory, each frame adds its
        # window's mean score; without (half-life 0), the evidence is the window's total.
        w = self._window
        scale = 10.0 / self.frame_rate
        score = None
        if combined is not None:
            score = combined.score * scale * (1.0 if self._decay == 0.0 else 1.0 / w)
            if self.config.competition > 0:
                # explaining away: a pair's gain is reduced by the best alternative for its
                # phone (another track) and for its track (another phone)
                pos = np.maximum(score, 0.0)
                rival = np.maximum(_runner_up(pos, axis=0), _runner_up(pos, axis=1))
                has = combined.evidence > 0  # no evidence stays no evidence
                score = np.where(has, score - self.config.competition * rival, 0.0)
        for tid, pid in list(self._absent_holders.items()):
            ev = self._evidence.get(tid, {})
            if pid in ev:
                ev[pid] *= self._decay
            if ev.get(pid, 0.0) + self.config.hysteresis < self.config.accept_score:
                del self._absent_holders[tid]  # too old a claim: the phone is free
                self._released_by[pid] = tid
        for i, tid in enumerate(ids.tolist()):
            ev = self._evidence.setdefault(tid, {})
            for pid in list(ev):
                ev[pid] *= self._decay
            if score is not None:
                for j, pid in enumerate(phone_ids):
                    ev[pid] = ev.get(pid, 0.0) + float(score[i, j])
        # 4. assignment
        self._assign(ids, phone_ids, combined)
        self._observed = set(ids[seen].tolist())
        if self._offsets is not None and phones is not None:
            calibration.learn_offsets(self._offsets, self._assignment, ids, rng, phones,
                                      float(t), 1.0 / self.frame_rate)  # fmt: skip
        return self.assignment

    def reidentify_ids(
        self, new_track_ids: Sequence[int], lost_track_ids: Sequence[int]
    ) -> dict[int, int]:
        """Which new tracks are lost tracks coming back, judged by their phones.

        A new track n takes the id of a lost track l when the phone that l held when it was
        lost (or still holds, if the caller keeps l alive while hidden) is n's phone: the one
        the joint assignment gave n, else n's best-supported phone that no other live track
        holds; n's evidence for it must be at least `reid_score`. Pairs are chosen
        by one assignment over the evidence, so each lost id goes to at most one new track.
        The matcher adopts the answer: n's history and evidence are moved to l, and the phone
        is matched to l; call `update` with the old id from then on.

        Args:
            new_track_ids: ids of tracks that started recently.
            lost_track_ids: ids of tracks that are lost (no longer tracked by the camera).
        Returns:
            {new_id: old_id}.
        """
        out = self._reid_pairs([int(x) for x in new_track_ids], [int(x) for x in lost_track_ids])
        for n, old in out.items():
            self._rename(n, old)
        return out

    def _reid_pairs(
        self, new: list[int], lost: list[int], allowed: NDArray[np.bool_] | None = None
    ) -> dict[int, int]:
        """reidentify_ids without adopting the answer; `allowed` (len(new), len(lost)) masks
        pairs the caller forbids."""
        if not new or not lost:
            return {}
        lost_set = set(lost)
        phone_of_lost: dict[int, str] = {}
        for pid, owner in self._released_by.items():
            if owner in lost_set:
                phone_of_lost[owner] = pid
        holders = {**self._absent_holders, **self._assignment}
        for tid, pid in holders.items():  # lost but still holding its phone
            if tid in lost_set:
                phone_of_lost[tid] = pid
        held = {pid: tid for tid, pid in holders.items()}
        cost = np.full((len(new), len(lost)), np.nan)
        for a, n in enumerate(new):
            ev = self._evidence.get(n, {})
            # the new track's phone: the one the joint assignment gave it, else its best phone
            # that no other live track holds
            pid_n = self._assignment.get(n)
            if pid_n is None:
                free = {
                    p: e for p, e in ev.items() if held.get(p) in (None, n) or held[p] in lost_set
                }
                pid_n = max(free, key=free.get) if free else None
            if pid_n is None or ev.get(pid_n, 0.0) < self.config.reid_score:
                continue
            for b, old in enumerate(lost):
                if old != n and phone_of_lost.get(old) == pid_n:
                    cost[a, b] = -ev[pid_n]
        if allowed is not None:
            cost[~allowed] = np.nan
        matches, _, _ = linear_assignment(cost)
        return {new[a]: lost[b] for a, b in matches.tolist()}

    # -- trackfuse.tracker.IdentityHook ----------------------------------------------------
    def on_frame(
        self, snapshot: TrackSnapshot, phones: PhoneFrame | None
    ) -> Mapping[int, str | None] | None:
        """The tracker's per-frame call: `update` on the snapshot's tracks (tentative, tracked
        and lost; only observed ones give evidence), returning the tracks whose phone changed
        ({track_id: phone_id}, None where a track lost its phone), or None when none did."""
        assignment = self.update(
            snapshot.t, snapshot.ids, snapshot.layouts, snapshot.states, phones
        )
        changes: dict[int, str | None] = {}
        for tid, had in zip(snapshot.ids.tolist(), snapshot.phone_ids.tolist()):
            now = assignment.get(int(tid))
            if (now or "") != (had or ""):
                changes[int(tid)] = now
        return changes or None

    def reidentify(
        self, new_tracks: TrackSnapshot, candidates: ReidCandidates
    ) -> Mapping[int, int]:
        """The tracker's re-identification call: `reidentify_ids` over the young tracks and
        the candidates last seen before each young track was born (the tracker's rule)."""
        if len(new_tracks) == 0 or len(candidates) == 0:
            return {}
        held = set(self._assignment.values()) | set(self._absent_holders.values())
        for pid, tid in zip(candidates.phone_ids.tolist(), candidates.ids.tolist()):
            # the tracker's record of a candidate's phone, where this matcher has none
            if pid and str(pid) not in self._released_by and str(pid) not in held:
                self._released_by[str(pid)] = int(tid)
        new = [int(x) for x in new_tracks.ids.tolist()]
        lost = [int(x) for x in candidates.ids.tolist()]
        allowed = candidates.last_t[None, :] < new_tracks.first_t[:, None]
        out = self._reid_pairs(new, lost, allowed)
        for n, old in out.items():
            self._rename(n, old)
        return out

    def birth_support(
        self, det_layouts: NDArray[np.float64], phones: PhoneFrame | None
    ) -> NDArray[np.bool_] | None:
        """Which candidate detections a free phone vouches for, for the tracker's births.

        A phone is free when no track observed in the last frame holds it: its person is
        hidden, out of view, or not tracked yet. (Only phones matched before was tried: worse
        on the simulated campus, street and crowd scenes, HOTA 0.585 vs 0.593 on campus.) Detection j is vouched for when some free
        phone's FTM range reading of this frame (or its latest within 2 s, aged) agrees with
        the detection's range within `config.birth_range_sigmas` combined standard
        deviations (`_range_z`: the FTM and camera range uncertainties, one-sided NLOS tolerance
        included).

        Args:
            det_layouts: (N, 5) [cx, cy, w, h, depth] px / m of the candidate detections.
            phones: this frame's readings, or None.
        Returns:
            (N,) bool, or None when no phone is free.
        """
        det = np.asarray(det_layouts, dtype=np.float64).reshape(-1, 5)
        if phones is None or len(det) == 0:
            return None
        held = {pid for tid, pid in self._assignment.items() if tid in self._observed}
        col = {p: j for j, p in enumerate(phones.ids.tolist())}
        t = float(phones.t)
        r_cam = geo.track_range(det, self.camera, self.config.receiver_height_m)  # (N,)
        ok = np.isfinite(r_cam) & (r_cam > 0)
        out = np.zeros(len(det), bool)
        k = self.config.birth_range_sigmas
        any_free = False
        for pid in col:
            if pid in held:
                continue
            reading = self._ftm_reading(pid, phones, col, t)
            if reading is None:
                continue
            any_free = True
            with np.errstate(invalid="ignore"):
                out |= ok & (self._range_z(reading, np.where(ok, r_cam, np.nan)) <= k)
        return out if any_free else None

    def _range_z(self, reading: tuple[float, float, float], r_cam: F64) -> F64:
        """|r_ftm - r_cam| / sigma for one phone reading (range m, std m, age s) against
        camera ranges (N,) m (NaN: none -> NaN), with sigma^2 = max(std, 0.3)^2 +
        (0.05 r_cam)^2 + 0.3^2 + (1.4 m/s * age)^2, plus nlos_excess_m^2 when the FTM range
        is the longer (a blocked line of sight only lengthens it)."""
        r_ftm, std, age = reading
        var = (
            max(std, 0.3) ** 2
            + (0.05 * np.nan_to_num(r_cam, nan=0.0)) ** 2
            + 0.3**2
            + (1.4 * age) ** 2
        )  # (N,)
        d = r_ftm - r_cam
        with np.errstate(invalid="ignore"):
            return np.abs(d) / np.sqrt(np.where(d > 0, var + self.config.nlos_excess_m**2, var))

    def _ftm_reading(
        self, pid: str, phones: PhoneFrame | None, col: dict[str, int], t: float
    ) -> tuple[float, float, float] | None:
        """(range m, std m, age s) of phone `pid` at time t: this frame's reading, else the
        latest buffered one within 2 s (its age grown by the time since); None if none."""
        if phones is not None and pid in col:
            j = col[pid]
            r, s = float(phones.ftm[j, 0]), float(phones.ftm[j, 1])
            age = float(phones.wifi_age[j]) if np.isfinite(phones.wifi_age[j]) else 0.0
            if math.isfinite(r) and r >= 0:
                return r, (s if math.isfinite(s) and s > 0 else 1.0), max(age, 0.0)
        ring = self._phones.get(pid)
        if ring is None or self._counter < 0:
            return None
        counters = np.arange(max(0, self._counter - self._history + 1), self._counter + 1)
        ftm = ring.gather(counters, "ftm")
        ok = np.flatnonzero(np.isfinite(ftm[:, 0]) & (np.nan_to_num(ftm[:, 0], nan=-1) >= 0))
        if len(ok) == 0:
            return None
        c = counters[ok[-1]]
        age0 = float(ring.gather(np.array([c]), "age")[0])
        age = (0.0 if not math.isfinite(age0) else max(age0, 0.0)) + (
            t - float(self._times[c % self._history])
        )
        if not (math.isfinite(age) and age <= 2.0):
            return None
        s = float(ftm[ok[-1], 1])
        return float(ftm[ok[-1], 0]), (s if math.isfinite(s) and s > 0 else 1.0), max(age, 0.0)

    # -- internals ------------------------------------------------------------------------
    def _forget(self, n_frame: int, alive: set[int]) -> None:
        for tid in [
            t for t, r in self._tracks.items() if n_frame - r.last_seen > self._forget_frames
        ]:
            del self._tracks[tid]
            self._evidence.pop(tid, None)
        for pid in [
            p for p, r in self._phones.items() if n_frame - r.last_seen > self._forget_frames
        ]:
            del self._phones[pid]
        for tid in [t for t in self._assignment if t not in alive]:
            # the track is gone (hidden, lost or finished): it keeps a claim on its phone
            self._absent_holders[tid] = self._assignment.pop(tid)
        for tid in [t for t in self._absent_holders if t in alive]:
            # back under the same id (the caller re-identified it, or it was only hidden)
            pid = self._absent_holders.pop(tid)
            if pid not in self._assignment.values():
                self._assignment[tid] = pid

    def rename(self, new: int, old: int) -> None:
        """Adopt a re-identification made outside this matcher (`Tracker.relink`): track `new`
        is track `old` from now on; its history, evidence and phone move to `old`."""
        self._rename(int(new), int(old))

    def range_z(
        self, phone_id: str, layouts: NDArray[np.float64], phones: PhoneFrame | None
    ) -> NDArray[np.float64]:
        """How far a phone's FTM range is from each layout's camera range, in combined stds.

        The reading is this frame's, else the phone's latest within 2 s (aged); the phone's
        offset interval (`MatcherConfig.ftm_offset_range_m`, narrowed to its online estimate
        once known; none: 0) is allowed for; the stds are `birth_support`'s.

        Args:
            phone_id: the phone.
            layouts: (N, 5) [cx, cy, w, h, depth] px / m.
            phones: this frame's readings, or None.
        Returns:
            (N,) z (0: within the offset interval), NaN where the phone has no reading or a
            layout no camera range.
        """
        det = np.asarray(layouts, dtype=np.float64).reshape(-1, 5)
        out = np.full(len(det), np.nan)
        if not len(det):
            return out
        col = {p: j for j, p in enumerate(phones.ids.tolist())} if phones is not None else {}
        t = float(phones.t) if phones is not None else float(self._last_t or 0.0)
        reading = self._ftm_reading(str(phone_id), phones, col, t)
        if reading is None:
            return out
        r_cam = geo.track_range(det, self.camera, self.config.receiver_height_m)
        lo, hi = (0.0, 0.0) if self._offsets is None else self._offsets.interval(str(phone_id))
        with np.errstate(invalid="ignore"):
            shifted = r_cam + np.clip(reading[0] - r_cam, lo, hi)
            ok = np.isfinite(r_cam) & (r_cam > 0)
            out[ok] = self._range_z(reading, shifted[ok])
        return out

    def _rename(self, new: int, old: int) -> None:
        if new in self._tracks:
            ring_new = self._tracks.pop(new)
            ring_old = self._tracks.get(old)
            if ring_old is not None:  # per slot, keep whichever holds the later frame
                take_old = ring_old.stamp > ring_new.stamp
                for name, arr in ring_new.values.items():
                    arr[take_old] = ring_old.values[name][take_old]
                ring_new.stamp = np.maximum(ring_new.stamp, ring_old.stamp)
            self._tracks[old] = ring_new
        if new in self._evidence:
            self._evidence[old] = self._evidence.pop(new)
        self._absent_holders.pop(old, None)
        pid = self._assignment.pop(new, None)
        if pid is None:
            ev = self._evidence.get(old, {})
            pid = max(ev, key=ev.get) if ev else None
        if pid is not None:
            for tid in [t for t, p in self._assignment.items() if p == pid]:
                del self._assignment[tid]
            for tid in [t for t, p in self._absent_holders.items() if p == pid]:
                del self._absent_holders[tid]
            self._assignment[old] = pid
            self._owner_of_phone[pid] = old
            if self._released_by.get(pid) == old:
                del self._released_by[pid]

    def _window_costs(
        self, ids: NDArray[np.int64], phone_ids: list[str], n_frame: int
    ) -> C.CombinedCost | None:
        if len(ids) == 0 or not phone_ids:
            return None
        cfg = self.config
        w = self._window
        h = self._history
        counters = np.arange(n_frame - h + 1, n_frame + 1)  # (H,), may start negative
        valid_c = counters >= 0
        times = np.where(valid_c, self._times[counters % h], np.nan)
        # fill the times of frames before the first with extrapolation so shapes stay fixed
        if not valid_c.all():
            dt = 1.0 / self.frame_rate
            first = np.flatnonzero(valid_c)[0]
            times[:first] = times[first] - dt * np.arange(first, 0, -1)
        tr_range = np.stack([self._tracks[t].gather(counters, "range") for t in ids.tolist()])
        tr_pos = np.stack([self._tracks[t].gather(counters, "pos") for t in ids.tolist()])
        ph = [self._phones[p] for p in phone_ids]
        imu = np.stack([r.gather(counters, "imu") for r in ph])  # (P, H, 19)
        ftm = np.stack([r.gather(counters, "ftm") for r in ph])  # (P, H, 2)
        rssi = np.stack([r.gather(counters, "rssi") for r in ph])  # (P, H)
        age = np.stack([r.gather(counters, "age") for r in ph])  # (P, H)

        m = self._motion_frames
        win = slice(h - w, h)
        terms: dict[str, C.TermCost] = {}
        if self._offsets is not None and (cfg.weight_range > 0 or cfg.weight_bias > 0):
            lo, hi = np.array([self._offsets.interval(p) for p in phone_ids]).T
            bw = slice(h - self._bias_frames, h)
            rt, bt = calibration.offset_terms(
                tr_range[:, bw], ftm[:, bw, 0], ftm[:, bw, 1], age[:, bw], self._range_cfg,
                self._bias_cfg, lo, hi, range_window=w,
            )  # fmt: skip
            if cfg.weight_range > 0:
                terms["range"] = rt
            if cfg.weight_bias > 0:
                terms["bias"] = C.TermCost(bt.cost, bt.count * (w / self._bias_frames))
        elif cfg.weight_range > 0:
            terms["range"] = C.range_cost(
                tr_range[:, win], ftm[:, win, 0], ftm[:, win, 1], age[:, win], self._range_cfg
            )
        if cfg.weight_bias > 0 and self._offsets is None:
            bw = slice(h - self._bias_frames, h)
            bias = C.range_bias_cost(
                tr_range[:, bw], ftm[:, bw, 0], ftm[:, bw, 1], age[:, bw], self._bias_cfg
            )
            # as much evidence as one W-frame window, however long the bias window is
            terms["bias"] = C.TermCost(bias.cost, bias.count * (w / self._bias_frames))
        if cfg.weight_rssi > 0:
            terms["rssi"] = C.rssi_cost(tr_range[:, win], rssi[:, win])
        if cfg.weight_motion > 0 or cfg.weight_turn > 0:
            speed, heading = geo.ground_motion(tr_pos, times, baseline_s=m / self.frame_rate)
            if cfg.weight_motion > 0:
                gait = imf.gait_energy(imu, m)
                terms["motion"] = C.motion_cost(speed[:, win], gait[:, win])
            if cfg.weight_turn > 0:
                tr_turn = np.full_like(heading, np.nan)
                tr_turn[:, m:] = imf.wrap_angle(heading[:, m:] - heading[:, :-m])
                ph_turn = imf.phone_heading_change(imu, times, m)
                terms["turn"] = C.turn_cost(tr_turn[:, win], ph_turn[:, win], speed[:, win])
        if cfg.weight_learned > 0 and self.learned_cost is not None:
            terms["learned"] = self.learned_cost.window_cost(
                {
                    "times": times,
                    "track_range": tr_range,
                    "track_pos": tr_pos,
                    "imu": imu,
                    "ftm": ftm,
                    "rssi": rssi,
                    "wifi_age": age,
                    "window_frames": w,
                }
            )
        self._range_term = terms.get("range")
        null = {**C.NULL_COSTS, "range": cfg.null_range, "learned": cfg.null_learned}
        return C.combine_costs(terms, cfg.weights, null)

    def _assign(
        self, ids: NDArray[np.int64], phone_ids: list[str], combined: C.CombinedCost | None
    ) -> None:
        cfg = self.config
        live = ids.tolist()
        n_live, p = len(live), len(phone_ids)
        col = {pid: j for j, pid in enumerate(phone_ids)}
        # absent holders whose phone is in play compete as extra rows for that phone only
        absent = [t for t, pid in self._absent_holders.items() if pid in col]
        rows = live + absent
        n = len(rows)
        if n_live == 0 or p == 0:
            self._assignment = {}
            return
        ev = np.array(
            [[self._evidence.get(t, {}).get(pid, 0.0) for pid in phone_ids] for t in rows]
        )
        holders = {**self._absent_holders, **self._assignment}
        current = np.array([[holders.get(t) == pid for pid in phone_ids] for t in rows])
        if absent:
            ev[n_live:][~current[n_live:]] = 0.0
        support = ev + cfg.hysteresis * current
        cost = -support
        cost[ev == 0.0] = np.nan  # never any evidence: may not pair
        rt = self._range_term if combined is not None else None
        if rt is not None:
            gated = (rt.cost > cfg.gate_cost) & (rt.count >= self._gate_min)
            cost[:n_live][gated] = np.nan
        # A new pair must stand out: lead the runner-up track for its phone and the runner-up
        # phone for its track by distinct_margin (only positive evidence competes).
        pos = np.maximum(ev, 0.0)
        runner_col = _runner_up(pos, axis=0)  # (n, p): best other row in each column
        runner_row = _runner_up(pos, axis=1)  # (n, p): best other column in each row
        ambiguous = ~current & (
            (ev - runner_col < cfg.distinct_margin) | (ev - runner_row < cfg.distinct_margin)
        )
        cost[ambiguous] = np.nan
        # Augmented problem: a track may go to its own "no phone" column and a phone to its
        # own "no track" row at cost -accept_score / 2 each, so a pair is used only when its
        # support beats leaving both unmatched (-accept_score in all).
        u = -cfg.accept_score / 2.0
        big = np.full((n + p, p + n), np.nan)
        big[:n, :p] = cost
        big[np.arange(n), p + np.arange(n)] = u
        big[n + np.arange(p), np.arange(p)] = u
        big[n:, p:] = 0.0
        matches, _, _ = linear_assignment(big)
        new_assignment: dict[int, str] = {}
        kept_absent: set[int] = set()
        for r, c in matches.tolist():
            if r < n and c < p:
                tid, pid = int(rows[r]), phone_ids[c]
                if r < n_live:
                    new_assignment[tid] = pid
                    self._owner_of_phone[pid] = tid
                else:
                    kept_absent.add(tid)
        for tid in absent:
            if tid not in kept_absent:  # out-evidenced: the hidden track loses its claim
                self._released_by[self._absent_holders.pop(tid)] = tid
        self._assignment = new_assignment


def _runner_up(x: F64, axis: int) -> F64:
    """For each entry, the largest other entry along `axis` (0 where there is none)."""
    a = np.moveaxis(x, axis, 0)
    if a.shape[0] < 2:
        return np.zeros_like(x)
    order = np.sort(a, axis=0)
    top, second = order[-1], order[-2]
    out = np.where(a == top[None], second[None], top[None])
    return np.moveaxis(out, 0, axis)

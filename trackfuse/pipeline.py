"""The fusion pipeline: detector -> tracker (+ phone matcher) -> gap filler, online and offline.

    pipe = Pipeline(detector, Tracker(...), PhoneMatcher(...), infiller, config=PipelineConfig())
    for k, (frame, phones, t) in enumerate(stream, 1):
        result = pipe.step(frame, phones, t)   # FrameResult of frame k - lag (final)
    tracks = pipe.finish()                    # whole tracks, every gap filled

Online (`step`): every call advances the tracker one frame and returns the *final* boxes of the
frame `lag_frames` (L) frames back, plus the provisional boxes of the newest frame. During those
L frames a hidden span that ends (the track is seen again) is filled by the infiller; once a
frame leaves the lag window it is final and never changes. L = 0 gives no look-ahead: gaps are
never bridged backwards, only hidden tracks with a phone are extended.

Hidden tracks whose phone is still matched are extended with predicted boxes (source
`predicted`, state occluded or out_of_view): a window of the track's last `window_frames` frames
(observed boxes plus the phone's features) ends at the current frame, and the infiller fills its
hidden frames. All windows of a frame (the extensions and the gaps that closed) go to the
infiller in one batched call. A phone-conditioned diffusion infiller (`PredictorInfiller` with
samples > 1) gives a per-frame spread; an extension stops when

- the phone goes silent (no Wi-Fi reading for `phone_silence_s` and no IMU sample this frame),
- the spread's centre component exceeds `max_spread_frac` of the box height (the prediction
  no longer says where the person is), or
- it has run `max_extend_s` seconds, or the phone is matched to another, visible track.

A hidden track without a phone (or whose extension stopped) is not output online: ByteTrack's
convention (lost tracks are not reported), so a tracker's guess never counts as a detection.

Offline (`finish()`, after the last `step`): every
track with its interior gaps filled by the tracker's `finalize(infiller)` in one batched call
and its trailing hidden span replaced by the online phone extension; tracks that carry the
same phone one after the other are then joined into one id (the re-identification the online
matcher missed, e.g. after an occlusion longer than the tracker's buffer) and the gap between
them is filled (`PipelineConfig.stitch_by_phone`). A track that lies inside a hidden span of an
older track of the same phone (the older one was re-identified after it) goes into that span;
then fragments are joined by motion (`PipelineConfig.stitch_by_motion`).

Reading sequences and writing outputs is `trackfuse.run`'s job (`build_pipeline`,
`run_sequence`, `track_sequence`); the joins and their gap filling are `trackfuse.stitch`'s.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.channels import GRAV, LIN, MAG, PHONE_CHANNELS, QUAT
from trackfuse.config import bounded, check_bounds
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.heading import (
    CameraNorth,
    HeadingCalibration,
    HeadingConfig,
    HeadingEstimator,
    bearing_features,
    camera_north,
    track_bearing_deg,
    track_ground,
)
from trackfuse.relink import GhostRelinker, RelinkConfig
from trackfuse.stitch import (
    GapFill,
    MotionStitchConfig,
    hidden_states,
    spread_of,
    stitch_by_motion,
    stitch_by_phone,
    without_frames,
)
from trackfuse.types import Detections, Join, PhoneFrame, Source, State, Track

__all__ = ["FrameResult", "Pipeline", "PipelineConfig"]

F64 = NDArray[np.float64]
N_PHONE = len(PHONE_CHANNELS)


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """Pipeline settings (checked on construction).

    Attributes:
        lag_frames: L, frames a result waits before it is final. More lag bridges longer gaps
            online (a gap of up to L frames is filled once the track is seen again) at the price
            of L frames of latency. 0: no look-ahead.
        window_frames: frames of history (observed boxes + phone) in each infiller window;
            at most the learned model's length (LTrajDiff: 50 = 5 s at 10 Hz).
        extend_hidden: extend hidden tracks whose phone is matched with predicted boxes.
        max_extend_s: longest extension, seconds. Longer keeps people through longer
            occlusions, with boxes that drift further.
        max_spread_frac: an extension stops when the predicted centre's spread (the larger of
            the x and y standard deviations, pixels) exceeds this fraction of the box height.
            Lower drops uncertain boxes sooner (fewer false positives, fewer recovered frames).
        phone_silence_s: a phone with no Wi-Fi reading for this long and no IMU sample in the
            frame is silent; its track's extension stops.
        extension_stride: frames an extension predicts per infiller call (the current frame
            and stride - 1 ahead, used as the next frames arrive). 1 predicts every frame from
            the newest phone reading; larger costs stride times fewer calls of a learned model
            (the predictor's cost per call dominates the pipeline's), with boxes that use
            phone readings up to stride - 1 frames old.
        stitch_by_phone: offline (`finish`), join tracks that carry the same phone and follow
            each other in time (the second starts after the first ends, within
            `stitch_max_gap_s`) into one id, and fill the gap between them with the infiller:
            the re-identification the online matcher missed. Off: ids as the tracker gave them.
            A later track that lies wholly inside a hidden span of the first (the first track
            was re-identified after it) is put into that span the same way. A wrong phone
            match joins two people; the phone matcher's gates make that rare (measured:
            docs/results.md).
        offline_phones: offline (`finish`), re-decide each track's phone from its whole
            observed life (`trackfuse.association.offline`: whole-track evidence, one phone
            per person at a time, greedy by evidence) before stitching, with the matcher's
            camera and frame rate (only for a `PhoneMatcher`; other identity hooks keep
            their labels); the online matcher's
            labels stay in the per-frame results. Off: the online matcher's last label. On
            trades MOTA for identity: more gaps are joined and filled, fewer switches, but a
            fill between two correct ends is still a straight line, and its wrong boxes in long
            gaps count as false positives (measured: docs/results.md).
        offline_method: how `offline_phones` decides. "hybrid" (the default): fragments
            are joined by the greedy whole-track scores ("scores"), then every joined track's
            phone is re-decided by the phone paths ("paths"). "paths"
            (`association.phone_paths`): one hidden path per phone over the tracks, window by
            window, each phone's FTM offset estimated, a track given a phone only when its
            posterior is high enough (abstains on walking pairs; optionally tracks cut where
            the phones say they changed person, `PathConfig.cut_tracks`). "scores"
            (`association.offline`): whole-track evidence, greedy by score. Measured
            (docs/phone-identity.md, docs/results.md): the paths raise the phone IDP and
            abstain more; joining by scores keeps the switches the scores' joins save (nine
            simulated campus scenes: IDSW 97 hybrid and scores, 111 paths; IDP 0.895, 0.782,
            0.829). With "hybrid" and "paths" the final labels are per window
            (`PathConfig.label_windows`): each frame carries the phone the paths put on its
            window, so a track's phone may change along it (`Track.phones`).
        stitch_max_gap_s: longest gap (seconds) stitching bridges (the filler fills only what
            its own max_gap_s allows; a longer gap joins the ids and stays empty).
        stitch_by_motion: offline (`finish`, after the phone stitching), join fragments of
            one person by motion alone (`trackfuse.stitch.motion_links`: the next track
            starts where the first, continued at its speed, would be; one assignment over all
            ends and starts; never two different phones), and fill the gaps between them
            (tracks without a phone only up to `motion_stitch.fill_max_gap_s`). Off: the
            ByteTrack-style output, one id per tracker track. On: fewer identity switches;
            a wrong join merges two people (measured: docs/results.md).
        motion_stitch: the gates of motion stitching (`trackfuse.stitch.MotionStitchConfig`).
        detector_errors: "skip" (a detector exception on one frame gives an empty frame and a
            warning; `Pipeline.detector_failures` counts them) or "raise".
        heading_bearing: give the infiller each matched phone's calibrated direction of
            walking (trackfuse.heading): an online `HeadingEstimator` over the run's phones,
            fed (every `heading_sample_s`) by the tracks labelled with a phone and detected
            then, as `calibrate_tracks` is by finished tracks, adds the BEARING_CHANNELS to
            the phone array of every window of a matched track (`BEARING_PHONE_CHANNELS`,
            24 columns; NaN where the phone's estimate is not trusted yet); offline
            (`finish`: the tracker's interior gaps, the stitched gaps) the estimate at the
            end of the run. `PhoneBridgeInfiller` then dead-reckons along it where its
            gyroscope fit cannot (a window with one seen box, or past the end of its
            extrapolation), and the extension's spread gate is `heading_max_spread_frac`.
            On by default: on ten simulated random-north scenes (campus, crowd) it extends
            phone owners who walked out of the image for 3-5 s in 22 % of those frames
            instead of 1 % (median ground error 0.87 m) and leaves the whole-run scores
            within 0.002 (IDSW 448 -> 450), at about 0.3 ms per frame of estimator
            (docs/heading.md, "Out of view"). Off: 22 phone channels and `max_spread_frac`,
            the outputs of the pipeline without heading. A filler that refuses 24 channels
            is given 22 (one warning).
        heading_min_walk_s: matched walking seconds of a phone's current segment before its
            bearing is given to the infiller. Lower gives it sooner (the first seconds' offset
            can be tens of degrees off, docs/heading.md); higher leaves more windows without.
        heading_max_std_deg: the bearing is given only while the phone's offset std
            (`HeadingEstimator.std_deg`) is at most this. Higher hands the infiller a
            direction sooner after a phone is first matched (or put away), and more often a
            wrong one; lower waits for more matched walking, so the first seconds of each
            phone are filled without it.
        heading_sample_s: seconds between the heading estimator's updates (each sample
            stands for the seconds since the previous one; frames where no matched phone
            walks add nothing and are skipped). Shorter costs proportionally more per frame
            (the update is most of the heading's cost); samples closer than
            `HeadingConfig.corr_s` (2 s) are correlated anyway: on two simulated scenes 0.1,
            0.2 and 0.5 s gave the same bearing error (median 1.4-2.3 degrees) at 1.3-2.2,
            0.7-1.1 and 0.3-0.4 ms per frame (docs/heading.md, "Out of view").
        heading_max_spread_frac: with `heading_bearing` on, the extension's spread gate
            (instead of `max_spread_frac` where larger). The filler's dead reckoning along
            the bearing grows its spread by `PhoneBridgeInfiller.heading_spread_mps` (0.3 m/s):
            half a person's height after about 2.8 s, so the 0.5 gate would stop it before the
            phone fit's own extrapolation (`max_extrapolate_s`, 3 s) ends, and it would never
            reach further. Higher keeps such extensions longer (to `max_extend_s`), and lets
            every other predicted box grow wider before its extension stops.
        heading: the estimator's thresholds (`trackfuse.heading.HeadingConfig`).
        relink_ghosts: with `extend_hidden` and `heading_bearing` on (and a matcher), keep
            dead-reckoning each phone owner lost at the image's edge on the ground past the
            extension's window (`trackfuse.relink.GhostRelinker`: along the phone's trusted
            bearing, at the speed the person walked at while seen), and give a track born
            at the edge near exactly one such ghost, walking the phone's way, the id its
            person left with, at once (`Tracker.relink`; the frames not emitted yet are
            renamed too). Off by default: on unseen simulated scenes a quarter to a half of
            its re-links joined a stranger who came in where the owner was expected
            (docs/heading.md, "Back in view"). Off, young tracks wait for the
            matcher's phone evidence (seconds), and the first boxes of a returning person
            carry a new id online.
        relink: the ghosts' gates and lifetimes (`trackfuse.relink.RelinkConfig`).
    """

    lag_frames: int = bounded(10, 0, 10_000, integer=True)
    window_frames: int = bounded(50, 2, 1000, integer=True)
    extend_hidden: bool = True
    max_extend_s: float = bounded(5.0, 0.0, 3600.0)
    max_spread_frac: float = bounded(0.5, 0.0, 100.0)
    phone_silence_s: float = bounded(2.0, 0.0, 3600.0)
    extension_stride: int = bounded(5, 1, 1000, integer=True)
    stitch_by_phone: bool = True
    offline_phones: bool = True
    offline_method: str = "hybrid"
    stitch_max_gap_s: float = bounded(30.0, 0.0, 3600.0)
    stitch_by_motion: bool = True
    motion_stitch: MotionStitchConfig = field(default_factory=MotionStitchConfig)
    detector_errors: str = "skip"
    heading_bearing: bool = True
    heading_min_walk_s: float = bounded(5.0, 0.0, 3600.0)
    heading_max_std_deg: float = bounded(10.0, 0.0, 180.0)
    heading_sample_s: float = bounded(0.5, 0.0, 60.0)
    heading_max_spread_frac: float = bounded(1.0, 0.0, 100.0)
    heading: HeadingConfig = field(default_factory=HeadingConfig)
    relink_ghosts: bool = False
    relink: RelinkConfig = field(default_factory=RelinkConfig)

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.offline_method not in ("paths", "scores", "hybrid"):
            raise ValueError(
                f"PipelineConfig.offline_method must be 'paths', 'scores' or 'hybrid', "
                f"got {self.offline_method!r}"
            )
        if self.detector_errors not in ("skip", "raise"):
            raise ValueError(
                f"PipelineConfig.detector_errors must be 'skip' or 'raise', "
                f"got {self.detector_errors!r}"
            )


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class FrameResult:
    """Boxes of one frame.

    Attributes:
        frame: frame number (1-based); t: seconds.
        ids: (K,) track ids. layouts: (K, 5) [cx, cy, w, h, depth] (px, px, px, px, m).
        states: (K,) `State` codes. sources: (K,) `Source` codes. scores: (K,).
        phone_ids: (K,) object, '' where none. spread: (K, 5) standard deviation of predicted
            layouts (0 where detected, NaN where the filler gives none).
        final: True when this frame will not change any more (it left the lag window).
        latest: for a lagged result, the provisional boxes of the newest frame (None when
            lag is 0, where the result is itself the newest frame).
    """

    frame: int
    t: float
    ids: NDArray[np.int64]
    layouts: F64
    states: NDArray[np.int8]
    sources: NDArray[np.int8]
    scores: F64
    phone_ids: NDArray[np.object_]
    spread: F64
    final: bool = True
    latest: FrameResult | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def boxes(self) -> F64:
        """(K, 4) xyxy pixels."""
        return bx.layout_to_xyxy(self.layouts)

    @classmethod
    def empty(cls, frame: int, t: float, *, final: bool = True) -> FrameResult:
        return cls(
            frame, t, np.zeros(0, np.int64), np.zeros((0, 5)), np.zeros(0, np.int8),
            np.zeros(0, np.int8), np.zeros(0), np.zeros(0, object), np.zeros((0, 5)), final,
        )  # fmt: skip


@dataclass
class _Row:
    layout: F64
    state: int
    source: int
    score: float
    phone: str
    spread: F64
    emit: bool


@dataclass
class _FrameRec:
    frame: int
    t: float
    rows: dict[int, _Row]
    phones: PhoneFrame | None


@dataclass
class _History:
    """One track's last `window_frames` frames (frame number, time, layout, observed)."""

    frames: deque
    times: deque
    layouts: deque
    observed: deque
    last_obs_frame: int = 0
    last_obs_t: float = -np.inf
    last_score: float = float("nan")
    phone: str = ""
    hidden_since_t: float | None = None
    extending: bool = True
    ahead: dict = field(default_factory=dict)  # frame -> (layout, spread) predicted ahead


# ----------------------------------------------------------------------------- heading
class _OnlineHeading:
    """The pipeline's online heading calibration (`PipelineConfig.heading_bearing`).

    One `trackfuse.heading.HeadingEstimator` per group of phones first seen together (phones
    join as they appear in the PhoneFrames; an estimator's phones are fixed), fed the
    samples `trackfuse.heading.calibrate_tracks` takes from finished tracks: a phone's sample is the track labelled with it and detected this frame, its
    ground bearing and speed over `HeadingConfig.baseline_s` (`track_ground`,
    `track_bearing_deg`, from the track's last `window` frames: the baseline never reaches
    across to another track), walking where the speed exceeds `min_speed_mps` and the
    standard deviation of the phone's |linear acceleration| over the last second (causal
    here; centred offline) is not below `step_std_mps2`.

    The estimators are updated at most every `sample_s` seconds, each sample standing for
    the seconds since the previous chance (at most 1 s), and only when some phone walks.

    Args:
        camera: intrinsics with height_m / pitch_deg (or boxes with depth) for ground positions.
        config: the estimator's thresholds.
        frame_rate: frames per second (the IMU activity window is one second of frames).
        window: frames of track history kept (the pipeline's window, at least the baseline).
        known_north_deg: camera.json's north_deg, if any (`camera_north`).
        sample_s: seconds between updates (`PipelineConfig.heading_sample_s`).
    """

    def __init__(
        self,
        camera: Any,  # noqa: ANN401
        config: HeadingConfig,
        frame_rate: float,
        window: int,
        known_north_deg: float | None = None,
        sample_s: float = 0.0,
    ) -> None:
        self.camera, self.config = camera, config
        self.known_north_deg = known_north_deg
        self.sample_s = float(sample_s)
        self._t_tick: float | None = None  # the last frame a sample was taken
        self._cache: dict[tuple, HeadingCalibration] = {}  # calibrations since the last update
        self.n_act = max(3, int(round(frame_rate)))  # calibrate_tracks' 1 s activity window
        self.groups: list[HeadingEstimator] = []
        self.col: dict[str, tuple[int, int]] = {}  # phone -> (group, column)
        self._act: list[F64] = []  # per group (n_act, P) ring of |linear acceleration|, m/s^2
        self._pushed = 0  # frames pushed into the rings
        self._times: deque[tuple[int, float]] = deque(maxlen=max(2, int(window)))
        self.ms: list[float] = []  # milliseconds of each frame's update

    def _ensure(self, ids: list[str]) -> None:
        new = [p for p in ids if p not in self.col]
        if not new:
            return
        g = len(self.groups)
        self._cache.clear()
        self.col.update({p: (g, j) for j, p in enumerate(new)})
        self.groups.append(HeadingEstimator(new, self.config))
        self._act.append(np.full((self.n_act, len(new)), np.nan))

    def update(self, k: int, t: float, pf: PhoneFrame | None, seen: list[_History]) -> None:
        """Frame k (time t, seconds): the phones' readings `pf` and the histories of the
        tracks detected this frame that carry a phone label (their newest frame is k)."""
        t0 = time.perf_counter()
        self._times.append((k, t))
        slot = self._pushed % self.n_act
        self._pushed += 1
        if pf is None:
            for ring in self._act:
                ring[slot] = np.nan
            self.ms.append((time.perf_counter() - t0) * 1e3)
            return
        ids = pf.ids.tolist()
        self._ensure(ids)
        row = {p: i for i, p in enumerate(ids)}
        imu = []  # per group (P, 19), NaN for a phone absent from this frame
        for est, ring in zip(self.groups, self._act):
            take = np.array([row.get(p, -1) for p in est.phone_ids])
            x = np.where((take >= 0)[:, None], pf.imu[np.maximum(take, 0)], np.nan)
            ring[slot] = np.linalg.norm(x[:, LIN], axis=1)
            imu.append(x)
        pairs: dict[str, _History] = {}
        for h in seen:  # one track per phone (the first, as calibrate_tracks)
            if h.phone in self.col and h.phone not in pairs:
                pairs[h.phone] = h
        due = self._t_tick is None or t - self._t_tick >= self.sample_s - 1e-9
        if pairs and due:
            dt = 0.0 if self._t_tick is None else min(max(t - self._t_tick, 0.0), 1.0)
            self._sample(t, dt, pairs, imu)
        if due:
            self._t_tick = t
        self.ms.append((time.perf_counter() - t0) * 1e3)

    def _sample(self, t: float, dt: float, pairs: dict[str, _History], imu: list[F64]) -> None:
        cfg = self.config
        f0 = self._times[0][0]
        tt = np.array([x for _, x in self._times])
        pos = np.full((len(pairs), len(tt), 2), np.nan)
        for n, h in enumerate(pairs.values()):
            fr = np.fromiter(h.frames, np.int64, len(h.frames))
            keep = np.fromiter(h.observed, bool, len(h.observed)) & (fr >= f0)
            lay = np.array(h.layouts)[keep]
            pos[n, fr[keep] - f0] = track_ground(lay, self.camera)
        bearing, speed = track_bearing_deg(pos, tt, cfg.baseline_s)
        for g, (est, ring) in enumerate(zip(self.groups, self._act)):
            tau = np.full(len(est.phone_ids), np.nan)
            spd = np.full(len(est.phone_ids), np.nan)
            for n, pid in enumerate(pairs):
                gg, j = self.col[pid]
                if gg == g:
                    tau[j], spd[j] = bearing[n, -1], speed[n, -1]
            if not np.isfinite(tau).any():
                continue
            ok = np.isfinite(ring)
            cnt = ok.sum(0)
            x = np.where(ok, ring, 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = x.sum(0) / cnt
                act = np.sqrt(np.maximum((x * x).sum(0) / cnt - mean**2, 0.0))
                act = np.where(cnt > 0.5 * self.n_act, act, np.nan)
                walking = (spd > cfg.min_speed_mps) & ~(act < cfg.step_std_mps2)
            if not (walking & np.isfinite(tau)).any():
                continue  # the update would add no sample
            x = imu[g]
            est.update(t, tau, walking, x[:, QUAT], mag=x[:, MAG], grav=x[:, GRAV], dt=dt)
            self._cache.clear()

    def calibration(
        self, *, min_walk_s: float = 0.0, max_std_deg: float = np.inf, full: bool = True
    ) -> HeadingCalibration:
        """The current estimate of every phone as a `HeadingCalibration`. Phones with fewer
        than `min_walk_s` walking seconds or an std above `max_std_deg` get a NaN offset
        (their bearing is NaN). `full`: with the segments and the camera's north (else
        none: the bearings do not need them; kept until the next update)."""
        key = (min_walk_s, max_std_deg, full)
        if key in self._cache:
            return self._cache[key]
        ids: list[str] = []
        parts: list[tuple[F64, ...]] = []
        segs: list = []
        for est in self.groups:
            ids += est.phone_ids
            # the estimator's pointing vectors (phone frame), as calibrate_tracks reads them
            parts.append((est.offset_deg, est.std_deg, est.walking_s, est.posture_up,
                          est.axis))  # fmt: skip
            if full:
                segs += est.segments()
        if parts:
            off, sd, ws, up, axis = (np.concatenate(a) for a in zip(*parts))
        else:
            off, sd, ws, up, axis = (np.zeros(0),) * 3 + (np.zeros((0, 3)),) * 2
        with np.errstate(invalid="ignore"):
            trusted = np.isfinite(off) & (ws >= min_walk_s) & (sd <= max_std_deg)
        off = np.where(trusted, off, np.nan)
        north = CameraNorth(None, None, None)
        if full:
            north = camera_north(ids, off, sd, ws, up, known_deg=self.known_north_deg,
                                 config=self.config)  # fmt: skip
        else:
            segs = [[] for _ in ids]
        cal = HeadingCalibration(ids, off, sd, ws, segs, up, north, self.config, axis)
        if not full:
            self._cache[key] = cal
        return cal


class _BearingFallback(Infiller):
    """An infiller called with the bearing columns (BEARING_PHONE_CHANNELS) that falls back
    to PHONE_CHANNELS for good, with one warning, when the filler rejects the wider phone
    array (ValueError); the other errors come from the retry as they are."""

    def __init__(self, inner: Infiller) -> None:
        self.inner = inner
        self.name = inner.name
        self.rejected = False

    def fill(self, batch: InfillBatch) -> InfillResult:
        wide = batch.phone is not None and batch.phone.shape[2] > N_PHONE
        if wide and not self.rejected:
            try:
                return self.inner.fill(batch)
            except ValueError as exc:
                self.rejected = True
                warnings.warn(
                    f"{self.inner.name} does not take the bearing channels ({exc}); the "
                    "pipeline gives it PHONE_CHANNELS only",
                    RuntimeWarning,
                    stacklevel=2,
                )
        if wide:
            batch = dataclasses.replace(batch, phone=batch.phone[..., :N_PHONE])  # type: ignore[index]
        return self.inner.fill(batch)


def _batch_with_bearing(
    batch: InfillBatch, calibration: HeadingCalibration, phone_ids: list[str | None]
) -> InfillBatch:
    """`batch` (phone array (B, T, 22), PHONE_CHANNELS) with each window's bearing appended:
    (B, T, 24) BEARING_PHONE_CHANNELS (`HeadingCalibration.with_bearing`); `phone_ids` one
    per window (None: no phone, NaN bearing). A frame without an orientation (an extension's
    frames ahead of the newest reading, a dropout) holds the window's last bearing before it."""
    if batch.phone is None:
        return batch
    bear = calibration.bearings(phone_ids, batch.phone)
    b, t = bear.shape
    idx = np.broadcast_to(np.arange(t), (b, t))
    last = np.maximum.accumulate(np.where(np.isfinite(bear), idx, -1), axis=1)
    hold = (last >= 0) & ~np.isfinite(batch.phone[..., QUAT]).all(-1) & batch.valid
    bear = np.where(hold, np.take_along_axis(bear, np.maximum(last, 0), axis=1), bear)
    phone = np.concatenate([batch.phone, bearing_features(bear)], axis=-1)
    return dataclasses.replace(batch, phone=phone)


# ----------------------------------------------------------------------------- pipeline
class Pipeline:
    """Detector + tracker + phone matcher + gap filler, one frame at a time.

    Args:
        detector: object with `detect(frame, frame_index) -> Detections` (trackfuse.detectors),
            or None when `step` is always given Detections.
        tracker: a `trackfuse.tracker.Tracker` (fresh: no frames yet).
        matcher: the phone matcher (`trackfuse.association.matcher.PhoneMatcher`, any
            `IdentityHook`), installed as the tracker's identity hook; None: no phones used.
        infiller: the gap filler (`trackfuse.fill.base.Infiller`), None: no filling/extension.
        config: `PipelineConfig`.
        camera: the camera (`trackfuse.geometry.CameraModel`: intrinsics, height_m,
            pitch_deg, north_deg) the heading estimator puts tracks on the ground with
            (`PipelineConfig.heading_bearing`); None: the matcher's camera.
    """

    def __init__(
        self,
        detector: Any = None,  # noqa: ANN401
        tracker: Any = None,  # noqa: ANN401
        matcher: Any = None,  # noqa: ANN401
        infiller: Infiller | None = None,
        *,
        config: PipelineConfig | None = None,
        camera: Any = None,  # noqa: ANN401
    ) -> None:
        from trackfuse.tracker import Tracker

        if tracker is None:
            tracker = Tracker()
        if not isinstance(tracker, Tracker):
            raise TypeError(f"tracker must be a trackfuse.tracker.Tracker, got {type(tracker)}")
        if tracker.frame != 0:
            raise ValueError("the tracker has already seen frames; give the pipeline a fresh one")
        if matcher is not None:
            if tracker.identity_hook is not None and tracker.identity_hook is not matcher:
                raise ValueError("the tracker already holds another identity hook")
            tracker.identity_hook = matcher
        if infiller is not None and not isinstance(infiller, Infiller):
            raise TypeError(
                f"infiller must be a trackfuse.fill.base.Infiller, got {type(infiller)}"
            )
        self.detector, self.tracker, self.matcher, self.infiller = (
            detector, tracker, matcher, infiller,
        )  # fmt: skip
        self.config = config if config is not None else PipelineConfig()
        self.frame = 0
        self.detector_failures = 0
        self.fill_calls = 0  # batched infiller calls (one per frame at most)
        self.tracker_ms: list[float] = []  # milliseconds of each Tracker.update (whole runs)
        self.motion_links = 0  # fragments joined by `_stitch_motion` (finish)
        self.phone_posterior = None  # association.phone_paths.PhonePosterior (finish, "paths")
        self.calibration: Any = None  # trackfuse.calibrate.SelfCalibration (run.build_pipeline)
        self.calibration_boxes: Any = None  # the boxes it was fitted to (run.self_calibrate)
        self.detect_every = 1  # run.run_sequence detects on every N-th frame
        self._pending: deque[_FrameRec] = deque()
        self._hist: dict[int, _History] = {}
        self._joins_online: list[Join] = []  # the tracker's re-identifications (step)
        self._joins_offline: list[Join] = []  # the last finish's stitching
        # window, lag and stride count frames at 10 Hz: the same seconds at any frame rate
        # (a 30 Hz window holds 5 s of history, not 1.7 s; the learned filler resamples it)
        per10 = float(tracker.frame_rate) / 10.0
        self._window = max(2, int(round(self.config.window_frames * per10)))
        self._lag = int(round(self.config.lag_frames * per10))
        self._stride = max(1, int(round(self.config.extension_stride * per10)))
        self._phone_ring: deque[tuple[int, PhoneFrame | None]] = deque(maxlen=self._window)
        self._last_wifi_t: dict[str, float] = {}
        # Online extension rows of every frame (for `finish`): track id -> {frame: _Row}
        self._extended: dict[int, dict[int, _Row]] = {}
        self._times: list[float] = []  # every frame's time (for the offline stitching)
        self._phone_frames: list[PhoneFrame | None] = []  # for stitching / offline phones
        # A streaming tracker (keep_history False) keeps no whole-run state here either.
        self._keep = bool(tracker.config.keep_history)
        # The online heading calibration (PipelineConfig.heading_bearing): phones matched to
        # tracks give each window's bearing; the filler is called through _BearingFallback.
        self._heading: _OnlineHeading | None = None
        self._filler: Infiller | None = infiller
        cam = camera if camera is not None else getattr(matcher, "camera", None)
        if self.config.heading_bearing and matcher is not None and cam is not None:
            self._heading = _OnlineHeading(
                cam, self.config.heading, tracker.frame_rate, self._window,
                known_north_deg=getattr(cam, "north_deg", None),
                sample_s=self.config.heading_sample_s,
            )  # fmt: skip
            if infiller is not None:
                self._filler = _BearingFallback(infiller)
        cfg = self.config
        self._relinker: GhostRelinker | None = None
        if cfg.relink_ghosts and cfg.extend_hidden and self._heading is not None:
            self._relinker = GhostRelinker(cam, tracker.image_size, cfg.relink)
        self._spread_frac = cfg.max_spread_frac if self._heading is None else max(
            cfg.max_spread_frac, cfg.heading_max_spread_frac
        )  # fmt: skip

    # -- the per-frame step ---------------------------------------------------------------
    def step(
        self,
        frame_or_detections: Detections | NDArray[np.uint8] | None,
        phone_readings: PhoneFrame | None = None,
        t: float | None = None,
        *,
        detect: bool = True,
    ) -> FrameResult:
        """Advance one frame; return the final result of frame `frame - lag_frames`.

        Args:
            frame_or_detections: this frame's Detections, or its image (BGR uint8, H x W x 3)
                for the detector, or None (a detector that needs no image, e.g. a file).
            phone_readings: this frame's PhoneFrame (trackfuse.io.phones resamples logs onto
                frame times), or None when no phone reported.
            t: seconds (camera clock, non-decreasing); None: (frame - 1) / frame_rate.
            detect: False skips detection on this frame (`--detect-every N`): the tracker
                only predicts (`Tracker.update(None)`), tracks keep their visibility state
                with source kalman, and `finish` interpolates them between detector frames.

        Returns:
            FrameResult of the frame L frames back (`final` True), with `.latest` the
            provisional boxes of this frame; before L frames have passed, an empty
            non-final result for frame 0.
        """
        k = self.frame + 1
        dets = self._detect(frame_or_detections, k) if detect else None
        if phone_readings is not None and not isinstance(phone_readings, PhoneFrame):
            raise TypeError(
                f"phone_readings must be a PhoneFrame or None, got {type(phone_readings)}"
            )
        t0 = time.perf_counter()
        ft = self.tracker.update(dets, phone_readings, t)
        if self._keep:
            self.tracker_ms.append((time.perf_counter() - t0) * 1e3)
        self.frame = k
        tk = float(ft.t)
        ids = ft.ids
        phone_ids = ft.phone_ids
        rows = range(len(ft))
        if self.tracker.relinked_now:  # the identity hook's re-identifications, this frame
            phone_of = dict(zip(ft.ids.tolist(), ft.phone_ids.tolist()))
            for new, old in self.tracker.relinked_now.items():
                self._adopt(new, old, "reid", str(phone_of.get(old) or ""),
                            self.tracker.relinked_frames[new])  # fmt: skip
        if self._relinker is not None:
            relinked = self._relink_ghosts(phone_readings, tk)
            if relinked:
                # ft was built before the re-link: the old track's own (hidden) row leaves,
                # the young track's row takes the old id and the phone the tracker gave it
                gone = set(relinked.values())
                rows = [i for i in rows if int(ft.ids[i]) not in gone]
                ids = np.array([relinked.get(int(i), int(i)) for i in ft.ids.tolist()], np.int64)
                snap = self.tracker.snapshot()
                phone_now = dict(zip(snap.ids.tolist(), snap.phone_ids.tolist()))
                phone_ids = np.array([phone_now.get(int(i), p) if int(i) in gone else p
                                      for i, p in zip(ids.tolist(), ft.phone_ids.tolist())],
                                     dtype=object)  # fmt: skip
        if self._keep:
            self._times.append(tk)
            if self.config.stitch_by_phone or self.config.offline_phones:
                self._phone_frames.append(phone_readings)
        self._note_phones(phone_readings, tk)
        self._phone_ring.append((k, phone_readings))
        rec = _FrameRec(k, tk, {}, phone_readings)
        windows: list[tuple[str, int, Any]] = []  # (kind, track id, payload)
        seen_now: set[int] = set()
        matched_seen: list[_History] = []  # detected this frame with a phone label
        for i in rows:
            tid = int(ids[i])
            seen_now.add(tid)
            h = self._hist.get(tid)
            if h is None:
                h = self._hist[tid] = self._new_history()
            st = int(ft.states[i])
            lay = ft.layouts[i].copy()
            obs = st == State.OBSERVED
            h.phone = str(phone_ids[i] or "")
            self._push(h, k, tk, lay, obs)
            if obs:
                if h.phone and detect:
                    matched_seen.append(h)
                gap = k - h.last_obs_frame - 1 if h.last_obs_frame else 0
                if gap > 0 and self.infiller is not None and self._lag > 0:
                    windows.append(("gap", tid, gap))
                h.last_obs_frame, h.last_obs_t = k, tk
                h.last_score = float(ft.scores[i])
                h.hidden_since_t, h.extending = None, True
                h.ahead.clear()
                src = int(Source.DETECTED) if detect else int(Source.KALMAN)
                rec.rows[tid] = _Row(lay, st, src, float(ft.scores[i]), h.phone, np.zeros(5),
                                     True)  # fmt: skip
            else:
                if h.hidden_since_t is None:
                    h.hidden_since_t = tk
                rec.rows[tid] = _Row(lay, st, int(Source.KALMAN), float(ft.scores[i]),
                                     h.phone, np.full(5, np.nan), False)  # fmt: skip
                if self._may_extend(h, tk) and not self._use_ahead(h, tid, rec, k):
                    windows.append(("ext", tid, None))
        # Tracks the tracker dropped (lost past its buffer) but whose phone is still held.
        if self.config.extend_hidden and self.infiller is not None:
            held = self._held_phones()
            for tid, h in list(self._hist.items()):
                if tid in seen_now:
                    continue
                if h.phone and h.extending and held.get(h.phone) == tid and self._may_extend(h, tk):
                    self._push(h, k, tk, np.full(5, np.nan), False)
                    st = int(State.OCCLUDED)
                    rec.rows[tid] = _Row(np.full(5, np.nan), st, int(Source.KALMAN), h.last_score,
                                         h.phone, np.full(5, np.nan), False)  # fmt: skip
                    if not self._use_ahead(h, tid, rec, k):
                        windows.append(("ext", tid, None))
                elif k - h.last_obs_frame > self._window:
                    del self._hist[tid]
        if self._heading is not None:
            self._heading.update(k, tk, phone_readings, matched_seen)
        if self._relinker is not None:
            self._update_ghosts(k, tk, phone_readings)
        self._pending.append(rec)
        if windows:
            self._fill_windows(windows, k)
        return self._emit()

    def finish(self) -> list[Track]:
        """Whole tracks: the tracker's `finalize(infiller)` (interior gaps, one batched call)
        plus the phone extensions past each track's last observation. The pipeline can keep
        running afterwards.

        Raises:
            RuntimeError: the tracker streams (`TrackerConfig.keep_history` False): there are
                no whole tracks, only the per-frame results of `step`.
        """
        heading = self._offline_heading()
        if heading is None:
            tracks = self.tracker.finalize(self.infiller)
        else:
            tracks = self.tracker.finalize(self._filler, heading=heading)
        by_id = {t.id: t for t in tracks}
        out = []
        for tid in sorted(set(by_id) | set(self._extended)):
            ext = self._extended.get(tid, {})
            base = by_id.get(tid)
            if base is None:
                continue  # never confirmed with an observation
            have = set(base.frames.tolist())
            extra = sorted(f for f in ext if f not in have)
            if not extra:
                out.append(base)
                continue
            rows = [ext[f] for f in extra]
            sp_base = spread_of(base)
            frames = np.r_[base.frames, extra]
            order = np.argsort(frames, kind="stable")
            out.append(
                Track(
                    tid,
                    frames[order],
                    np.r_[base.layouts, np.array([r.layout for r in rows])][order],
                    np.r_[base.scores, [r.score for r in rows]][order],
                    np.r_[base.states, [r.state for r in rows]].astype(np.int8)[order],
                    np.r_[base.sources, [r.source for r in rows]].astype(np.int8)[order],
                    phone_id=base.phone_id or (rows[-1].phone or None),
                    spread=np.r_[sp_base, np.array([r.spread for r in rows])][order],
                )
            )
        offline = (
            self.config.offline_phones
            and hasattr(self.matcher, "camera")  # a PhoneMatcher (not any identity hook)
            and bool(self._phone_frames)
        )
        method = self.config.offline_method
        if offline:
            from trackfuse.association.offline import phone_frame_tables

            tables = phone_frame_tables(self._phone_frames, self._times)
            first = "scores-vetoed" if method == "hybrid" else method
            out = self._offline_phones(out, first, tables)
        if self.config.stitch_by_phone or self.config.stitch_by_motion:
            out = self._stitch(out)
        if offline and method == "hybrid":
            out = self._offline_phones(out, "paths", tables)  # joins by scores, labels by paths
        if offline and method != "scores":
            out = self._window_labels(out, tables)
        return out

    def _window_labels(self, tracks: list[Track], tables: Any) -> list[Track]:  # noqa: ANN401
        """Each window's frames carry the phone the paths put there
        (`PathConfig.label_windows`, `phone_paths.label_windows`); the posterior of the last
        "paths" pass when it was computed on these tracks, else a fresh one."""
        from trackfuse.association import phone_paths as pp

        pcfg = pp.PathConfig()
        if not pcfg.label_windows:
            return tracks
        post = self.phone_posterior
        if post is None or post.track_ids.tolist() != [t.id for t in tracks]:
            post = pp.phone_posteriors(
                tracks, tables, self.matcher.camera, frame_rate=self.matcher.frame_rate,
                config=pcfg, receiver_height_m=self.matcher.config.receiver_height_m,
            )  # fmt: skip
            self.phone_posterior = post
        return pp.label_windows(tracks, post, pcfg.window_accept, pcfg.window_track_accept)

    def _stitch(self, tracks: list[Track]) -> list[Track]:
        """Offline joins (`trackfuse.stitch`): by phone, then by motion; each pass fills the
        gaps of the tracks it joined in one batched call."""
        times = np.asarray(self._times, np.float64)
        gaps = GapFill(
            self._filler, times, self._phone_frames, self.tracker.image_size,
            self.tracker.config.out_of_view_fraction, heading=self._offline_heading(),
        )  # fmt: skip
        log_p: list[tuple[int, int, int, int]] = []
        log_m: list[tuple[int, int, int, int]] = []
        phone = {t.id: t.phone_id or "" for t in tracks}
        if self.config.stitch_by_phone:
            tracks, joined = stitch_by_phone(tracks, times, self.config.stitch_max_gap_s, log_p)
            if joined and self.infiller is not None:
                done = {t.id: t for t in gaps.fill([t for t in tracks if t.id in joined])}
                tracks = [done.get(t.id, t) for t in tracks]
        if self.config.stitch_by_motion:
            tracks, joined_m, links = stitch_by_motion(tracks, times, self.config.motion_stitch,
                                                       log_m)  # fmt: skip
            self.motion_links += links
            if joined_m and self.infiller is not None:
                by_id = {t.id: t for t in tracks}
                done = {t.id: t for t in gaps.fill([by_id[i] for i in joined_m])}
                for tid, empty in joined_m.items():
                    if empty:
                        done[tid] = without_frames(done[tid], empty)
                tracks = [done.get(t.id, t) for t in tracks]
        self._joins_offline = [Join("phone", a, b, e, s, phone.get(a, "")) for a, b, e, s in log_p]
        self._joins_offline += [Join("motion", a, b, e, s) for a, b, e, s in log_m]
        return tracks

    def _offline_phones(self, tracks: list[Track], method: str, tables: Any) -> list[Track]:  # noqa: ANN401
        """Re-decide every track's phone from its whole observed life:
        `trackfuse.association.phone_paths` for "paths", `.offline` for "scores" (and for
        "scores-vetoed", the greedy phones kept only where the paths give them at least
        `PathConfig.join_veto`); `tables` the run's `offline.PhoneTables`."""
        from trackfuse.association import offline

        fps = self.matcher.frame_rate
        if method == "paths":
            from trackfuse.association import phone_paths as pp

            pcfg = pp.PathConfig()
            recv = self.matcher.config.receiver_height_m
            post = pp.phone_posteriors(tracks, tables, self.matcher.camera, frame_rate=fps,
                                       config=pcfg, receiver_height_m=recv)  # fmt: skip
            cuts: dict[int, list[int]] = {}
            if pcfg.cut_tracks:
                cuts = pp.split_points(
                    post, accept=pcfg.split_accept, min_windows=pcfg.split_windows
                )
            if cuts:
                first = max(self.tracker.reserve_ids(sum(map(len, cuts.values()))),
                            max(t.id for t in tracks) + 1)  # fmt: skip
                tracks = pp.split_tracks(tracks, cuts, first)
                post = pp.phone_posteriors(tracks, tables, self.matcher.camera, frame_rate=fps,
                                           config=pcfg, receiver_height_m=recv)  # fmt: skip
            self.phone_posterior = post
            got = pp.assign_from_posteriors(tracks, post, pcfg, frame_rate=fps)
        else:
            cfg = offline.OfflineConfig(matcher=self.matcher.config)  # the matcher's terms
            scores = offline.track_phone_scores(
                tracks, tables, self.matcher.camera, config=cfg, frame_rate=fps
            )
            got = offline.assign_phones(tracks, scores, tables.ids, config=cfg, frame_rate=fps)
            if method == "scores-vetoed":  # the paths veto the joins they find unlikely
                from trackfuse.association import phone_paths as pp

                pcfg = pp.PathConfig()
                if pcfg.join_veto > 0 and got:
                    post = pp.phone_posteriors(
                        tracks, tables, self.matcher.camera, frame_rate=fps, config=pcfg,
                        receiver_height_m=self.matcher.config.receiver_height_m,
                    )  # fmt: skip
                    sc = post.track_scores()
                    row = {int(t): i for i, t in enumerate(post.track_ids)}
                    col = {p: j for j, p in enumerate(post.phone_ids)}
                    got = {tid: ph for tid, ph in got.items()
                           if sc[row[tid], col[ph]] >= pcfg.join_veto}  # fmt: skip
        return [dataclasses.replace(t, phone_id=got.get(t.id), phones=None) for t in tracks]

    def heading_calibration(self, *, trusted_only: bool = False) -> HeadingCalibration | None:
        """The online heading estimate of every phone seen so far (with segments and the
        camera's north), or None when the pipeline runs without it
        (`PipelineConfig.heading_bearing` off, no matcher or no camera). `trusted_only`:
        the offsets of the phones below `heading_min_walk_s` / above
        `heading_max_std_deg` are NaN, as the infiller gets them."""
        if self._heading is None:
            return None
        cfg = self.config
        if not trusted_only:
            return self._heading.calibration()
        return self._heading.calibration(min_walk_s=cfg.heading_min_walk_s,
                                         max_std_deg=cfg.heading_max_std_deg)  # fmt: skip

    @property
    def joins(self) -> list[Join]:
        """Every join of two pieces of track under one id (`trackfuse.metrics.joins`): the
        tracker's re-identifications so far (the phone matcher's, "reid"; the phone ghosts',
        "ghost") and the last `finish`'s stitching ("phone", "motion"), in that order.
        `trackfuse track` writes them to joins.json; `trackfuse evaluate` scores them."""
        return [*self._joins_online, *self._joins_offline]

    @property
    def ghost_relinks(self) -> list[dict[str, float | int]]:
        """Every re-link the phone ghosts made (`PipelineConfig.relink_ghosts`; empty when
        off): time (s), young and old track id, the young track's distance from the ghost
        (m), the ghost's std (m) and age (s, since the old track's last box), and the
        matcher's evidence for the old track's phone when it was lost."""
        if self._relinker is None:
            return []
        keys = ("t", "young", "old", "distance_m", "sigma_m", "age_s", "evidence")
        return [
            {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
             for k, v in zip(keys, ev)}
            for ev in self._relinker.events
        ]  # fmt: skip

    @property
    def heading_ms(self) -> list[float]:
        """Milliseconds of each frame's heading update (empty without the estimator)."""
        return [] if self._heading is None else list(self._heading.ms)

    def _offline_heading(self) -> HeadingCalibration | None:
        """The estimate at the end of the run for the offline fills, trusted phones only."""
        if self._heading is None:
            return None
        cfg = self.config
        return self._heading.calibration(min_walk_s=cfg.heading_min_walk_s,
                                         max_std_deg=cfg.heading_max_std_deg, full=False)  # fmt: skip

    def flush(self) -> list[FrameResult]:
        """Finalise and return the frames still waiting in the lag window (end of stream)."""
        out = []
        while self._pending:
            out.append(self._result(self._pending.popleft(), final=True))
        return out

    # -- helpers --------------------------------------------------------------------------
    # -- ghosts (trackfuse.relink) ------------------------------------------------------------
    def _relink_ghosts(self, pf: PhoneFrame | None, t: float) -> dict[int, int]:
        """Young tracks near exactly one ghost take its id (`Tracker.relink`, the matcher's
        `rename`, and this pipeline's history and unemitted frames): {young id: old id}."""
        rl = self._relinker
        assert rl is not None
        if not rl.ghosts:
            return {}
        self._advance_ghosts(t, pf)  # to this frame's time, before comparing positions
        w = rl.config.window_s
        young = self.tracker.young_tracks(w)
        if len(young) == 0:
            return {}
        cands = set(self.tracker.reid_candidates().ids.tolist())
        phones = [str(p or "") for p in young.phone_ids.tolist()]
        rz = None
        range_z = getattr(self.matcher, "range_z", None)
        if callable(range_z):
            rz = {g.phone: range_z(g.phone, young.layouts, pf) for g in rl.ghosts.values()}
        first = young.layouts.copy()  # each young track's first seen box (born now: its box)
        first_t = np.full(len(young), float(young.t))
        for i, tid in enumerate(young.ids.tolist()):
            h = self._hist.get(int(tid))
            if h is not None:
                obs = [(t, lay) for t, lay, ob in zip(h.times, h.layouts, h.observed) if ob]
                if obs:
                    first_t[i], first[i] = obs[0]
        edge = rl.at_edge(first)
        # direction of walking since birth: first seen box -> now, over min_track_s at least
        g0, g1 = rl.ground(first), rl.ground(young.layouts)
        dx, dz = g1[:, 0] - g0[:, 0], g1[:, 1] - g0[:, 1]
        span = float(young.t) - first_t
        with np.errstate(invalid="ignore", divide="ignore"):
            walks = (span >= rl.config.min_track_s) & (np.hypot(dx, dz) / span >= 0.3)
            heading = np.where(walks, np.degrees(np.arctan2(dx, dz)), np.nan)
            speed = np.where(span >= rl.config.min_track_s, np.hypot(dx, dz) / span, np.nan)
        others = None
        if rl.config.rivals:
            from trackfuse.tracker import TrackStatus

            snap = self.tracker.snapshot()
            seen = (snap.status == TrackStatus.TRACKED) & (snap.states == State.OBSERVED)
            others = (snap.ids[seen], snap.first_t[seen], snap.layouts[seen])
        margin = None
        evidence_of = getattr(self.matcher, "evidence_of", None)
        if callable(evidence_of):
            evs = [evidence_of(int(tid)) for tid in young.ids.tolist()]
            margin = {}
            for g in rl.ghosts.values():
                margin[g.phone] = np.array([
                    e.get(g.phone, 0.0) - max([v for p, v in e.items() if p != g.phone],
                                              default=0.0)
                    for e in evs
                ])  # fmt: skip
        ghost_phone = {tid: g.phone for tid, g in rl.ghosts.items()}  # (match ends the ghosts)
        mapping = rl.match(young.ids, young.first_t, young.layouts, phones, cands, edge, rz,
                           heading, others, margin, speed)  # fmt: skip
        if not mapping:
            return {}
        self.tracker.relink(mapping, w)
        rename = getattr(self.matcher, "rename", None)
        for new, old in mapping.items():
            if callable(rename):
                rename(new, old)
            self._adopt(new, old, "ghost", ghost_phone.get(old, ""),
                        self.tracker.relinked_frames[new])  # fmt: skip
        return mapping

    def _adopt(self, new: int, old: int, kind: str, phone: str, frames: tuple[int, int]) -> None:
        """Track `new` became `old` (a `kind` join through `phone` between `frames`, old's last
        observed frame and new's first, `Tracker.relinked_frames`, logged in `joins`; phone
        "" takes the histories'): merge its history into old's; in the frames not emitted
        yet, new's row takes old's place where old has none, or where new's is emitted and
        either observed or old's is not emitted (an observed row replaces old's extension
        box, which leaves the whole-run extension too); new's own extension frames join
        old's."""
        h_new = self._hist.pop(new, None)
        h_old = self._hist.get(old)
        phone = phone or (h_new.phone if h_new is not None else "") or (
            h_old.phone if h_old is not None else "")  # fmt: skip
        self._joins_online.append(Join(kind, old, new, frames[0], frames[1], phone))
        if h_new is not None and h_old is None:
            self._hist[old] = h_new
        elif h_new is not None and h_old is not None:
            rows = {f: (t, lay, ob) for f, t, lay, ob in
                    zip(h_old.frames, h_old.times, h_old.layouts, h_old.observed)}  # fmt: skip
            for f, t, lay, ob in zip(h_new.frames, h_new.times, h_new.layouts, h_new.observed):
                if ob or f not in rows:
                    rows[f] = (t, lay, ob)
            w = self._window
            h = self._new_history()
            for f in sorted(rows)[-w:]:
                t, lay, ob = rows[f]
                h.frames.append(f)
                h.times.append(t)
                h.layouts.append(lay)
                h.observed.append(ob)
            h.last_obs_frame, h.last_obs_t = h_new.last_obs_frame, h_new.last_obs_t
            h.last_score = h_new.last_score
            h.phone = h_new.phone or h_old.phone
            h.hidden_since_t, h.extending = h_new.hidden_since_t, h_new.extending
            self._hist[old] = h
        ext = self._extended.pop(old, {})  # (only ever filled when the pipeline keeps history)
        for rec in self._pending:
            row = rec.rows.pop(new, None)
            if row is None:
                continue
            mine = rec.rows.get(old)
            seen = row.state == int(State.OBSERVED)
            if mine is None or (row.emit and (seen or not mine.emit)):
                rec.rows[old] = row  # the young track's emitted row wins over old's hidden one
                if seen:  # a frame the person was seen in is no extension frame
                    ext.pop(rec.frame, None)
        for f, row in self._extended.pop(new, {}).items():  # the young track's own extension
            ext.setdefault(f, row)
        if ext:
            self._extended[old] = ext

    def _update_ghosts(self, k: int, t: float, pf: PhoneFrame | None) -> None:
        """Start a ghost for each phone track hidden this frame, end those seen again or whose
        phone another track now holds in view, walk the rest to time t."""
        rl = self._relinker
        assert rl is not None and self._heading is not None
        if pf is not None:
            rl.observe_phones(t, pf.ids.tolist(), pf.imu)
        held = self._held_phones()
        seen = {tid for tid, h in self._hist.items() if h.last_obs_frame == k}
        rl.end(seen & set(rl.ghosts))
        for tid, h in self._hist.items():
            if tid in seen or tid in rl.ghosts or not h.phone or h.hidden_since_t != t:
                continue
            obs = np.array(h.observed, bool)
            if not obs.any():
                continue
            lay = np.array(h.layouts)[obs]
            ev = getattr(self.matcher, "evidence", None)
            e = float(ev(tid, h.phone)) if callable(ev) else float("nan")
            rl.start(tid, h.phone, h.last_obs_t, lay, np.array(h.times)[obs], e)
        for tid in list(rl.ghosts):
            owner = held.get(rl.ghosts[tid].phone)
            if owner is not None and owner != tid and owner in seen:
                rl.end([tid])
        self._advance_ghosts(t, pf)

    def _advance_ghosts(self, t: float, pf: PhoneFrame | None) -> None:
        """Walk every ghost to time t along its phone's current trusted bearing."""
        rl = self._relinker
        assert rl is not None and self._heading is not None
        if not rl.ghosts:
            return
        cfg = self.config
        cal = self._heading.calibration(min_walk_s=cfg.heading_min_walk_s,
                                        max_std_deg=cfg.heading_max_std_deg, full=False)  # fmt: skip
        bearing: dict[str, tuple[float, float]] = {}
        if pf is not None:
            col = {p: j for j, p in enumerate(pf.ids.tolist())}
            for g in rl.ghosts.values():
                j = col.get(g.phone)
                if j is not None and g.phone not in bearing:
                    b, sd = cal.direction(g.phone, pf.imu[j, QUAT])
                    bearing[g.phone] = (float(b), float(sd))
        rl.advance(t, bearing)

    def _detect(self, x: Any, k: int) -> Detections:  # noqa: ANN401
        if isinstance(x, Detections):
            return x
        if self.detector is None:
            raise ValueError(
                "step() got no Detections and the pipeline has no detector "
                f"(got {type(x).__name__})"
            )
        try:
            dets = self.detector.detect(x, k)
            if not isinstance(dets, Detections):
                raise TypeError(f"detector returned {type(dets).__name__}, not Detections")
            return dets
        except Exception as exc:
            if self.config.detector_errors == "raise":
                raise
            self.detector_failures += 1
            warnings.warn(
                f"frame {k}: detector failed ({type(exc).__name__}: {exc}); frame tracked "
                "without detections",
                RuntimeWarning,
                stacklevel=3,
            )
            return Detections.empty()

    def _new_history(self) -> _History:
        w = self._window
        return _History(deque(maxlen=w), deque(maxlen=w), deque(maxlen=w), deque(maxlen=w))

    @staticmethod
    def _push(h: _History, k: int, t: float, lay: F64, obs: bool) -> None:
        if h.frames and h.frames[-1] == k:
            return
        h.frames.append(k)
        h.times.append(t)
        h.layouts.append(lay if obs else np.full(5, np.nan))
        h.observed.append(obs)

    def _note_phones(self, pf: PhoneFrame | None, t: float) -> None:
        if pf is None:
            return
        fresh = np.isfinite(pf.ftm[:, 0]) | np.isfinite(pf.rssi)
        age = np.where(np.isfinite(pf.wifi_age), pf.wifi_age, 0.0)
        for pid, ok, a in zip(pf.ids.tolist(), fresh.tolist(), age.tolist()):
            if ok:
                self._last_wifi_t[pid] = max(self._last_wifi_t.get(pid, -np.inf), t - a)

    def _phone_silent(self, pid: str, t: float) -> bool:
        last = self._last_wifi_t.get(pid)
        wifi_silent = last is None or t - last > self.config.phone_silence_s
        pf = self._phone_ring[-1][1] if self._phone_ring else None
        imu_now = False
        if pf is not None and pid in set(pf.ids.tolist()):
            imu_now = bool(np.isfinite(pf.imu[pf.index_of(pid)]).any())
        return wifi_silent and not imu_now

    def _held_phones(self) -> dict[str, int]:
        """phone id -> the track that holds it: the matcher's current assignment, else the
        phone's last owner (a hidden person's phone stays with its track until another track
        takes it)."""
        m = self.matcher
        if m is None:
            return {}
        assignment = getattr(m, "assignment", None)
        out: dict[str, int] = {}
        last_owner = getattr(m, "last_owner", None)
        if callable(last_owner):
            for h in self._hist.values():
                if h.phone and h.phone not in out:
                    owner = last_owner(h.phone)
                    if owner is not None:
                        out[h.phone] = int(owner)
        if isinstance(assignment, dict):
            out.update({str(p): int(t) for t, p in assignment.items()})
        return out

    def _may_extend(self, h: _History, t: float) -> bool:
        cfg = self.config
        if not (cfg.extend_hidden and self.infiller is not None and h.phone and h.extending):
            return False
        if h.hidden_since_t is not None and t - h.hidden_since_t > cfg.max_extend_s:
            h.extending = False
            return False
        if self._phone_silent(h.phone, t):
            h.extending = False
            return False
        return True

    def _fill_windows(self, windows: list[tuple[str, int, Any]], k: int) -> None:
        """One batched infiller call for every extension and closed gap of frame k."""
        w = self._window
        b = len(windows)
        frames = np.zeros((b, w), np.int64)
        ring = {f: pf for f, pf in self._phone_ring}
        stride = self._stride
        ahead = min(stride - 1, w - 1)
        n_hist = np.zeros(b, np.int64)  # history frames in each window
        rows = []
        for i, (kind, tid, _) in enumerate(windows):
            h = self._hist[tid]
            n = len(h.frames)
            skip = max(0, n + ahead - w) if kind == "ext" else 0
            m = n - skip
            n_hist[i] = m
            extra = ahead if kind == "ext" else 0
            lay = np.full((m + extra, 5), np.nan)
            lay[:m] = np.array(h.layouts)[skip:]
            mask = np.zeros(m + extra, bool)
            mask[:m] = np.array(h.observed)[skip:]
            times = np.empty(m + extra)
            times[:m] = np.array(h.times)[skip:]
            frames[i, :m] = np.array(h.frames)[skip:]
            if extra:
                # hidden frames ahead, at the track's frame interval
                dt = float(np.median(np.diff(h.times))) if n > 1 else 1.0 / self.tracker.frame_rate
                dt = dt if dt > 0 else 1.0 / self.tracker.frame_rate
                times[m:] = h.times[-1] + dt * np.arange(1, ahead + 1)
                frames[i, m : m + ahead] = k + np.arange(1, ahead + 1)
            phone = None
            if self.matcher is not None and h.phone:
                phone = np.full((m + extra, N_PHONE), np.nan)
                for j, f in enumerate(list(h.frames)[skip:]):
                    pf = ring.get(f)
                    if pf is not None and h.phone in set(pf.ids.tolist()):
                        phone[j] = pf.features()[pf.index_of(h.phone)]
            rows.append((lay, mask, times, phone))
        batch = InfillBatch.pack(
            rows, self.tracker.image_size, length=w,
            phone_channels=N_PHONE if self.matcher is not None else None,
        )  # fmt: skip
        mask = batch.mask
        if not mask.any(axis=1).any():
            return
        if self._heading is not None:  # each matched window's bearing (24 phone channels)
            phones = [self._hist[tid].phone or None for _, tid, _ in windows]
            cfg = self.config
            cal = self._heading.calibration(min_walk_s=cfg.heading_min_walk_s,
                                            max_std_deg=cfg.heading_max_std_deg, full=False)  # fmt: skip
            batch = _batch_with_bearing(batch, cal, phones)
        self.fill_calls += 1
        res = self._filler.fill(batch)  # type: ignore[union-attr]
        out = np.asarray(res.layouts, np.float64)
        spread = None if res.spread is None else np.asarray(res.spread, np.float64)
        pending = {r.frame: r for r in self._pending}
        oldest_open = k - self._lag
        for i, (kind, tid, _) in enumerate(windows):
            h = self._hist[tid]
            m = int(n_hist[i])
            if kind == "ext":
                cols = [m - 1]
                for j in range(m, m + ahead):
                    sp = spread[i, j] if spread is not None else np.full(5, np.nan)
                    h.ahead[int(frames[i, j])] = (out[i, j].copy(), np.asarray(sp).copy())
            else:
                cols = [j for j in range(m) if not mask[i, j] and frames[i, j] >= oldest_open]
            for j in cols:
                f = int(frames[i, j])
                rec = pending.get(f)
                if rec is None:
                    continue
                sp = spread[i, j] if spread is not None else np.full(5, np.nan)
                self._apply(kind, tid, h, rec, out[i, j], sp)

    def _use_ahead(self, h: _History, tid: int, rec: _FrameRec, k: int) -> bool:
        """Apply the box predicted ahead for frame k, if any (True: no new call needed)."""
        got = h.ahead.pop(k, None)
        if got is None:
            h.ahead.clear()  # stale (a frame was skipped): predict afresh
            return False
        self._apply("ext", tid, h, rec, got[0], got[1])
        return True

    def _apply(self, kind: str, tid: int, h: _History, rec: _FrameRec, new: F64, sp: F64) -> None:
        """Write a filled layout into frame record `rec` (checks, spread bound, state)."""
        if tid not in rec.rows:
            rec.rows[tid] = _Row(np.full(5, np.nan), int(State.OCCLUDED), int(Source.KALMAN),
                                 h.last_score, h.phone, np.full(5, np.nan), False)  # fmt: skip
        row = rec.rows[tid]
        if not np.isfinite(new[:4]).all() or new[2] <= 0 or new[3] <= 0:
            return
        if kind == "ext" and np.isfinite(sp[:2]).all():
            if max(sp[0], sp[1]) > self._spread_frac * new[3]:
                h.extending = False
                h.ahead.clear()
                return
        new = np.asarray(new, np.float64).copy()
        if not np.isfinite(new[4]):
            new[4] = row.layout[4]
        row.layout, row.source, row.spread, row.emit = new, int(Source.PREDICTED), sp, True
        row.state = int(self._state_of(new))
        if kind == "ext" and self._keep:
            self._extended.setdefault(tid, {})[rec.frame] = row

    def _state_of(self, layout: F64) -> State:
        tr = self.tracker
        return State(
            int(hidden_states(layout[None], tr.image_size, tr.config.out_of_view_fraction)[0])
        )

    def _emit(self) -> FrameResult:
        lag = self._lag
        newest = self._pending[-1]
        if len(self._pending) > lag:
            rec = self._pending.popleft()
            res = self._result(rec, final=True)
            if lag == 0:
                return res
            return dataclasses.replace(res, latest=self._result(newest, final=False))
        return dataclasses.replace(
            FrameResult.empty(0, newest.t, final=False), latest=self._result(newest, final=False)
        )

    @staticmethod
    def _result(rec: _FrameRec, *, final: bool) -> FrameResult:
        rows = [(tid, r) for tid, r in sorted(rec.rows.items()) if r.emit]
        if not rows:
            return FrameResult.empty(rec.frame, rec.t, final=final)
        return FrameResult(
            rec.frame,
            rec.t,
            np.array([tid for tid, _ in rows], np.int64),
            np.array([r.layout for _, r in rows]),
            np.array([r.state for _, r in rows], np.int8),
            np.array([r.source for _, r in rows], np.int8),
            np.array([r.score for _, r in rows]),
            np.array([r.phone for _, r in rows], dtype=object),
            np.array([r.spread for _, r in rows]),
            final,
        )

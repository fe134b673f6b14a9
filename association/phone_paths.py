"""Offline phone identities as one hidden path per phone: who carries it, window by window.

`association.offline` scores each (track, phone) pair over the whole track and assigns
greedily; long wrong tracks outscore short right ones, a phone's unknown FTM offset is
re-estimated per pair, and nothing says how sure an assignment is. Here each phone's owner is a
hidden state that moves over the sequence in windows of `PathConfig.window_s` seconds:

- states: the N tracks, plus "not tracked" (the owner is undetected, out of view or never
  confirmed); a switch between states costs `switch_prob` per window (a person's track ends
  and the next fragment begins);
- emissions: the log-likelihood ratio of the phone's readings in the window given that the
  owner is that track against given that the owner is someone else (0 where the track is not
  observed in the window, as for "not tracked"):

  - range: the window median of ftm - b - r_track, with b the phone's constant FTM offset
    (uncalibrated Android phones range 1.5-2.5 m long, `trackfuse.sim.ftm_error`), scored by
    a Gaussian of scale sigma_w (plus NLOS and outlier components) against the density of "somebody else" at the phone's range:
    a kernel density over the ranges of everybody tracked in the window, plus a floor for
    the people nobody tracks. In a crowd at one range a fitting track is worth little (at
    most about log of the people in the window); a lone person at that range is worth more.
    sigma_w^2 = multipath^2 (the correlated multipath bias does not average out within a
    window) + (track depth std)^2 / n + (white std)^2 / n; a longer reading (NLOS) is a
    mixture component of mean `nlos_mean_m`;
  - motion: does the phone walk when the track walks (`costs.moving_probability` of the
    track's ground speed against the phone's gait energy), and turn: the heading change of the
    track's ground path against the phone's, per frame, both as in `association.costs`;
  - learned: `association.learned_match`'s log-likelihood ratio of a 5 s window centred on
    this one (a 69-parameter MLP on offset-free range, gait and turn features), shared out by
    this window's part of it and weighted by `learned_weight` (3 by default; 0: physics alone);
  - every term is multiplied by `temper` (< 1: neighbouring windows are correlated, and so
    are the frames of a window; summing them as independent overstates the evidence);
- the offset b of each phone is not estimated per pair: it is a parameter of the phone's
  path, on a grid over `offset_range_m`, and the posterior is averaged over the grid with the
  weight of each b's marginal likelihood (the forward algorithm), so one phone has one offset
  whatever the track.

Forward-backward gives, for every window, the posterior probability that each track carries
the phone. A track takes the phone when the mean posterior over its observed windows is at
least `PathConfig.accept` (abstention: two people walking together share the posterior and
neither reaches it); raising `accept` trades owner coverage for identity precision. One phone
is on at most one of two tracks seen at the same time (`overlap_s`) by this track-wide rule,
and on at most one track per window by the window labels. The pipeline's final per-frame
labels are per window (`label_windows`, `PathConfig.label_windows`): a window's frames carry
the phone whose posterior there is at least `window_accept`, on a track that leans to that
phone overall (`window_track_accept`); `window_accept` is the operating point of the
IDP-vs-coverage curve of `trackfuse experiments association`.

    post = phone_posteriors(tracks, tables, camera, frame_rate=fps)     # PhonePosterior
    got = assign_from_posteriors(tracks, post, config)                  # {track id: phone}
    labelled = label_windows(tracks, post, config.window_accept)        # Track.phones per frame
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from trackfuse import geometry as geo
from trackfuse.association import costs as C
from trackfuse.association import imu_features as imf
from trackfuse.config import Config, bounded
from trackfuse.types import State, Track

F64 = NDArray[np.float64]

__all__ = [
    "PathConfig",
    "PhonePosterior",
    "assign_from_posteriors",
    "label_windows",
    "phone_posteriors",
]

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True, kw_only=True)
class PathConfig(Config):
    """Settings of the phone paths (module docstring).

    Attributes:
        window_s: window length, s. Shorter windows follow a phone across fragments more
            finely; longer ones give each window more readings.
        switch_prob: probability per window that the phone's owner changes state (a track
            ends, the next fragment starts). Raising it lets the path jump between people
            more easily.
        untracked_prior: initial probability that the owner is not tracked.
        offset_range_m: (lo, hi) prior interval of a phone's constant FTM offset, m. Real
            Android RTT reads 1.8-2.4 m long without a calibration offset; the grid reaches 4 m
            so that a phone near its top is not pushed to the edge (widening it from 3 m raised
            the real tune IDP, docs/phone-identity.md). The evidence is computed for every
            offset of the grid (one per `offset_step_m`), so a wider grid costs time in
            proportion.
        offset_step_m: grid step of the offset, m.
        multipath_std_m: std of the FTM's slowly varying bias within a window, m.
        white_std_m: std of one FTM reading around that bias, m.
        depth_rel_std, depth_rel_std_per_m: the track range's relative std at 0 m and its
            growth per metre (monocular depth from box height).
        depth_samples_per_s: independent depth samples per second of observed track (the
            tracker smooths depth, so its frames are not independent).
        nlos_prob, nlos_mean_m, nlos_std_m: the NLOS component of the range residual
            (readings lengthened by a blocked line of sight).
        floor_share: the "somebody else" range density is a kernel density over the
            tracked people's ranges in the window plus this share spread evenly up to the
            farthest range (people nobody tracks). Larger: a lone fitting track vouches less.
        outlier_prob: share of windows whose residual is anything (a wrong depth, a reading
            burst); larger tolerates more but lets a wrong offset fit more windows.
        temper: multiplies every window's evidence (correlated windows).
        motion_weight, turn_weight: weights of the motion and turn evidence per frame at 10 Hz
            (0 drops the term).
        motion_window_s: baseline of the ground speed and of the turns, s (also the phone's
            gait-energy window).
        motion_smooth: take the ground speed and turns from each track's positions averaged
            over `motion_window_s` (centred) instead of the raw ones. A far person's monocular
            ground position jitters by tenths of a metre per frame; over the raw 1 s baseline a
            standing person then "walks" at 0.6-0.9 m/s (MOT17-04 at 20 m) and the motion
            evidence turns against the true owner. Off by default (below).
        speed_noise_aware: with `motion_smooth`, subtract each track's speed noise floor
            (from its frame-to-frame jitter) before the moving probability and the turn gate,
            and widen the moving probability's softness by it. Window-level AUC of the motion
            evidence, owner against the people tracked beside them
            (`python -m trackfuse.experiments.motion_cue`): real-trajectory tune 0.585 at the
            defaults, 0.685 with both and a 2 s window; simulated tune 0.562 and 0.629. End to
            end on the two tune splits no weight of the sharper term was better on both
            (docs/phone-identity.md, "The motion cue"), so both stay off.
        learned_weight: weight of `association.learned_match`'s per-window LLR (its windows
            centred on each of these; 0 leaves it out, physics alone). Larger weights let
            the learned function's view (range dynamics, gait, turns over 5 s) outvote the
            range likelihood: more owner coverage where people stand at one range for long,
            and, far above 3, less precision (docs/phone-identity.md, "The learned term in
            the paths", where 3 was chosen with `window_accept` 0.98 on the tune splits).
        accept: least mean posterior over a track's observed windows for it to take the phone
            (> 0.5: at most one of two tracks seen together).
        min_windows: least observed windows (with a range) for a track to take a phone.
        overlap_s: two tracks observed together longer than this are different people and
            may not share a phone.
        join_veto: with `PipelineConfig.offline_method` "hybrid", a track keeps the greedy
            scores' phone for joining only when its mean posterior for that phone is at
            least this (0: every greedy join stands). Raising it joins fewer fragments, and
            fewer of two different people: at 0, 44 of the 71 phone joins on simulated tune
            scenes joined two people, at 0.2 (chosen there, with `MatcherConfig.reid_score`
            20) 13 of 60, and 0.5 was level on HOTA with fewer right joins; on the
            real-trajectory test split 19 of 21 against 1 of 3 (docs/phone-identity.md,
            "Joins").
        cut_tracks: cut tracks where the phones say they changed person (`split_points`)
            before deciding. Off by default: on the nine simulated campus test scenes the cuts
            cost more switches than they fixed (IDSW 111 -> 124, HOTA 0.584 -> 0.557).
        split_accept, split_windows: `split_points`' accept and min_windows.
        label_windows: label the frames of each window of a track with the phone whose
            posterior there is at least `window_accept` (`label_windows`), instead of the
            whole track with the phone `accept` gave it. A tracker's id swap inside a track
            then takes the phone off the frames after it when the paths follow the phone
            elsewhere, and a track the phone's path runs through for a while carries it there
            only. Chosen on the tune splits (docs/phone-identity.md, "Window labels").
        window_accept: least posterior of a window's phone for its frames to carry it
            (> 0.5: one phone on at most one track per window). Raising it trades owner
            coverage for identity precision, like `accept`.
        window_track_accept: least mean posterior of that phone over the track's observed
            windows for its windows to carry it: a wrong track the path passes through with
            a short confident stretch stays unlabelled. 0 labels every confident window.
    """

    window_s: float = bounded(1.0, 0.05, 60.0, "window length, s")
    switch_prob: float = bounded(0.02, 1e-9, 0.5, "owner change per window")
    untracked_prior: float = bounded(0.5, 1e-6, 1.0 - 1e-6, "initial P(untracked)")
    offset_range_m: tuple[float, float] = (-0.3, 4.0)
    offset_step_m: float = bounded(0.1, 0.01, 10.0, "offset grid step, m")
    multipath_std_m: float = bounded(0.5, 0.0, 20.0, "FTM bias std within a window, m")
    white_std_m: float = bounded(0.3, 0.0, 20.0, "FTM reading std, m")
    depth_rel_std: float = bounded(0.04, 0.0, 2.0, "relative track range std at 0 m")
    depth_rel_std_per_m: float = bounded(0.005, 0.0, 1.0, "growth of it per metre")
    depth_samples_per_s: float = bounded(5.0, 0.01, 1000.0, "independent depth samples / s")
    nlos_prob: float = bounded(0.15, 0.0, 0.99, "share of NLOS windows")
    nlos_mean_m: float = bounded(1.5, 0.0, 50.0, "mean NLOS lengthening, m")
    nlos_std_m: float = bounded(1.0, 0.01, 50.0, "std of the NLOS lengthening, m")
    floor_share: float = bounded(0.2, 1e-6, 1.0, "share of untracked people's ranges")
    outlier_prob: float = bounded(0.05, 0.0, 0.5, "share of outlier windows")
    temper: float = bounded(0.6, 0.0, 10.0, "evidence multiplier")
    motion_weight: float = bounded(0.2, 0.0, 100.0, "motion evidence weight")
    turn_weight: float = bounded(0.2, 0.0, 100.0, "turn evidence weight")
    motion_window_s: float = bounded(1.0, 0.05, 60.0, "speed / turn baseline, s")
    motion_smooth: bool = False
    speed_noise_aware: bool = False
    learned_weight: float = bounded(3.0, 0.0, 100.0, "weight of the learned matching term")
    accept: float = bounded(0.8, 0.0, 1.0, "least mean posterior")
    min_windows: int = bounded(2, 1, 10**6, "least observed windows", integer=True)
    overlap_s: float = bounded(0.5, 0.0, 1e6, "common seconds of different people")
    cut_tracks: bool = False
    join_veto: float = bounded(0.2, 0.0, 1.0, "least posterior for a greedy join")
    split_accept: float = bounded(0.8, 0.5, 1.0, "posterior that labels a window for cuts")
    split_windows: int = bounded(3, 1, 10**6, "least windows on each side of a cut", integer=True)
    label_windows: bool = True
    window_accept: float = bounded(0.98, 0.5, 1.0, "least window posterior for a label")
    window_track_accept: float = bounded(0.5, 0.0, 1.0, "least track posterior for a label")

    def __post_init__(self) -> None:
        super().__post_init__()
        lo, hi = self.offset_range_m
        if not -20.0 <= lo <= hi <= 50.0:
            raise ValueError(
                f"PathConfig.offset_range_m must be -20 <= lo <= hi <= 50, got {self.offset_range_m}"
            )


@dataclass(frozen=True, eq=False)
class PhonePosterior:
    """Per-window posteriors of every phone's owner.

    Attributes:
        track_ids: (N,) the tracks' ids (the state order; state N is "not tracked").
        phone_ids: (P,) phone ids.
        windows: (K + 1,) frame-index edges of the K windows (0-based frame rows).
        post: (P, K, N + 1) posterior probability of each state per window.
        observed: (N, K) the track has a range in the window.
        offset_m: (P,) posterior-mean FTM offset of each phone, m.
        offset_std_m: (P,) its posterior std, m.
        log_evidence: (P,) log marginal likelihood ratio against "never tracked".
    """

    track_ids: NDArray[np.int64]
    phone_ids: list[str]
    windows: NDArray[np.int64]
    post: F64
    observed: NDArray[np.bool_]
    offset_m: F64
    offset_std_m: F64
    log_evidence: F64

    def track_scores(self) -> F64:
        """(N, P) mean posterior of each phone over each track's observed windows (0 where
        the track has none)."""
        obs = self.observed.astype(np.float64)  # (N, K)
        n = obs.sum(axis=1)
        tot = np.einsum("nk,pkn->np", obs, self.post[:, :, :-1]) if self.post.size else (
            np.zeros((len(self.track_ids), len(self.phone_ids))))  # fmt: skip
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n[:, None] > 0, tot / np.maximum(n[:, None], 1.0), 0.0)


def _window_edges(n_frames: int, frame_rate: float, window_s: float) -> NDArray[np.int64]:
    step = max(1, int(round(window_s * frame_rate)))
    edges = np.arange(0, n_frames, step, dtype=np.int64)
    return np.r_[edges, n_frames].astype(np.int64)


def _window_reduce(x: F64, edges: NDArray[np.int64], how: str) -> F64:
    """(..., F) -> (..., K) per window: "median" (NaN-aware), "sum" (NaN as 0), "count"."""
    k = len(edges) - 1
    out = np.full(x.shape[:-1] + (k,), np.nan if how == "median" else 0.0)
    step = int(edges[1] - edges[0]) if k else 1
    full = k - 1 if k and edges[-1] - edges[-2] != step else k
    if full > 0:
        body = x[..., : full * step].reshape(x.shape[:-1] + (full, step))
        out[..., :full] = _reduce(body, how)
    for w in range(full, k):
        out[..., w] = _reduce(x[..., edges[w] : edges[w + 1]][..., None, :], how)[..., 0]
    return out


def _reduce(body: F64, how: str) -> F64:
    if how == "median":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmedian(body, axis=-1)
    if how == "count":
        return np.isfinite(body).sum(axis=-1).astype(np.float64)
    return np.nansum(body, axis=-1)


def _track_arrays(
    tracks: Sequence[Track], n_frames: int, camera: geo.CameraLike,
    receiver_height_m: float | None, start: int = 0,
) -> tuple[F64, F64]:  # fmt: skip
    """(N, F) range m and (N, F, 2) ground positions m on frame rows start .. start + F - 1
    (0-based), NaN where the track is not observed."""
    n = len(tracks)
    rng = np.full((n, n_frames), np.nan)
    pos = np.full((n, n_frames, 2), np.nan)
    for i, tr in enumerate(tracks):
        row = tr.frames - 1 - start
        obs = (tr.states == State.OBSERVED) & (row >= 0) & (row < n_frames)
        if not obs.any():
            continue
        lay = tr.layouts[obs]
        rng[i, row[obs]] = geo.track_range(lay, camera, receiver_height_m)
        pos[i, row[obs]] = geo.ground_positions(lay, camera)
    return rng, pos


def _log_same(med: F64, sigma: F64, cfg: PathConfig, r_max: float) -> F64:
    """log density of a window-median residual ftm - b - r_track given the same person: a
    Gaussian of scale sigma, mixed with the NLOS lengthening and with outliers spread evenly
    over [0, r_max] (light tails: a wrong offset b must not fit every window a little)."""
    z = med / sigma
    core = -0.5 * (z * z + _LOG_2PI) - np.log(sigma)
    sn = np.sqrt(sigma**2 + cfg.nlos_std_m**2)
    zn = (med - cfg.nlos_mean_m) / sn
    nlos = -0.5 * (zn * zn + _LOG_2PI) - np.log(sn)
    p, q = cfg.nlos_prob, cfg.outlier_prob
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.logaddexp(np.log1p(-p - q) + core, np.log(p) + nlos if p > 0 else -np.inf)
        return np.logaddexp(out, np.log(q / r_max) if q > 0 else -np.inf)


def _log_somebody(y: F64, r_win: F64, sigma: F64, observed: NDArray[np.bool_], cfg: PathConfig,
                  r_max: float) -> F64:  # fmt: skip
    """log density of the phone's offset-corrected range y (B, K) given that its owner is
    somebody else: a kernel density over the ranges of the people tracked in the window
    (r_win (N, K), kernels sigma (N, K)), with a `floor_share` spread evenly over
    [0, r_max] (people nobody tracks). Crowded ranges make a fitting track less telling."""
    ok = observed & np.isfinite(r_win)  # (N, K)
    n = ok.sum(axis=0)  # (K,)
    s = np.where(ok, sigma, 1.0)[None]  # (1, N, K)
    z = (y[:, None, :] - np.where(ok, r_win, 0.0)[None]) / s
    k = np.where(ok[None], np.exp(-0.5 * z * z) / (s * np.sqrt(2 * np.pi)), 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dens = np.where(n > 0, k / np.maximum(n, 1), 0.0)
    return np.log((1.0 - cfg.floor_share) * dens + cfg.floor_share / r_max)


def _phone_motion(imu: F64, times: F64, frame_rate: float, cfg: PathConfig) -> tuple[F64, F64]:
    """The phones' moving probability (gait energy) and heading change over the motion
    window, (P, F) each, on the whole frame grid (trailing windows need the past)."""
    m = max(2, int(round(cfg.motion_window_s * frame_rate)))
    p_p = C.moving_probability(imf.gait_energy(imu, m), 0.7, 0.25)
    return p_p, imf.phone_heading_change(imu, times, m)


def _smoothed_positions(pos: F64, m: int) -> tuple[F64, F64]:
    """Centred mean of each track's ground positions over m frames (N, F, 2), NaN where the
    track is unobserved, and each track's per-frame position jitter (N,) m: the robust std
    of its frame-to-frame steps / sqrt 2 (NaN-free; 0 for tracks too short to tell)."""
    ok = np.isfinite(pos).all(axis=-1)  # (N, F)
    sm = np.stack([imf.rolling_nanmean(pos[..., a], m) for a in (0, 1)], axis=-1)
    h = (m - 1) // 2  # centred: the trailing mean ending h frames later (offline: no lag)
    if h:
        sm = np.concatenate([sm[:, h:], np.full((sm.shape[0], h, 2), np.nan)], axis=1)
    sm = np.where(ok[..., None], sm, np.nan)
    step = np.diff(pos, axis=1)  # (N, F - 1, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mad = np.nanmedian(np.abs(step - np.nanmedian(step, axis=1, keepdims=True)), axis=(1, 2))
    return sm, np.nan_to_num(1.4826 * mad / np.sqrt(2.0))


def _motion_llr(
    pos: F64, times: F64, p_p: F64, p_turn: F64, frame_rate: float, edges: NDArray[np.int64],
    cfg: PathConfig,
) -> F64:  # fmt: skip
    """(N, P, K) motion + turn evidence per window, in units of 10 Hz frames; pos (N, F, 2)
    and the phones' `_phone_motion` (P, F) on the same F frames, `edges` their windows."""
    n, p, k = pos.shape[0], p_p.shape[0], len(edges) - 1
    out = np.zeros((n, p, k))
    if (cfg.motion_weight <= 0 and cfg.turn_weight <= 0) or n == 0 or p == 0:
        return out
    m = max(2, int(round(cfg.motion_window_s * frame_rate)))
    if cfg.motion_smooth:
        pos, noise = _smoothed_positions(pos, m)
    speed, heading = geo.ground_motion(pos, times, baseline_s=m / frame_rate)  # (N, F)
    per_frame = 10.0 / frame_rate
    fast, soft = speed, 0.15  # the speed the moving probability and the turn gate read
    if cfg.motion_smooth and cfg.speed_noise_aware:
        # the speed's noise floor: the mean of m jittered positions against the previous m,
        # |noise| of a 2-D Gaussian of std sigma_p sqrt(2 / m) per axis, over m frames
        s_v = noise[:, None] * np.sqrt(2.0 / m) / (m / frame_rate)  # (N, 1) m/s
        fast, soft = speed - 1.25 * s_v, np.sqrt(0.15**2 + s_v**2)
    if cfg.motion_weight > 0:
        p_t = C.moving_probability(fast, 0.4, soft)
        valid = np.isfinite(p_t)[:, None] & np.isfinite(p_p)[None]
        z = np.where(valid, (p_t[:, None] - p_p[None]) / 0.25, 0.0)
        ll = np.where(valid, C.NULL_COSTS["motion"] - C.robust_loss(z, 2.0), np.nan)
        out += cfg.motion_weight * per_frame * np.nan_to_num(_window_reduce(ll, edges, "sum"))
    if cfg.turn_weight > 0 and pos.shape[1] > m:
        tt = np.full_like(heading, np.nan)
        tt[:, m:] = imf.wrap_angle(heading[:, m:] - heading[:, :-m])
        ok = np.isfinite(tt) & (np.nan_to_num(fast) >= 0.5)
        valid = ok[:, None] & np.isfinite(p_turn)[None]
        z = np.where(valid, imf.wrap_angle(tt[:, None] - p_turn[None]) / 0.5, 0.0)
        ll = np.where(valid, C.NULL_COSTS["turn"] - C.robust_loss(z, 2.0), np.nan)
        out += cfg.turn_weight * per_frame * np.nan_to_num(_window_reduce(ll, edges, "sum"))
    return out


def _learned_llr(
    rng: F64, pos: F64, times: F64, tables, f0: int, f1: int,  # noqa: ANN001
    edges: NDArray[np.int64], observed: NDArray[np.bool_], frame_rate: float,
) -> F64:  # fmt: skip
    """(N, P, K) `association.learned_match` LLR of a window of its own length centred on each
    of ours, shared out by our window's share of it; rng, pos, times on frames f0 .. f1 - 1 of
    the tables' grid, `edges` their windows."""
    from trackfuse.association.learned_match import pair_series

    lm = _learned_model()
    n, p, k = rng.shape[0], len(tables.ids), len(edges) - 1
    out = np.zeros((n, p, k))
    if n == 0 or p == 0:
        return out
    lag = max(1, round(lm.motion_s * frame_rate))
    s = pair_series(times, rng, pos, tables.imu[:, f0:f1], tables.ftm[:, f0:f1, 0], lag)
    half = int(round(lm.window_s * frame_rate / 2))
    share = float(np.mean(np.diff(edges))) / max(1.0, 2.0 * half)
    for w in range(k):
        rows = np.flatnonzero(observed[:, w])
        if len(rows) == 0:
            continue
        mid = (edges[w] + edges[w + 1]) // 2
        sl = slice(max(0, mid - half), min(len(times), mid + half))
        sub = s.window(sl)
        sub = type(sub)(sub.times, sub.track_range[rows], sub.speed[rows], sub.turn[rows],
                        sub.ftm, sub.fresh, sub.gait, sub.phone_turn)  # fmt: skip
        llr, _ = lm.pair_llr(sub)
        out[rows, :, w] = share * llr
    return out


_LEARNED: list = []


def _learned_model():  # noqa: ANN202
    if not _LEARNED:
        from trackfuse.association.learned_match import LearnedMatch

        _LEARNED.append(LearnedMatch.load())
    return _LEARNED[0]


def _forward_backward(e: F64, switch: float, untracked: float) -> tuple[F64, F64]:
    """HMM over states (B, K, S) log emissions (the last state is "not tracked", emission 0),
    uniform switching. Returns the posteriors (B, K, S) and the log evidence (B,)."""
    b, k, s = e.shape
    lik = np.exp(e - e.max(axis=2, keepdims=True))
    shift = e.max(axis=2)  # (B, K)
    pi = np.full(s, (1.0 - untracked) / max(s - 1, 1))
    pi[-1] = untracked if s > 1 else 1.0
    alpha = np.empty((b, k, s))
    logz = np.zeros(b)
    prev = np.broadcast_to(pi, (b, s))
    stay, move = 1.0 - switch, switch / s
    for w in range(k):
        pred = prev if w == 0 else stay * prev + move * prev.sum(axis=1, keepdims=True)
        a = pred * lik[:, w]
        z = a.sum(axis=1, keepdims=True)
        a /= z
        logz += np.log(z[:, 0]) + shift[:, w]
        alpha[:, w] = a
        prev = a
    beta = np.ones((b, s))
    post = np.empty((b, k, s))
    post[:, -1] = alpha[:, -1]
    for w in range(k - 2, -1, -1):
        bl = beta * lik[:, w + 1]
        beta = stay * bl + move * bl.sum(axis=1, keepdims=True)
        beta /= beta.sum(axis=1, keepdims=True)
        g = alpha[:, w] * beta
        post[:, w] = g / g.sum(axis=1, keepdims=True)
    # the log evidence against "never tracked" (all emissions 0): logz itself
    return post, logz


#: float64 numbers per offset-grid pass of the forward-backward (bounds memory on long runs)
_GRID_BUDGET = 4_000_000
#: tracks whose per-frame evidence is computed together (bounds memory on long runs)
_TRACK_BLOCK = 32


def _evidence(
    tracks: Sequence[Track], tables, ftm: F64, camera: geo.CameraLike,  # noqa: ANN001
    receiver_height_m: float | None, edges: NDArray[np.int64], frame_rate: float,
    cfg: PathConfig,
) -> dict:  # fmt: skip
    """Per (track, phone, window): the window median of ftm - r_track "med" (N, P, K), the
    track's window median range "r_win" (N, K) and observed frames "count" (N, K), the motion
    (+ learned) evidence "motion" (N, P, K), and "r_max" (m, the ranges' reach). Computed in
    blocks of `_TRACK_BLOCK` tracks over the frames they span, so memory grows with tracks x
    windows, not tracks x frames."""
    times = np.asarray(tables.times, dtype=np.float64)
    n, p, k = len(tracks), ftm.shape[0], len(edges) - 1
    med = np.full((n, p, k), np.nan)
    r_win = np.full((n, k), np.nan)
    count = np.zeros((n, k))
    motion = np.zeros((n, p, k))
    r_top = -np.inf
    if n == 0 or k == 0:
        return {"med": med, "r_win": r_win, "count": count, "motion": motion, "r_max": 50.0}
    imu = np.asarray(tables.imu, np.float64)
    p_p, p_turn = _phone_motion(imu, times, frame_rate, cfg) if p else (ftm, ftm)
    first = np.array([int(t.frames[0]) if len(t.frames) else 1 for t in tracks]) - 1
    last = np.array([int(t.frames[-1]) if len(t.frames) else 1 for t in tracks]) - 1
    order = np.argsort(first, kind="stable")
    n_f = len(times)
    for b0 in range(0, n, _TRACK_BLOCK):
        rows = order[b0 : b0 + _TRACK_BLOCK]
        fa = int(np.clip(first[rows].min(), 0, n_f - 1))
        fb = int(np.clip(last[rows].max(), 0, n_f - 1))
        wa = int(np.searchsorted(edges, fa, side="right")) - 1
        wb = int(np.searchsorted(edges, fb, side="right")) - 1
        wa, wb = max(0, wa), min(k - 1, max(wa, wb))
        f0, f1 = int(edges[wa]), int(edges[wb + 1])
        sub = edges[wa : wb + 2] - f0
        blk = [tracks[i] for i in rows]
        rng, pos = _track_arrays(blk, f1 - f0, camera, receiver_height_m, start=f0)
        if np.isfinite(rng).any():
            r_top = max(r_top, float(np.nanmax(rng)))
        with np.errstate(invalid="ignore"):
            med[rows, :, wa : wb + 1] = _window_reduce(ftm[None, :, f0:f1] - rng[:, None], sub,
                                                       "median")  # fmt: skip
        r_win[rows, wa : wb + 1] = _window_reduce(rng, sub, "median")
        count[rows, wa : wb + 1] = _window_reduce(np.where(np.isfinite(rng), 1.0, np.nan), sub,
                                                  "count")  # fmt: skip
        if p:
            mo = _motion_llr(pos, times[f0:f1], p_p[:, f0:f1], p_turn[:, f0:f1], frame_rate,
                             sub, cfg)  # fmt: skip
            if cfg.learned_weight > 0:
                obs = count[rows, wa : wb + 1] > 0
                mo = mo + cfg.learned_weight / max(cfg.temper, 1e-9) * _learned_llr(
                    rng, pos, times[f0:f1], tables, f0, f1, sub, obs, frame_rate
                )
            motion[rows, :, wa : wb + 1] = mo
    r_max = r_top * 1.5 + 5.0 if np.isfinite(r_top) else 50.0
    return {"med": med, "r_win": r_win, "count": count, "motion": motion, "r_max": r_max}


def phone_posteriors(
    tracks: Sequence[Track],
    tables,  # noqa: ANN001  (association.offline.PhoneTables)
    camera: geo.CameraLike,
    *,
    frame_rate: float,
    config: PathConfig | None = None,
    receiver_height_m: float | None = None,
) -> PhonePosterior:
    """Every phone's owner posterior per window (module docstring).

    Args:
        tracks: N tracks (observed frames give evidence; frames 1-based on the tables' grid).
        tables: `association.offline.PhoneTables` (P phones on the F-frame grid).
        camera: the camera (intrinsics; depth in the layouts).
        frame_rate: frames per second of the grid.
    """
    cfg = config or PathConfig()
    times = np.asarray(tables.times, dtype=np.float64)
    n_frames, n, p = len(times), len(tracks), len(tables.ids)
    edges = _window_edges(n_frames, frame_rate, cfg.window_s)
    k = len(edges) - 1
    ids = np.array([t.id for t in tracks], dtype=np.int64)
    lo, hi = cfg.offset_range_m
    grid = np.arange(lo, hi + 1e-9, cfg.offset_step_m) if hi > lo else np.array([lo])
    ftm = np.asarray(tables.ftm[..., 0], dtype=np.float64).reshape(p, n_frames)  # (P, F)
    age = np.asarray(tables.age, dtype=np.float64).reshape(p, n_frames)
    fresh = np.isfinite(ftm) & (ftm > 0) & np.isfinite(age) & (age <= max(0.25, 1.5 / frame_rate))
    ftm = np.where(fresh, ftm, np.nan)
    ev = _evidence(tracks, tables, ftm, camera, receiver_height_m, edges, frame_rate, cfg)
    observed = ev["count"] > 0  # (N, K)
    if p == 0 or k == 0:
        z = np.zeros(p)
        return PhonePosterior(ids, list(tables.ids), edges, np.zeros((p, k, n + 1)), observed,
                              z, z, z)  # fmt: skip
    n_read = _window_reduce(np.where(fresh, 1.0, np.nan), edges, "count")  # (P, K)
    med, r_win, motion = ev["med"], ev["r_win"], ev["motion"]
    n_depth = np.maximum(1.0, ev["count"] / frame_rate * cfg.depth_samples_per_s)  # (N, K)
    rel = cfg.depth_rel_std + cfg.depth_rel_std_per_m * np.nan_to_num(r_win)
    var_d = (rel * np.nan_to_num(r_win)) ** 2 / n_depth  # (N, K)
    var = (
        cfg.multipath_std_m**2 + var_d[:, None] + cfg.white_std_m**2 / np.maximum(n_read, 1.0)[None]
    )  # (N, P, K)
    sigma = np.sqrt(np.maximum(var, 1e-6))
    has = np.isfinite(med)
    post = np.zeros((p, k, n + 1))
    off_m = np.zeros(p)
    off_s = np.zeros(p)
    logev = np.zeros(p)
    ftm_med = _window_reduce(ftm, edges, "median")  # (P, K)
    r_max = ev["r_max"]
    chunk = max(1, int(_GRID_BUDGET // max(1, k * (n + 1))))  # offsets per pass (memory)
    for j in range(p):
        acc = np.zeros((k, n + 1))
        lz_all = np.empty(len(grid))
        top = -np.inf
        for g0 in range(0, len(grid), chunk):
            g = grid[g0 : g0 + chunk]
            same = _log_same(med[:, j][None] - g[:, None, None], sigma[None, :, j], cfg, r_max)
            y = ftm_med[j][None] - g[:, None]  # (b, K)
            other = _log_somebody(y, r_win, sigma[:, j], observed, cfg, r_max)  # (b, K)
            other = np.where(np.isfinite(other), other, 0.0)  # no reading: the same for all
            llr = same - other[:, None, :]
            llr = np.where(has[None, :, j], llr, 0.0) + motion[None, :, j]
            llr = np.where(observed[None], cfg.temper * llr, 0.0)
            # absolute log-likelihoods: "not tracked" (and every unobserved track) explains
            # the reading by the somebody-else density, which depends on the offset b too
            e = np.concatenate([llr.transpose(0, 2, 1), np.zeros((len(g), k, 1))], axis=2)
            e = e + other[:, :, None]
            pb, lz = _forward_backward(e, cfg.switch_prob, cfg.untracked_prior)
            lz_all[g0 : g0 + len(g)] = lz
            m = max(top, float(lz.max()))
            acc = acc * np.exp(top - m) + np.einsum("b,bks->ks", np.exp(lz - m), pb)
            top = m
        wb = np.exp(lz_all - lz_all.max())
        wb /= wb.sum()
        post[j] = acc / acc.sum(axis=1, keepdims=True)
        off_m[j] = float(wb @ grid)
        off_s[j] = float(np.sqrt(max(wb @ (grid - off_m[j]) ** 2, 0.0)))
        logev[j] = float(lz_all.max() + np.log(np.mean(np.exp(lz_all - lz_all.max()))))
    return PhonePosterior(ids, list(tables.ids), edges, post, observed, off_m, off_s, logev)


def assign_from_posteriors(
    tracks: Sequence[Track],
    posterior: PhonePosterior,
    config: PathConfig | None = None,
    *,
    frame_rate: float = 10.0,
    accept: float | None = None,
) -> dict[int, str]:
    """Track id -> phone id: a track takes its best phone when the phone's mean posterior over
    the track's observed windows reaches `accept` (default `config.accept`) and the track has
    at least `min_windows` of them; two tracks observed together for more than `overlap_s`
    never share a phone (the more probable one keeps it)."""
    cfg = config or PathConfig()
    thr = cfg.accept if accept is None else float(accept)
    sc = posterior.track_scores()  # (N, P)
    if sc.size == 0:
        return {}
    by_id = {t.id: t for t in tracks}
    n_obs = posterior.observed.sum(axis=1)
    overlap = int(round(cfg.overlap_s * frame_rate))
    seen = {int(t): set(by_id[int(t)].frames[by_id[int(t)].states == State.OBSERVED].tolist())
            for t in posterior.track_ids if int(t) in by_id}  # fmt: skip
    best = sc.argmax(axis=1)
    cand = [(float(sc[i, best[i]]), i, int(best[i])) for i in range(len(sc))
            if sc[i, best[i]] >= thr and n_obs[i] >= cfg.min_windows]  # fmt: skip
    cand.sort(key=lambda c: -c[0])
    taken: dict[int, list[int]] = {}
    out: dict[int, str] = {}
    for _, i, j in cand:
        tid = int(posterior.track_ids[i])
        mine = seen.get(tid, set())
        if any(len(mine & seen.get(o, set())) > overlap for o in taken.get(j, [])):
            continue
        taken.setdefault(j, []).append(tid)
        out[tid] = posterior.phone_ids[j]
    return out


def label_windows(
    tracks: Sequence[Track],
    posterior: PhonePosterior,
    accept: float | None = None,
    track_accept: float | None = None,
) -> list[Track]:
    """`tracks` with a phone per frame (`Track.phones`): a frame in window k of track n
    carries phone j when posterior.post[j, k, n] >= `accept` (> 0.5, so one phone is on at
    most one track per window) and j's mean posterior over the track's observed windows
    (`PhonePosterior.track_scores`) is at least `track_accept`, else none. Frames of every
    window count, observed or not: a gap the path stays on the track through keeps the
    phone. `phone_id` is left as it is (the track-wide decision, which the joins and the
    heading calibration use); `phones` is None where every frame carries `phone_id`. Tracks
    not in the posterior are returned unchanged. `accept` / `track_accept` None: PathConfig's
    `window_accept` / `window_track_accept`."""
    defaults = PathConfig()
    accept = defaults.window_accept if accept is None else accept
    track_accept = defaults.window_track_accept if track_accept is None else track_accept
    if not 0.5 < accept <= 1.0:
        raise ValueError(f"label_windows: accept must be in (0.5, 1], got {accept}")
    post = posterior.post  # (P, K, N + 1)
    n_phones, n_win = post.shape[:2]
    if n_phones == 0 or n_win == 0:
        return list(tracks)
    row = {int(t): i for i, t in enumerate(posterior.track_ids)}
    names = np.array(posterior.phone_ids + [""], dtype=object)  # "" (index P): no phone
    whole = posterior.track_scores()  # (N, P)
    out: list[Track] = []
    for t in tracks:
        n = row.get(t.id)
        if n is None or len(t) == 0:
            out.append(t)
            continue
        k = np.clip(np.searchsorted(posterior.windows, t.frames - 1, side="right") - 1, 0,
                    n_win - 1)  # fmt: skip
        pk = post[:, k, n]  # (P, F)
        j = pk.argmax(axis=0)
        ok = (pk.max(axis=0) >= accept) & (whole[n, j] >= track_accept)
        lab = names[np.where(ok, j, n_phones)]
        same = bool((lab == (t.phone_id or "")).all())
        out.append(replace(t, phones=None if same else lab))
    return out


def split_points(
    posterior: PhonePosterior, *, accept: float = 0.8, min_windows: int = 3
) -> dict[int, list[int]]:
    """Where a track changes person, by the phones: track id -> the 0-based frame rows
    (window starts) at which to cut it.

    Each observed window of a track gets a label: phone j when j's posterior there is at least
    `accept`, "nobody's" when every phone's is at most 1 - `accept`, else unknown. A cut goes
    between two runs of different labels (unknown windows skipped) that each last at least
    `min_windows` observed windows, at the first window of the later run: a tracker's id swap
    between a phone's owner and somebody else (or another owner). Raising `accept` or
    `min_windows` cuts less often and misses short swaps.
    """
    post = posterior.post  # (P, K, N + 1)
    out: dict[int, list[int]] = {}
    if post.size == 0:
        return out
    tp = post[:, :, :-1].transpose(2, 1, 0)  # (N, K, P)
    best = tp.argmax(axis=2)
    top = tp.max(axis=2)
    label = np.where(top >= accept, best, np.where(top <= 1.0 - accept, -1, -2))  # (N, K)
    for i, tid in enumerate(posterior.track_ids.tolist()):
        ws = np.flatnonzero(posterior.observed[i])
        lab = label[i, ws]
        keep = lab != -2
        ws, lab = ws[keep], lab[keep]
        if len(ws) < 2 * min_windows:
            continue
        # runs of equal labels
        brk = np.flatnonzero(np.diff(lab)) + 1
        starts = np.r_[0, brk]
        ends = np.r_[brk, len(lab)]
        runs = [(int(lab[a]), int(a), int(b)) for a, b in zip(starts, ends) if b - a >= min_windows]
        cuts = []
        for (l0, _, _), (l1, a1, _) in zip(runs, runs[1:]):
            if l0 != l1 and (l0 >= 0 or l1 >= 0):
                cuts.append(int(posterior.windows[ws[a1]]))
        if cuts:
            out[int(tid)] = cuts
    return out


def split_tracks(tracks: Sequence[Track], cuts: dict[int, list[int]], next_id: int) -> list[Track]:
    """`tracks` with each track of `cuts` cut at those frame rows (0-based; a piece starts at
    frame row + 1). The first piece keeps the id, later ones get ids from `next_id` on; pieces
    without an observed frame are dropped."""
    from trackfuse.stitch import track_rows

    out: list[Track] = []
    nid = int(next_id)
    for t in tracks:
        rows = cuts.get(t.id)
        if not rows:
            out.append(t)
            continue
        edges = [int(t.frames[0])] + [r + 1 for r in sorted(rows)] + [int(t.frames[-1]) + 1]
        first = True
        for a, b in zip(edges, edges[1:]):
            keep = (t.frames >= a) & (t.frames < b)
            if not (keep & (t.states == State.OBSERVED)).any():
                continue
            piece = track_rows(t, keep)
            if not first:
                piece = replace(piece, id=nid)
                nid += 1
            first = False
            out.append(piece)
    return out

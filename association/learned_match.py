"""A small learned track-phone matching function: window features that transfer, a tiny MLP.

The third-party study of issue 14 found that a large learned affinity (90k parameters)
over-fitted across scenes while a tiny learned matching function on the range generalised.
This module is the tiny one. Per (track, phone, window of `window_s` seconds) it measures
quantities that mean the same at any frame rate, FTM rate or phone calibration
(`FEATURES`), and a multilayer perceptron of a few hundred parameters turns them into a
log-likelihood ratio (LLR) "same person" vs "someone else" for the window:

- range, on the phone's fresh FTM readings only (a held reading counts once, so 30 Hz and
  7 Hz video give the same features): the residual e = r_ftm - r_track; the pair's median
  offset b and how far it lies outside the plausible constant offset `offset_prior_m`
  (uncalibrated phones read 1.5-2.5 m long); the robust scale (MAD), slope (m/s) and lag-1
  autocorrelation of e - b; the correlation of consecutive range changes and of the ranges
  themselves; how much the track's range varied; the range itself;
- motion: the moving probability of the track (ground speed) against the phone's (gait
  energy), and the correlation of speed and gait energy;
- turns: the track's heading change against the phone's over `motion_s`, on moving frames;
- availability: readings, the fraction of readings the track was seen for, motion / turn
  frames.

All offset-dependent information is in `offset_excess` (0 inside the prior): the rest is
unchanged when a constant is added to every FTM reading. Features that a window cannot
define (too few readings, no motion) are NaN and the model reads them as the training mean.

`LearnedMatch` implements the matcher's `LearnedCost` protocol (`window_cost`, used with
`MatcherConfig.weight_learned`) and a whole-track score (`track_scores`, the learned
counterpart of `association.offline.track_phone_scores`, usable by
`offline.assign_phones`). Weights ship in association/weights/learned_match.json (a few KB),
trained by `python -m trackfuse.experiments.learned_match --train`.

    lm = LearnedMatch.load()                  # the shipped weights
    m = PhoneMatcher(MatcherConfig(weight_learned=1.0), learned_cost=lm, ...)
    s = lm.track_scores(tracks, phone_tables, camera, frame_rate=30.0)   # (N, P) LLR
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse import geometry as geo
from trackfuse.association import costs as C
from trackfuse.association import imu_features as imf
from trackfuse.numeric import row_nanmedian
from trackfuse.types import State, Track

F64 = NDArray[np.float64]

__all__ = [
    "FEATURES",
    "LearnedMatch",
    "PairSeries",
    "WEIGHTS_PATH",
    "pair_series",
    "phone_motion",
    "track_motion",
    "window_features",
]

#: the feature vector of one (track, phone, window), in this order
FEATURES: tuple[str, ...] = (
    "log_readings",  # log(1 + fresh FTM readings with the track seen)
    "visible_frac",  # those readings / the phone's fresh readings in the window
    "offset_excess",  # m, the pair's median residual outside offset_prior_m (0 inside)
    "log_mad",  # log(0.05 + 1.4826 MAD of e - b), log m
    "abs_slope",  # |least-squares slope of e - b| over time, m/s (clipped at 3)
    "lag1_autocorr",  # lag-1 autocorrelation of e - b over consecutive readings
    "rate_corr",  # cosine of consecutive changes of r_ftm and r_track
    "range_corr",  # Pearson correlation of r_ftm and r_track at the readings
    "log_range_std",  # log(0.1 + std of the track's range over the window), log m
    "gait_disagree",  # mean |P(track moving) - P(phone moving)|
    "gait_corr",  # Pearson correlation of track speed and gait energy
    "motion_frac",  # frames with both speed and gait energy / frames
    "turn_disagree",  # mean |wrap(turn_track - turn_phone)| / pi on moving frames
    "turn_frac",  # moving frames with both turns / frames
    "log_range",  # log median track range at the readings, log m
)
#: features left unchanged by a constant added to every FTM reading
OFFSET_FREE: tuple[str, ...] = tuple(f for f in FEATURES if f != "offset_excess")
WEIGHTS_PATH = Path(__file__).resolve().parent / "weights" / "learned_match.json"
FORMAT = "trackfuse.learned_match/1"


def _sigmoid(x: F64) -> F64:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def track_motion(track_pos: ArrayLike, times: ArrayLike, lag: int) -> tuple[F64, F64]:
    """Ground speed and heading change of tracks from noisy positions.

    Positions are smoothed by a trailing mean over `lag` frames (monocular depth is noisy
    frame to frame), then differenced over `lag` frames.

    Args:
        track_pos: (N, T, 2) ground-plane metres, NaN where the track was not seen.
        times: (T,) seconds.
        lag: frames (>= 1), about `motion_s` seconds.
    Returns:
        speed (N, T) m/s and turn (N, T) radians (heading change over `lag` frames), NaN
        where unknown (and wherever the track was not seen).
    """
    pos = np.asarray(track_pos, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 2:
        raise ValueError(f"track_pos must be (N, T, 2), got {pos.shape}")
    if lag < 1:
        raise ValueError(f"lag must be >= 1 frame, got {lag}")
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    n, tl, _ = pos.shape
    seen = np.isfinite(pos).all(-1)
    sm = np.stack([imf.rolling_nanmean(pos[..., k], lag) for k in range(2)], -1)
    sm[~seen] = np.nan
    speed = np.full((n, tl), np.nan)
    turn = np.full((n, tl), np.nan)
    if tl <= lag:
        return speed, turn
    dt = t[lag:] - t[:-lag]
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = (sm[:, lag:] - sm[:, :-lag]) / np.where(dt > 0, dt, np.nan)[None, :, None]
    speed[:, lag:] = np.hypot(vel[..., 0], vel[..., 1])
    heading = np.full((n, tl), np.nan)
    heading[:, lag:] = np.arctan2(vel[..., 1], vel[..., 0])
    turn[:, lag:] = imf.wrap_angle(heading[:, lag:] - heading[:, :-lag])
    return speed, turn


def phone_motion(imu: ArrayLike, times: ArrayLike, lag: int) -> tuple[F64, F64]:
    """Gait energy (P, T) m/s^2 and heading change over `lag` frames (P, T) rad of phones'
    IMU (P, T, 19) at frame times (T,) s (`imu_features.gait_energy`,
    `imu_features.phone_heading_change`); NaN where unknown."""
    a = np.asarray(imu, dtype=np.float64)
    return imf.gait_energy(a, lag), imf.phone_heading_change(a, times, lag)


def centred_nanmean(x: ArrayLike, half: int) -> F64:
    """Mean of x[..., k - half : k + half + 1] along the last axis, ignoring NaN (shorter at
    the ends); NaN where x[..., k] itself is NaN. (..., T) -> (..., T)."""
    a = np.asarray(x, dtype=np.float64)
    if half <= 0:
        return a.copy()
    ok = np.isfinite(a)
    zeros = np.zeros((*a.shape[:-1], 1))
    cs = np.concatenate([zeros, np.cumsum(np.where(ok, a, 0.0), axis=-1)], axis=-1)
    cn = np.concatenate([zeros, np.cumsum(ok, axis=-1)], axis=-1)
    t = a.shape[-1]
    hi = np.minimum(np.arange(t) + half + 1, t)
    lo = np.maximum(np.arange(t) - half, 0)
    n = cn[..., hi] - cn[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        m = (cs[..., hi] - cs[..., lo]) / n
    return np.where(ok, m, np.nan)


def fresh_readings(ftm_range: ArrayLike) -> NDArray[np.bool_]:
    """(P, T) True on the frames where a phone's FTM range (P, T) m is a new reading: finite,
    >= 0 and not the same value as the frame before (a held reading counts once)."""
    fr = np.asarray(ftm_range, dtype=np.float64)
    ok = np.isfinite(fr) & (np.nan_to_num(fr, nan=-1.0) >= 0)
    prev = np.concatenate([np.full((fr.shape[0], 1), np.nan), fr[:, :-1]], axis=1)
    return ok & ~(np.isfinite(prev) & (fr == prev))


@dataclass(frozen=True, eq=False)
class PairSeries:
    """Per-frame series of N tracks and P phones on one frame grid (what windows slice).

    Attributes:
        times: (T,) s. track_range: (N, T) m (NaN unseen). speed, turn: (N, T) m/s, rad.
        ftm: (P, T) m. fresh: (P, T) bool (`fresh_readings`). gait: (P, T) m/s^2.
        phone_turn: (P, T) rad.
    """

    times: F64
    track_range: F64
    speed: F64
    turn: F64
    ftm: F64
    fresh: NDArray[np.bool_]
    gait: F64
    phone_turn: F64

    def window(self, sl: slice) -> PairSeries:
        """The frames `sl` of every series."""
        return PairSeries(
            self.times[sl], self.track_range[:, sl], self.speed[:, sl], self.turn[:, sl],
            self.ftm[:, sl], self.fresh[:, sl], self.gait[:, sl], self.phone_turn[:, sl],
        )  # fmt: skip


def pair_series(
    times: ArrayLike, track_range: ArrayLike, track_pos: ArrayLike, imu: ArrayLike,
    ftm_range: ArrayLike, lag: int,
) -> PairSeries:  # fmt: skip
    """`PairSeries` of tracks (range (N, T) m, ground positions (N, T, 2) m) and phones (IMU
    (P, T, 19), FTM range (P, T) m) at frame times (T,) s, motion over `lag` frames; the
    track range is averaged over the centred `lag` frames around each (`centred_nanmean`:
    the camera's depth error is independent frame to frame, the walker's range is not)."""
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    tr = np.asarray(track_range, dtype=np.float64)
    fr = np.asarray(ftm_range, dtype=np.float64)
    if tr.ndim != 2 or tr.shape[1] != len(t) or fr.ndim != 2 or fr.shape[1] != len(t):
        raise ValueError(
            f"track_range {tr.shape} and ftm_range {fr.shape} must be (N, {len(t)}), (P, {len(t)})"
        )
    speed, turn = track_motion(track_pos, t, lag)
    gait, pturn = phone_motion(imu, t, lag)
    # monocular depth noise is independent frame to frame: average it over +-lag/2 frames
    smooth = centred_nanmean(tr, lag // 2)
    return PairSeries(t, smooth, speed, turn, fr, fresh_readings(fr), gait, pturn)


def _nan_corr(a: F64, b: F64, ok: NDArray[np.bool_], *, centred: bool = True) -> F64:
    """Row-wise correlation of a and b (..., R) over `ok`; NaN with < 3 pairs or no spread."""
    n = ok.sum(-1)
    av, bv = np.where(ok, a, 0.0), np.where(ok, b, 0.0)
    if centred:
        with np.errstate(invalid="ignore", divide="ignore"):
            av = np.where(ok, av - av.sum(-1, keepdims=True) / np.maximum(n, 1)[..., None], 0.0)
            bv = np.where(ok, bv - bv.sum(-1, keepdims=True) / np.maximum(n, 1)[..., None], 0.0)
    sa, sb = (av * av).sum(-1), (bv * bv).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (av * bv).sum(-1) / np.sqrt(sa * sb)
    return np.where((n >= 3) & (sa > 1e-12) & (sb > 1e-12), r, np.nan)


def window_features(
    s: PairSeries,
    *,
    offset_prior_m: tuple[float, float] = (-0.5, 3.0),
    min_readings: int = 3,
) -> tuple[F64, NDArray[np.bool_]]:
    """`FEATURES` of every (track, phone) pair over the frames of `s` (one window).

    Args:
        s: the window's series (N tracks, P phones, T frames).
        offset_prior_m: (lo, hi) m, the constant FTM offsets a phone may plausibly have.
        min_readings: a pair needs this many fresh readings with its track seen.
    Returns:
        features (N, P, K) (NaN where undefined) and valid (N, P) (enough readings).
    """
    n, t_len = s.track_range.shape
    p = s.ftm.shape[0]
    k = len(FEATURES)
    out = np.full((n, p, k), np.nan)
    valid = np.zeros((n, p), bool)
    if n == 0 or p == 0 or t_len == 0:
        return out, valid
    ix = {name: i for i, name in enumerate(FEATURES)}
    lo, hi = float(offset_prior_m[0]), float(offset_prior_m[1])
    tr = s.track_range
    seen = np.isfinite(tr) & (np.nan_to_num(tr, nan=0.0) > 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rstd = np.nanstd(np.where(seen, tr, np.nan), axis=1)  # (N,)
    # the range features: every phone at once, its fresh readings packed to the front of
    # (P, R) (R the most any phone has; padding masked out of every reduction)
    fresh = np.asarray(s.fresh, bool)
    n_read = fresh.sum(1)  # (P,)
    r_max = int(n_read.max(initial=0))
    use = n_read >= min_readings
    if use.any():
        slot = np.arange(r_max)[None] < n_read[:, None]  # (P, R) real reading
        idx = np.zeros((p, r_max), np.int64)
        idx[slot] = np.nonzero(fresh)[1]  # each phone's fresh frames, in time order
        rf = np.where(slot, s.ftm[np.arange(p)[:, None], idx], 0.0)  # (P, R)
        rt = tr[:, idx]  # (N, P, R)
        ok = seen[:, idx] & (slot & use[:, None])[None]  # (N, P, R)
        nv = ok.sum(-1)  # (N, P)
        valid = nv >= min_readings
        tt = s.times[idx]  # (P, R)
        e = np.where(ok, rf[None] - rt, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            b = row_nanmedian(e)  # (N, P)
            mad = 1.4826 * row_nanmedian(np.abs(e - b[..., None]))
            med_r = row_nanmedian(np.where(ok, rt, np.nan))
        out[..., ix["log_readings"]] = np.log1p(nv)
        out[..., ix["visible_frac"]] = nv / np.maximum(n_read, 1)[None]
        out[..., ix["offset_excess"]] = np.maximum(np.maximum(lo - b, b - hi), 0.0)
        out[..., ix["log_mad"]] = np.log(0.05 + mad)
        clipv = 3.0 * np.maximum(np.nan_to_num(mad, nan=0.3), 0.3)[..., None]
        ec = np.where(ok, np.clip(e - b[..., None], -clipv, clipv), 0.0)
        tm = np.where(ok, tt[None], 0.0).sum(-1) / np.maximum(nv, 1)
        dtm = np.where(ok, tt[None] - tm[..., None], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = (dtm * ec).sum(-1) / (dtm * dtm).sum(-1)
        out[..., ix["abs_slope"]] = np.where(
            np.isfinite(slope), np.minimum(np.abs(slope), 3.0), np.nan
        )
        pair = ok[..., 1:] & ok[..., :-1]
        out[..., ix["lag1_autocorr"]] = _nan_corr(ec[..., 1:], ec[..., :-1], pair, centred=False)
        d_f = np.broadcast_to(np.diff(rf, axis=-1)[None], pair.shape)
        d_t = np.where(pair, np.diff(np.nan_to_num(rt), axis=-1), 0.0)
        out[..., ix["rate_corr"]] = _nan_corr(d_f, d_t, pair, centred=False)
        out[..., ix["range_corr"]] = _nan_corr(
            np.broadcast_to(rf[None], ok.shape), np.nan_to_num(rt), ok
        )
        out[..., ix["log_range_std"]] = np.log(0.1 + rstd)[:, None]
        out[..., ix["log_range"]] = np.log(np.maximum(med_r, 0.1))
    # motion and turns: per frame, all pairs at once
    sp, ga = s.speed, s.gait
    mv = np.isfinite(sp)[:, None] & np.isfinite(ga)[None]  # (N, P, T)
    p_t = _sigmoid((np.nan_to_num(sp) - 0.4) / 0.15)
    p_p = _sigmoid((np.nan_to_num(ga) - 0.7) / 0.25)
    nm = mv.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dis = np.where(mv, np.abs(p_t[:, None] - p_p[None]), 0.0).sum(-1) / nm
    out[..., ix["gait_disagree"]] = np.where(nm > 0, dis, np.nan)
    out[..., ix["gait_corr"]] = _nan_corr(
        np.broadcast_to(np.nan_to_num(sp)[:, None], mv.shape),
        np.broadcast_to(np.nan_to_num(ga)[None], mv.shape), mv,
    )  # fmt: skip
    out[..., ix["motion_frac"]] = nm / t_len
    moving = np.isfinite(s.turn) & (np.nan_to_num(sp) >= 0.5)
    tv = moving[:, None] & np.isfinite(s.phone_turn)[None]
    nt = tv.sum(-1)
    dturn = np.abs(
        imf.wrap_angle(np.nan_to_num(s.turn)[:, None] - np.nan_to_num(s.phone_turn)[None])
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        td = np.where(tv, dturn, 0.0).sum(-1) / nt / np.pi
    out[..., ix["turn_disagree"]] = np.where(nt > 0, td, np.nan)
    out[..., ix["turn_frac"]] = nt / t_len
    out[~valid] = np.nan
    return out, valid


def _err(path: object, msg: str) -> ValueError:
    return ValueError(f"learned_match weights {path}: {msg}")


@dataclass(eq=False)
class LearnedMatch:
    """A tiny MLP over `FEATURES` giving a per-window LLR "same person" vs "someone else".

    logit = w2 . tanh(W1^T z + b1) + b2 (or w2 . z + b2 without a hidden layer), z the
    standardised features (NaN -> 0, the training mean). Trained with class-balanced
    weights, so the logit estimates log p(x | same) / p(x | other); it is clipped to
    +-`llr_clip`.

    Attributes:
        mean, scale: (K,) feature standardisation.
        w1: (K, H) and b1 (H,), or (K, 0) and (0,) for a logistic model.
        w2: (H,) or (K,) without a hidden layer; b2: float.
        window_s: seconds per window; motion_s: motion / turn lag, s.
        offset_prior_m: (lo, hi) of `window_features`; min_readings likewise.
        llr_clip: |LLR| bound per window.
        null_learned: the matcher's `MatcherConfig.null_learned` (its learned term's score is
            count x (null - cost); `window_cost` encodes the LLR against it).
        meta: training provenance (free-form, saved with the weights).
    """

    mean: F64
    scale: F64
    w1: F64
    b1: F64
    w2: F64
    b2: float
    window_s: float = 5.0
    motion_s: float = 1.0
    offset_prior_m: tuple[float, float] = (-0.5, 3.0)
    min_readings: int = 3
    llr_clip: float = 8.0
    null_learned: float = C.NULL_COSTS["learned"]
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = len(FEATURES)
        self.mean = np.asarray(self.mean, dtype=np.float64).reshape(-1)
        self.scale = np.asarray(self.scale, dtype=np.float64).reshape(-1)
        self.w1 = np.asarray(self.w1, dtype=np.float64).reshape(k, -1)
        self.b1 = np.asarray(self.b1, dtype=np.float64).reshape(-1)
        self.w2 = np.asarray(self.w2, dtype=np.float64).reshape(-1)
        h = self.w1.shape[1]
        want = {"mean": (k,), "scale": (k,), "b1": (h,), "w2": (h if h else k,)}
        for name, shape in want.items():
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"LearnedMatch.{name} has shape {getattr(self, name).shape}, expected {shape}"
                )
        if not (np.all(np.isfinite(self.scale)) and np.all(self.scale > 0)):
            raise ValueError("LearnedMatch.scale must be finite and > 0")
        if not (self.window_s > 0 and self.motion_s > 0 and self.min_readings >= 2):
            raise ValueError(
                f"LearnedMatch needs window_s > 0, motion_s > 0, min_readings >= 2; got "
                f"{self.window_s}, {self.motion_s}, {self.min_readings}"
            )

    @property
    def n_parameters(self) -> int:
        """Trainable parameters (the standardisation not counted)."""
        return int(self.w1.size + self.b1.size + self.w2.size + 1)

    # -- the model -----------------------------------------------------------------------
    def logits(self, features: ArrayLike) -> F64:
        """(..., K) features -> (...,) unclipped logits."""
        x = np.asarray(features, dtype=np.float64)
        if x.shape[-1] != len(FEATURES):
            raise ValueError(f"features must be (..., {len(FEATURES)}), got {x.shape}")
        z = np.nan_to_num((x - self.mean) / self.scale, nan=0.0, posinf=0.0, neginf=0.0)
        z = np.clip(z, -6.0, 6.0)
        if self.w1.shape[1]:
            z = np.tanh(z @ self.w1 + self.b1)
        return z @ self.w2 + self.b2

    def llr(self, features: ArrayLike) -> F64:
        """(..., K) features -> (...,) per-window LLR, clipped to +-llr_clip."""
        return np.clip(self.logits(features), -self.llr_clip, self.llr_clip)

    def pair_llr(self, s: PairSeries) -> tuple[F64, NDArray[np.bool_]]:
        """LLR (N, P) of one window's series (0 where not valid) and valid (N, P)."""
        f, ok = window_features(
            s, offset_prior_m=self.offset_prior_m, min_readings=self.min_readings
        )
        return np.where(ok, self.llr(f), 0.0), ok

    # -- the matcher's LearnedCost protocol ------------------------------------------------
    def window_cost(self, window: Mapping[str, F64]) -> C.TermCost:
        """`association.matcher.LearnedCost`: the LLR over the last min(window_s, history)
        seconds of the matcher's buffer, as a TermCost (N, P).

        The term adds weight_learned x LLR x (W / n) x (rate / 10 Hz) to a pair's evidence
        per frame (W the matcher's window frames, n the frames of this window, rate the frame
        rate): one W-frame window's share of the LLR, like the matcher's range-bias term,
        times rate / 10 because the physics terms count every frame of their W-frame window
        at every update (their evidence per second grows as rate^2, this term's as rate).
        So `MatcherConfig.weight_learned` means what lambda means in
        `trackfuse.experiments.learned_match` (physics + lambda x learned offline scores).
        Encoded against `null_learned`: count = W x (fraction of frames the track was seen),
        cost = null_learned - (that contribution) / count; count 0 and cost NaN where the
        pair has too few readings.
        """
        times = np.asarray(window["times"], dtype=np.float64)
        tr = np.asarray(window["track_range"], dtype=np.float64)
        pos = np.asarray(window["track_pos"], dtype=np.float64)
        imu = np.asarray(window["imu"], dtype=np.float64)
        ftm = np.asarray(window["ftm"], dtype=np.float64)
        w = int(window["window_frames"])
        n, h = tr.shape
        p = ftm.shape[0]
        cost, count = np.full((n, p), np.nan), np.zeros((n, p))
        if n == 0 or p == 0 or h < 2:
            return C.TermCost(cost, count)
        dts = np.diff(times)
        dt = float(np.median(dts[np.isfinite(dts) & (dts > 0)])) if np.any(dts > 0) else 0.1
        lag = max(1, round(self.motion_s / dt))
        nwin = min(h, max(2, round(self.window_s / dt)))
        full = pair_series(times, tr, pos, imu, ftm[..., 0], lag)
        s = full.window(slice(h - nwin, h))
        llr, ok = self.pair_llr(s)
        seen = np.isfinite(s.track_range).mean(1)  # (N,)
        c = np.broadcast_to((w * seen)[:, None], (n, p))
        ok &= c > 0
        count = np.where(ok, c, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cost = np.where(ok, self.null_learned - llr * (w / nwin) * (0.1 / dt) / c, np.nan)
        return C.TermCost(cost, count)

    # -- whole tracks ---------------------------------------------------------------------
    def series_scores(self, s: PairSeries, *, stride_s: float | None = None) -> F64:
        """(N, P) sum of window LLRs over consecutive windows of `window_s` (a new window every
        `stride_s`, default `window_s`; overlapping windows are weighted stride / window)."""
        n, t_len = s.track_range.shape
        p = s.ftm.shape[0]
        out = np.zeros((n, p))
        if t_len == 0 or n == 0 or p == 0:
            return out
        dts = np.diff(s.times)
        dt = float(np.median(dts[dts > 0])) if np.any(dts > 0) else 0.1
        nwin = max(2, round(self.window_s / dt))
        stride = max(1, round((stride_s or self.window_s) / dt))
        wgt = min(1.0, stride / nwin)
        seen_any = np.isfinite(s.track_range)
        for a in range(0, max(1, t_len - nwin + stride), stride):
            sl = slice(a, min(a + nwin, t_len))
            rows = np.flatnonzero(seen_any[:, sl].any(1))
            if len(rows) == 0:
                continue
            sub = PairSeries(
                s.times[sl], s.track_range[rows, sl], s.speed[rows, sl], s.turn[rows, sl],
                s.ftm[:, sl], s.fresh[:, sl], s.gait[:, sl], s.phone_turn[:, sl],
            )  # fmt: skip
            llr, _ = self.pair_llr(sub)
            out[rows] += wgt * llr
        return out

    def track_scores(
        self,
        tracks: Sequence[Track],
        phones: object,
        camera: geo.CameraLike,
        *,
        frame_rate: float = 10.0,
        receiver_height_m: float | None = None,
    ) -> F64:
        """(N, P) whole-track evidence, the learned counterpart of
        `association.offline.track_phone_scores` (same arguments; `phones` an
        `offline.PhoneTables`): the sum of window LLRs over each track's observed frames
        (positive: the same person). Units: LLR (independent of the frame rate)."""
        times = np.asarray(phones.times, dtype=np.float64)
        f = len(times)
        n, p = len(tracks), len(phones.ids)
        if n == 0 or p == 0 or f == 0:
            return np.zeros((n, p))
        lay = np.full((n, f, 5), np.nan)
        for i, trk in enumerate(tracks):
            obs = (trk.states == State.OBSERVED) & (trk.frames >= 1) & (trk.frames <= f)
            lay[i, trk.frames[obs] - 1] = trk.layouts[obs]
        rng = geo.track_range(lay, camera, receiver_height_m)
        pos = geo.ground_positions(lay, camera)
        lag = max(1, round(self.motion_s * float(frame_rate)))
        s = pair_series(times, rng, pos, phones.imu, phones.ftm[..., 0], lag)
        return self.series_scores(s)

    # -- files ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The JSON document of `save`."""
        r = lambda a: np.round(np.asarray(a, dtype=np.float64), 6).tolist()  # noqa: E731
        return {
            "format": FORMAT,
            "features": list(FEATURES),
            "window_s": self.window_s,
            "motion_s": self.motion_s,
            "offset_prior_m": list(self.offset_prior_m),
            "min_readings": self.min_readings,
            "llr_clip": self.llr_clip,
            "mean": r(self.mean),
            "scale": r(self.scale),
            "w1": r(self.w1),
            "b1": r(self.b1),
            "w2": r(self.w2),
            "b2": round(float(self.b2), 6),
            "meta": self.meta,
        }

    def save(self, path: str | Path) -> Path:
        """Write the weights as JSON (a few KB); returns the path."""
        from trackfuse.io.atomic import atomic_write_text

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def load(
        cls, path: str | Path | None = None, *, null_learned: float | None = None
    ) -> LearnedMatch:
        """Weights from `path` (default the shipped `WEIGHTS_PATH`); a missing, unreadable or
        wrong-shaped file raises one line naming the file."""
        path = Path(path) if path is not None else WEIGHTS_PATH
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"learned_match weights {path}: no such file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise _err(path, f"not a readable JSON file ({type(exc).__name__})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise _err(path, f"format is not {FORMAT!r}")
        if doc.get("features") != list(FEATURES):
            raise _err(path, f"features {doc.get('features')} differ from {list(FEATURES)}")
        k = len(FEATURES)
        try:
            arr = {
                key: np.asarray(doc[key], dtype=np.float64)
                for key in ("mean", "scale", "w1", "b1", "w2")
            }
            b2 = float(doc["b2"])
        except (KeyError, TypeError, ValueError) as exc:
            raise _err(path, f"missing or non-numeric field ({exc})") from None
        w1 = arr["w1"]
        if w1.size == 0:
            w1 = w1.reshape(k, 0)
        if w1.ndim != 2 or w1.shape[0] != k:
            raise _err(path, f"w1 has shape {w1.shape}, expected ({k}, H)")
        h = w1.shape[1]
        want = {"mean": (k,), "scale": (k,), "b1": (h,), "w2": (h if h else k,)}
        for key, shape in want.items():
            if arr[key].shape != shape:
                raise _err(path, f"{key} has shape {arr[key].shape}, expected {shape}")
        if not all(np.all(np.isfinite(a)) for a in arr.values()) or not math.isfinite(b2):
            raise _err(path, "non-finite weights")
        try:
            return cls(
                arr["mean"], arr["scale"], w1, arr["b1"], arr["w2"], b2,
                window_s=float(doc.get("window_s", 5.0)), motion_s=float(doc.get("motion_s", 1.0)),
                offset_prior_m=tuple(float(v) for v in doc.get("offset_prior_m", (-0.5, 3.0))),
                min_readings=int(doc.get("min_readings", 3)),
                llr_clip=float(doc.get("llr_clip", 8.0)),
                null_learned=C.NULL_COSTS["learned"] if null_learned is None else float(null_learned),
                meta=dict(doc.get("meta", {})),
            )  # fmt: skip
        except ValueError as exc:
            raise _err(path, str(exc)) from None

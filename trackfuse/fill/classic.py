"""The first two gap fillers behind the `Infiller` interface (trackfuse.fill.base).

- `LinearInfiller`: ByteTrack's offline post-process, straight lines between the two
  observations around each hidden span (optionally linear extrapolation past the ends).
- `KalmanInfiller`: the tracker's constant-velocity Kalman model (trackfuse.kalman), run
  forward over each window and smoothed backwards (Rauch-Tung-Striebel), batched over all
  windows; gives a per-frame spread from the smoothed covariance.

Both are vectorised over the batch (B windows of T frames), work in seconds (irregular frame
times allowed), and leave NaN where they do not fill: spans longer than `max_gap_s`, and
windows without any observation. Observed frames are returned unchanged. Depth (the fifth
layout value) is interpolated linearly in both, from the neighbouring observations that have
a depth; where neither has one it stays NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from trackfuse import kalman as kf
from trackfuse.config import bounded, check_bounds
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult, neighbours

__all__ = ["KalmanInfiller", "LinearInfiller"]

F64 = NDArray[np.float64]


def _hidden_spans(batch: InfillBatch) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Where each hidden frame sits between observations.

    Returns (mask, prev, nxt, t_prev, t_next): mask (B, T) observed and valid; prev / nxt
    (B, T) frame indices of the neighbouring observations (clipped into range); t_prev /
    t_next (B, T) their times (NaN where there is no such observation).
    """
    mask = batch.mask & batch.valid
    _, t = mask.shape
    prev, nxt = neighbours(mask)
    has_prev, has_next = prev >= 0, nxt < t
    p = np.clip(prev, 0, t - 1)
    q = np.clip(nxt, 0, t - 1)
    t_prev = np.where(has_prev, np.take_along_axis(batch.times, p, axis=1), np.nan)
    t_next = np.where(has_next, np.take_along_axis(batch.times, q, axis=1), np.nan)
    return mask, p, q, t_prev, t_next


def _gather(values: F64, index: NDArray[np.int64]) -> F64:
    """values (B, T, C) at frame indices (B, T) -> (B, T, C)."""
    return np.take_along_axis(values, index[:, :, None], axis=1)


def _interpolate_depth(batch: InfillBatch, out: F64, fill: NDArray[np.bool_]) -> None:
    """Linear depth between the neighbouring observations that have a depth, in place."""
    seen = batch.mask & batch.valid & np.isfinite(batch.layouts[..., 4])
    if not seen.any():
        return
    _, t = seen.shape
    prev, nxt = neighbours(seen)
    has_prev, has_next = prev >= 0, nxt < t
    p, q = np.clip(prev, 0, t - 1), np.clip(nxt, 0, t - 1)
    d_prev = np.take_along_axis(batch.layouts[..., 4], p, axis=1)
    d_next = np.take_along_axis(batch.layouts[..., 4], q, axis=1)
    t_prev = np.take_along_axis(batch.times, p, axis=1)
    t_next = np.take_along_axis(batch.times, q, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.clip((batch.times - t_prev) / (t_next - t_prev), 0.0, 1.0)
    w = np.where(t_next > t_prev, w, 0.0)
    both = d_prev + w * (d_next - d_prev)
    depth = np.where(has_prev & has_next, both, np.where(has_prev, d_prev, d_next))
    depth = np.where(has_prev | has_next, depth, np.nan)
    out[..., 4] = np.where(fill, depth, out[..., 4])


@dataclass(frozen=True, kw_only=True)
class LinearInfiller(Infiller):
    """Linear interpolation of hidden spans (ByteTrack's `interpolation.py`, in seconds).

    Attributes:
        max_gap_s: a span is filled when the time between the observations around it is at
            most this many seconds (ByteTrack: 20 frames). Raising it recovers longer
            occlusions, with straight lines that are wronger the longer the gap.
        extrapolate: also fill hidden frames before the first / after the last observation
            by continuing the velocity of the two nearest observations.
        max_extrapolate_s: how far past an end extrapolation reaches (seconds).
    """

    name: str = "linear"
    max_gap_s: float = bounded(1.0, 0.0, 1e6)
    extrapolate: bool = False
    max_extrapolate_s: float = bounded(1.0, 0.0, 1e6)

    def __post_init__(self) -> None:
        check_bounds(self)

    def fill(self, batch: InfillBatch) -> InfillResult:
        """Fill (B, T, 5) layouts; see the class docs. Observed frames are kept."""
        mask, p, q, t_prev, t_next = _hidden_spans(batch)
        lay = batch.layouts
        out = np.where(mask[..., None], lay, np.nan)
        tt = batch.times
        hidden = batch.valid & ~mask
        inner = hidden & np.isfinite(t_prev) & np.isfinite(t_next)
        inner &= (t_next - t_prev) <= self.max_gap_s
        a, b = _gather(lay, p), _gather(lay, q)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = (tt - t_prev) / (t_next - t_prev)
        w = np.where(t_next > t_prev, w, 0.0)[..., None]
        out[..., :4] = np.where(
            inner[..., None], a[..., :4] + w * (b[..., :4] - a[..., :4]), out[..., :4]
        )
        filled = inner.copy()
        if self.extrapolate:
            filled |= self._extrapolate(batch, mask, out, hidden & ~inner)
        _interpolate_depth(batch, out, filled)
        return InfillResult(out)

    def _extrapolate(
        self, batch: InfillBatch, mask: NDArray[np.bool_], out: F64, todo: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """Continue the end velocities into frames past the first / last observation."""
        b, t = mask.shape
        lay, tt = batch.layouts, batch.times
        idx = np.broadcast_to(np.arange(t), (b, t))
        done = np.zeros((b, t), bool)
        for side in ("tail", "head"):
            if side == "tail":
                # The last two observations of each window.
                last = np.where(mask, idx, -1).max(axis=1)
                second = np.where(mask & (idx < last[:, None]), idx, -1).max(axis=1)
                region = todo & (idx > last[:, None])
            else:
                last = np.where(mask, idx, t).min(axis=1)
                second = np.where(mask & (idx > last[:, None]), idx, t).min(axis=1)
                region = todo & (idx < last[:, None])
            ok = (last >= 0) & (last < t)
            rows = np.arange(b)
            lc = np.clip(last, 0, t - 1)
            sc = np.clip(second, 0, t - 1)
            two = ok & (second >= 0) & (second < t)
            t_last, t_second = tt[rows, lc], tt[rows, sc]
            with np.errstate(invalid="ignore", divide="ignore"):
                vel = (lay[rows, lc, :4] - lay[rows, sc, :4]) / (t_last - t_second)[:, None]
            vel = np.where((two & (t_last != t_second))[:, None], vel, 0.0)
            vel[:, 2:] = 0.0  # sizes are held, not extrapolated (they would go negative)
            dt = tt - t_last[:, None]
            region &= ok[:, None] & (np.abs(dt) <= self.max_extrapolate_s)
            est = lay[rows, lc, None, :4] + dt[..., None] * vel[:, None, :]
            out[..., :4] = np.where(region[..., None], est, out[..., :4])
            done |= region
        return done


@dataclass(frozen=True, kw_only=True)
class KalmanInfiller(Infiller):
    """Kalman filter + Rauch-Tung-Striebel smoothing over each window (batched).

    The motion model is the tracker's (constant velocity in seconds, noise a fraction of the
    box size: `noise`). Hidden frames get the smoothed box, and `spread` the smoothed
    standard deviation of [cx, cy, w, h] (depth spread NaN).

    Attributes:
        max_gap_s: spans whose surrounding observations are further apart stay NaN. Raising
            it fills longer gaps, with wider spread.
        noise: the Kalman noise levels (trackfuse.kalman.KalmanNoise).
    """

    name: str = "kalman"
    max_gap_s: float = bounded(1.0, 0.0, 1e6)
    noise: kf.KalmanNoise = field(default_factory=kf.KalmanNoise)

    def __post_init__(self) -> None:
        check_bounds(self)

    def fill(self, batch: InfillBatch) -> InfillResult:
        """Fill (B, T, 5) layouts and spreads; observed frames are kept."""
        mask, _, _, t_prev, t_next = _hidden_spans(batch)
        lay = batch.layouts
        out = np.where(mask[..., None], lay, np.nan)
        spread = np.where(mask[..., None], 0.0, np.full(lay.shape, np.nan))
        hidden = batch.valid & ~mask
        inner = hidden & np.isfinite(t_prev) & np.isfinite(t_next)
        inner &= (t_next - t_prev) <= self.max_gap_s
        rows = np.flatnonzero(inner.any(axis=1))
        if len(rows):
            z = np.where(mask[rows, :, None], lay[rows, :, :4], np.nan)
            # Padding frames repeat the last valid time (dt 0) and are never observed.
            times = batch.times[rows]
            means, covs, fs, qs = kf.filter_sequences(z, mask[rows], times, self.noise)
            xs, ps = kf.rts_smooth(means, covs, fs, qs)
            sel = inner[rows]
            sub = out[rows]
            sub[..., :4] = np.where(sel[..., None], xs[..., :4], sub[..., :4])
            out[rows] = sub
            sd = np.sqrt(np.clip(np.diagonal(ps, axis1=2, axis2=3)[..., :4], 0.0, None))
            sp = spread[rows]
            sp[..., :4] = np.where(sel[..., None], sd, sp[..., :4])
            spread[rows] = sp
        _interpolate_depth(batch, out, inner)
        return InfillResult(out, spread)

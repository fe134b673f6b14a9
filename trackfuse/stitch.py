"""Offline motion stitching: join track fragments of one person across gaps the tracker's
buffer did not bridge, from their motion alone.

A tracker that loses a person for longer than its track buffer starts a new id when the
person reappears (a *fragment* identity switch). Offline, with every track's whole life known,
each track's *end* (its last observations) can be compared with every later track's *start*
(its first observations): if the second starts where the first, continued at its speed, would
be, and at a plausible size, they are one person (StrongSORT's AFLink links tracklets from the
same cues with a learned model; this is the closed-form version).

The comparison is in the image, in units of box height, so it needs no camera: for an end
observed at time t_a with foot point p_a, velocity v_a and height h_a, and a start at
t_b > t_a with p_b, v_b, h_b, the gap dt = t_b - t_a is crossed at the mean of the two
velocities, and

    cost = |p_a + (v_a + v_b) / 2 dt - p_b| / sqrt(h_a h_b) / (pos_sigma + vel_sigma dt)

(dimensionless; 1 = the edge of the gate). Pairs also need a plausible size change and, where
both carry a phone, the same phone. One Hungarian assignment between all ends and all starts
(each end joins at most one start and vice versa) gives the links; chains of links give one id.
A link is dropped when another candidate is almost as good (`ambiguity`), since a wrong link
joins two people.

`MotionStitchConfig` documents each threshold and what it trades off. All positions in pixels,
times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from trackfuse.types import Source, Track

__all__ = ["MotionStitchConfig", "TrackEnds", "motion_links", "track_ends"]

F64 = NDArray[np.float64]
_BIG = 1e6


@dataclass(frozen=True, kw_only=True)
class MotionStitchConfig:
    """Motion-stitching gates.

    Attributes:
        max_gap_s: longest gap (seconds) between one track's last observation and the next
            one's first. Longer joins people after longer occlusions, and a straight-line
            guess over a long gap admits more wrong partners.
        fit_s: seconds of observations at each end fitted with a straight line for the end's
            position and velocity. Longer smooths detection jitter, shorter follows turns.
        min_observed: observations needed within `fit_s` at an end; ends with fewer (short
            fragments, often false positives) are not stitched.
        pos_sigma: positional tolerance at zero gap, box heights.
        vel_sigma: growth of the tolerance per second of gap, box heights per second (how far
            a person's speed and heading may drift from the straight line). Larger links more
            fragments and more wrong pairs.
        max_cost: the gate on the cost above (1 = the tolerance).
        max_log_height: largest |log(h_b / h_a)| at zero gap ...
        log_height_per_s: ... plus this much per second of gap (people walk towards or away
            from the camera while hidden).
        fill_max_gap_s: a joined gap of a track without a phone is filled only up to this
            long (seconds); longer gaps keep the one id and stay empty (with a phone the
            filler's own limit applies: dead reckoning follows turns). A motion link says
            who, not where: a straight line across a long gap misses turns and stops, and
            each wrong box is a false positive and a miss.
        crowd_ratio: the link's error (box heights) must be at most this fraction of the
            distance from its end, and from its start, to the nearest other person observed in
            that frame: in a crowd a fragment's continuation must be proportionally more
            precise. Candidate links on the MOT17-derived sequences (real walking, dense) with
            a ratio <= 0.25 were 90 % right, 0.25-0.5 44 %, 0.5-1 33 %, 1-2 26 %, > 2 2 %; on
            MOT15 (real detections) 56 %, 71 %, 13 %, 5 %, 3 %. Whole runs, ratio 0.5 / 1 /
            off: MOT15 FRCNN (11 sequences, camera only; without stitching HOTA 0.389, IDSW
            364) HOTA 0.388 / 0.382 / -, IDSW 348 / 346 / -; MOT17-derived with phones
            0.491 / 0.499 / 0.475; six simulated campus val scenes with phones 0.603 / 0.601 /
            0.601. Lower trusts fewer links in crowds. 0 turns the test off.
        free_target: drop a link when another track, observed in the start's first frame,
            lies closer to the predicted position than the start does (the spot the end
            walks to is taken: on MOT17-derived 8 % of such links were right).
        ambiguity: a link is kept only if every other candidate of its end and of its start
            costs at least this much more (cost units). 0 keeps every Hungarian link; larger
            drops links in crowds, where a wrong join is most likely.
    """

    max_gap_s: float = 10.0
    fit_s: float = 1.0
    min_observed: int = 3
    pos_sigma: float = 0.5
    vel_sigma: float = 0.3
    max_cost: float = 1.0
    max_log_height: float = 0.25
    log_height_per_s: float = 0.05
    fill_max_gap_s: float = 6.0
    crowd_ratio: float = 0.5
    free_target: bool = True
    ambiguity: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "max_gap_s", "fit_s", "pos_sigma", "vel_sigma", "max_cost", "max_log_height",
            "log_height_per_s", "fill_max_gap_s", "crowd_ratio", "ambiguity",
        ):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not np.isfinite(v) or v < 0:
                raise ValueError(
                    f"MotionStitchConfig.{name} must be a finite number >= 0, got {v!r}"
                )
        if self.pos_sigma <= 0 and self.vel_sigma <= 0:
            raise ValueError("MotionStitchConfig: pos_sigma and vel_sigma cannot both be 0")
        if int(self.min_observed) != self.min_observed or self.min_observed < 1:
            raise ValueError(
                f"MotionStitchConfig.min_observed must be an integer >= 1, got {self.min_observed!r}"
            )


@dataclass(frozen=True)
class TrackEnds:
    """The fitted ends of N tracks (row i = tracks[i]).

    Attributes:
        t: (N,) seconds of the end's observation (last one for ends, first for starts).
        frame: (N,) its frame number.
        pos: (N, 2) fitted foot point [cx, bottom] there, pixels.
        vel: (N, 2) fitted foot-point velocity, pixels per second.
        height: (N,) median box height over the fit, pixels.
        ok: (N,) True where the end had `min_observed` observations within `fit_s`.
    """

    t: F64
    frame: NDArray[np.int64]
    pos: F64
    vel: F64
    height: F64
    ok: NDArray[np.bool_]


def _fit_end(tt: F64, xy: F64, at: float) -> tuple[F64, F64]:
    """Least-squares line through (tt, xy) (n,), (n, 2): its value at `at` and its slope."""
    if len(tt) < 2 or np.ptp(tt) <= 0:
        return xy.mean(axis=0), np.zeros(2)
    a = np.c_[np.ones(len(tt)), tt - at]
    coef, *_ = np.linalg.lstsq(a, xy, rcond=None)
    return coef[0], coef[1]


def track_ends(
    tracks: list[Track], times: F64, config: MotionStitchConfig, *, start: bool
) -> TrackEnds:
    """Fitted start (`start=True`) or end of each track from its observed frames.

    Args:
        tracks: the tracks (frames 1-based).
        times: (num_frames,) seconds of each frame (times[f - 1] is frame f's time).
        config: `fit_s` and `min_observed`.
    """
    n = len(tracks)
    t = np.full(n, np.nan)
    frame = np.zeros(n, np.int64)
    pos = np.full((n, 2), np.nan)
    vel = np.zeros((n, 2))
    height = np.full(n, np.nan)
    ok = np.zeros(n, bool)
    for i, tr in enumerate(tracks):
        obs = (tr.source == Source.DETECTED) & np.isfinite(tr.layouts[:, :4]).all(axis=1)
        if not obs.any():
            continue
        f = tr.frames[obs]
        lay = tr.layouts[obs]
        ts = times[f - 1]
        at = ts[0] if start else ts[-1]
        near = np.abs(ts - at) <= config.fit_s + 1e-9
        foot = np.c_[lay[near, 0], lay[near, 1] + lay[near, 3] / 2]
        p, v = _fit_end(ts[near], foot, at)
        t[i], frame[i] = at, f[0] if start else f[-1]
        pos[i], vel[i] = p, v
        height[i] = float(np.median(lay[near, 3]))
        ok[i] = int(near.sum()) >= config.min_observed and height[i] > 0
    return TrackEnds(t, frame, pos, vel, height, ok)


def link_costs(
    ends: TrackEnds,
    starts: TrackEnds,
    config: MotionStitchConfig,
    phones: list[str | None] | None = None,
) -> F64:
    """(N, N) cost of joining end i to start j (see the module docstring); inf where the pair
    is not allowed: j does not start after i ends, the gap exceeds `max_gap_s`, an end is
    not `ok`, the size change is implausible, i == j, or both carry different phones."""
    dt = starts.t[None, :] - ends.t[:, None]
    after = starts.frame[None, :] > ends.frame[:, None]
    allowed = after & (dt > 0) & (dt <= config.max_gap_s) & ends.ok[:, None] & starts.ok[None, :]
    np.fill_diagonal(allowed, False)
    if phones is not None:
        ph = np.array([p or "" for p in phones], dtype=object)
        both = (ph[:, None] != "") & (ph[None, :] != "")
        allowed &= ~(both & (ph[:, None] != ph[None, :]))
    dts = np.where(allowed, dt, 0.0)
    pred = (
        ends.pos[:, None, :]
        + 0.5 * (ends.vel[:, None, :] + starts.vel[None, :, :]) * dts[..., None]
    )
    h_ref = np.sqrt(np.outer(ends.height, starts.height))
    with np.errstate(invalid="ignore", divide="ignore"):
        err = np.linalg.norm(pred - starts.pos[None, :, :], axis=2) / h_ref
        cost = err / (config.pos_sigma + config.vel_sigma * dts)
        log_h = np.abs(np.log(starts.height[None, :] / ends.height[:, None]))
    allowed &= log_h <= config.max_log_height + config.log_height_per_s * dts
    allowed &= np.isfinite(cost)
    return np.where(allowed, cost, np.inf)


@dataclass(frozen=True)
class _Observed:
    """Every track's observed foot points, sorted by frame: track index (M,), frame (M,),
    foot (M, 2) pixels, height (M,) pixels."""

    track: NDArray[np.int64]
    frame: NDArray[np.int64]
    foot: F64
    height: F64

    @classmethod
    def of(cls, tracks: list[Track]) -> _Observed:
        idx, fr, lay = [], [], []
        for i, tr in enumerate(tracks):
            obs = (tr.source == Source.DETECTED) & np.isfinite(tr.layouts[:, :4]).all(axis=1)
            idx.append(np.full(int(obs.sum()), i))
            fr.append(tr.frames[obs])
            lay.append(tr.layouts[obs, :4])
        track = np.concatenate(idx).astype(np.int64)
        frame = np.concatenate(fr).astype(np.int64)
        l4 = np.concatenate(lay).reshape(-1, 4)
        order = np.argsort(frame, kind="stable")
        foot = np.c_[l4[:, 0], l4[:, 1] + l4[:, 3] / 2]
        return cls(track[order], frame[order], foot[order], l4[order, 3])

    def others(self, frame: int, exclude: int) -> F64:
        """(K, 2) foot points of the tracks other than `exclude` observed in `frame`."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        keep = self.track[lo:hi] != exclude
        return self.foot[lo:hi][keep]


def _crowd_ok(
    i: int, j: int, ends: TrackEnds, starts: TrackEnds, obs: _Observed, cfg: MotionStitchConfig
) -> bool:
    """The crowd tests of link i -> j (`crowd_ratio`, `free_target`)."""
    dt = starts.t[j] - ends.t[i]
    pred = ends.pos[i] + 0.5 * (ends.vel[i] + starts.vel[j]) * dt
    h_ref = float(np.sqrt(ends.height[i] * starts.height[j]))
    err = float(np.linalg.norm(pred - starts.pos[j]))
    at_start = obs.others(int(starts.frame[j]), j)
    if cfg.free_target and len(at_start):
        if np.linalg.norm(at_start - pred, axis=1).min() < err:
            return False
    if cfg.crowd_ratio > 0:
        at_end = obs.others(int(ends.frame[i]), i)
        near = [
            np.linalg.norm(pts - p, axis=1).min() / hh
            for pts, p, hh in (
                (at_end, ends.pos[i], ends.height[i]),
                (at_start, starts.pos[j], starts.height[j]),
            )
            if len(pts)
        ]
        if near and err / h_ref > cfg.crowd_ratio * min(near):
            return False
    return True


def motion_links(
    tracks: list[Track],
    times: F64,
    config: MotionStitchConfig | None = None,
) -> list[tuple[int, int]]:
    """Links (i, j): track j continues track i (indices into `tracks`), one Hungarian
    assignment of all ends to all starts under the gates, ambiguous links dropped.

    Args:
        tracks: whole tracks (their observed frames are used; predicted frames are ignored).
        times: (num_frames,) seconds of each frame.
        config: the gates (default `MotionStitchConfig()`).

    Returns:
        (i, j) pairs; each i and each j appears at most once, and tracks[j]'s first observation
        comes after tracks[i]'s last.
    """
    cfg = config or MotionStitchConfig()
    if len(tracks) < 2:
        return []
    times = np.asarray(times, np.float64)
    ends = track_ends(tracks, times, cfg, start=False)
    starts = track_ends(tracks, times, cfg, start=True)
    cost = link_costs(ends, starts, cfg, [t.phone_id for t in tracks])
    gated = np.where(cost <= cfg.max_cost, cost, np.inf)
    if cfg.free_target or cfg.crowd_ratio > 0:
        obs = _Observed.of(tracks)
        for i, j in zip(*np.nonzero(np.isfinite(gated))):
            if not _crowd_ok(int(i), int(j), ends, starts, obs, cfg):
                gated[i, j] = np.inf
    rows_any = np.isfinite(gated).any(axis=1)
    cols_any = np.isfinite(gated).any(axis=0)
    if not rows_any.any():
        return []
    ri, ci = np.flatnonzero(rows_any), np.flatnonzero(cols_any)
    sub = gated[np.ix_(ri, ci)]
    # leaving an end or a start unlinked costs max_cost: the solver links only below it
    r, c = linear_sum_assignment(np.where(np.isfinite(sub), sub, _BIG))
    out = []
    for a, b in zip(r, c):
        i, j = int(ri[a]), int(ci[b])
        best = gated[i, j]
        if not np.isfinite(best):
            continue
        if cfg.ambiguity > 0:
            row = np.delete(cost[i], j)
            col = np.delete(cost[:, j], i)
            rival = min(row.min(initial=np.inf), col.min(initial=np.inf))
            if rival < best + cfg.ambiguity:
                continue
        out.append((i, j))
    return out


def chains(links: list[tuple[int, int]], n: int) -> list[list[int]]:
    """Chains of linked indices (each from its head, in time order); singletons left out."""
    nxt = dict(links)
    has_prev = {j for _, j in links}
    out = []
    for i in range(n):
        if i in has_prev or i not in nxt:
            continue
        chain = [i]
        while chain[-1] in nxt:
            chain.append(nxt[chain[-1]])
        out.append(chain)
    return out


def observed_span(track: Track) -> tuple[int, int]:
    """First and last observed frame numbers of a track."""
    f = track.frames[track.source == Source.DETECTED]
    if len(f) == 0:
        f = track.frames
    return int(f[0]), int(f[-1])

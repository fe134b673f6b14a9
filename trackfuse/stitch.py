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
both carry a phone, the same phone, and must pass two crowd tests (`crowd_ratio`,
`free_target`). One min-cost assignment between all ends and all starts (each end joins at
most one start and vice versa; leaving an end or a start unlinked costs `max_cost` / 2, so a
single good link beats two poor ones), solved per connected component of the candidate
pairs, gives the links; chains of links give one id. 8000 random tracks take 1.7 s.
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

__all__ = [
    "MotionStitchConfig",
    "TrackEnds",
    "candidate_pairs",
    "chains",
    "motion_links",
    "track_ends",
]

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
            0.601 (those two with the earlier 4 s `track_buffer_phone_s`). Lower trusts fewer links in crowds. 0 turns the test off.
        free_target: drop a link when another track, observed in the start's first frame,
            lies closer to the predicted position than the start does (the spot the end
            walks to is taken: on MOT17-derived 8 % of such links were right).
        ambiguity: a link is kept only if every other candidate of its end and of its start
            costs at least this much more (cost units). 0 keeps every assigned link; larger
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


def _observed(track: Track) -> NDArray[np.bool_]:
    """(F,) True on the track's detected frames with a finite box."""
    return (track.sources == Source.DETECTED) & np.isfinite(track.layouts[:, :4]).all(axis=1)


def _predict(ends: TrackEnds, starts: TrackEnds, ii: NDArray, jj: NDArray) -> tuple[F64, F64]:
    """For pairs (ends[ii], starts[jj]): the end's foot point carried across the gap at the
    mean of the two velocities (K, 2) pixels, and the gap dt (K,) seconds."""
    dt = starts.t[jj] - ends.t[ii]
    return ends.pos[ii] + 0.5 * (ends.vel[ii] + starts.vel[jj]) * dt[..., None], dt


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
        obs = _observed(tr)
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


def candidate_pairs(
    ends: TrackEnds,
    starts: TrackEnds,
    config: MotionStitchConfig,
    phones: list[str | None] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
    """The allowed (end i, start j) pairs and their costs (see the module docstring).

    Only starts within `max_gap_s` after an end are considered (sorted search), so the work
    grows with the number of tracks times the tracks starting per `max_gap_s`, not with the
    number of tracks squared. A pair is allowed when j's first observation comes after i's
    last, both ends are `ok`, i != j, the size change is plausible and they do not carry two
    different phones; the cost gate (`max_cost`) is not applied here.

    Returns:
        i (K,), j (K,) indices and cost (K,) (dimensionless; 1 = the tolerance).
    """
    n = len(ends.t)
    ok_s = np.flatnonzero(starts.ok)
    order = ok_s[np.argsort(starts.t[ok_s], kind="stable")]
    st = starts.t[order]
    lo = np.searchsorted(st, ends.t, side="right")
    hi = np.searchsorted(st, ends.t + config.max_gap_s + 1e-6, side="right")  # dt gated below
    cnt = np.where(ends.ok, hi - lo, 0)
    if cnt.sum() == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, np.zeros(0)
    ii = np.repeat(np.arange(n), cnt)
    offs = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    jj = order[np.repeat(lo, cnt) + offs]
    keep = (jj != ii) & (starts.frame[jj] > ends.frame[ii])
    if phones is not None:
        ph = np.array([p or "" for p in phones], dtype=object)
        keep &= (ph[ii] == "") | (ph[jj] == "") | (ph[ii] == ph[jj])
    dt = starts.t[jj] - ends.t[ii]
    keep &= (dt > 0) & (dt <= config.max_gap_s)
    ii, jj = ii[keep], jj[keep]
    pred, dt = _predict(ends, starts, ii, jj)
    h_ref = np.sqrt(ends.height[ii] * starts.height[jj])
    err = np.linalg.norm(pred - starts.pos[jj], axis=1) / h_ref
    cost = err / (config.pos_sigma + config.vel_sigma * dt)
    log_h = np.abs(np.log(starts.height[jj] / ends.height[ii]))
    keep = (log_h <= config.max_log_height + config.log_height_per_s * dt) & np.isfinite(cost)
    return ii[keep], jj[keep], cost[keep]


@dataclass(frozen=True)
class _Observed:
    """Every track's observed foot points, sorted by frame: track index (M,), frame (M,),
    foot (M, 2) pixels."""

    track: NDArray[np.int64]
    frame: NDArray[np.int64]
    foot: F64

    @classmethod
    def of(cls, tracks: list[Track]) -> _Observed:
        idx, fr, lay = [], [], []
        for i, tr in enumerate(tracks):
            obs = _observed(tr)
            idx.append(np.full(int(obs.sum()), i))
            fr.append(tr.frames[obs])
            lay.append(tr.layouts[obs, :4])
        track = np.concatenate(idx).astype(np.int64)
        frame = np.concatenate(fr).astype(np.int64)
        l4 = np.concatenate(lay).reshape(-1, 4)
        order = np.argsort(frame, kind="stable")
        foot = np.c_[l4[:, 0], l4[:, 1] + l4[:, 3] / 2]
        return cls(track[order], frame[order], foot[order])

    def others(self, frame: int, exclude: int) -> F64:
        """(K, 2) foot points of the tracks other than `exclude` observed in `frame`."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        keep = self.track[lo:hi] != exclude
        return self.foot[lo:hi][keep]


def _crowd_ok(
    i: int, j: int, ends: TrackEnds, starts: TrackEnds, obs: _Observed, cfg: MotionStitchConfig
) -> bool:
    """The crowd tests of link i -> j (`crowd_ratio`, `free_target`)."""
    pred = _predict(ends, starts, np.int64(i), np.int64(j))[0]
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
    """Links (i, j): track j continues track i (indices into `tracks`), one min-cost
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
    ii, jj, cost = candidate_pairs(ends, starts, cfg, [t.phone_id for t in tracks])
    gate = cost <= cfg.max_cost
    if (cfg.free_target or cfg.crowd_ratio > 0) and gate.any():
        obs = _Observed.of(tracks)
        for k in np.flatnonzero(gate):
            gate[k] = _crowd_ok(int(ii[k]), int(jj[k]), ends, starts, obs, cfg)
    if not gate.any():
        return []
    out = _assign_pairs(ii[gate], jj[gate], cost[gate], len(tracks), cfg.max_cost / 2)
    if cfg.ambiguity > 0:
        kept = []
        for i, j in out:
            rival = cost[((ii == i) ^ (jj == j))]  # other candidates of this end or start
            best = cost[(ii == i) & (jj == j)][0]
            if not (rival < best + cfg.ambiguity).any():
                kept.append((i, j))
        out = kept
    return out


def _assign_pairs(
    ii: NDArray[np.int64], jj: NDArray[np.int64], cost: F64, n: int, unmatched: float
) -> list[tuple[int, int]]:
    """Min-cost assignment of ends to starts over the candidate pairs, where leaving an end or
    a start unlinked costs `unmatched` each; solved per connected component of the candidate
    graph (dense only within a component)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(ii)), (ii, n + jj)), shape=(2 * n, 2 * n))
    _, label = connected_components(graph, directed=False)
    comp = label[ii]
    out: list[tuple[int, int]] = []
    for c in np.unique(comp):
        sel = comp == c
        ri, r_inv = np.unique(ii[sel], return_inverse=True)
        ci, c_inv = np.unique(jj[sel], return_inverse=True)
        a, b = len(ri), len(ci)
        m = np.full((a + b, b + a), _BIG)
        m[r_inv, c_inv] = cost[sel]
        m[np.arange(a), b + np.arange(a)] = unmatched  # end left unlinked
        m[a + np.arange(b), np.arange(b)] = unmatched  # start left unlinked
        m[a:, b:] = 0.0
        r, k = linear_sum_assignment(m)
        for x, y in zip(r, k):
            if x < a and y < b and m[x, y] < _BIG:
                out.append((int(ri[x]), int(ci[y])))
    return sorted(out)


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
    f = track.frames[track.sources == Source.DETECTED]
    if len(f) == 0:
        f = track.frames
    return int(f[0]), int(f[-1])

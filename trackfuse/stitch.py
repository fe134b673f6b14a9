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
pairs, gives the links; chains of links give one id. Solving per component keeps long runs
with thousands of tracks fast (measured: docs/results.md). A link is dropped when another
candidate is almost as good (`ambiguity`), since a wrong link joins two people.

`MotionStitchConfig` documents each threshold and what it trades off. All positions in pixels,
times in seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from trackfuse import boxes as bx
from trackfuse.channels import BEARING_PHONE_CHANNELS, PHONE_CHANNELS
from trackfuse.config import bounded, check_bounds
from trackfuse.fill.base import InfillBatch, Infiller
from trackfuse.types import PhoneFrame, Source, State, Track

N_PHONE_FEATURES = len(PHONE_CHANNELS)

__all__ = [
    "GapFill",
    "MotionStitchConfig",
    "TrackEnds",
    "candidate_pairs",
    "chains",
    "concat_tracks",
    "hidden_states",
    "motion_links",
    "spread_of",
    "stitch_by_motion",
    "stitch_by_phone",
    "track_ends",
    "track_rows",
    "without_frames",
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
            precise. Links with a low ratio are far more often right than those with a high
            one. Lower trusts fewer links in crowds (fewer wrong joins, more fragments left);
            0 turns the test off (measured: docs/results.md).
        free_target: drop a link when another track, observed in the start's first frame,
            lies closer to the predicted position than the start does (the spot the end
            walks to is taken): such links are rarely right, so dropping them costs few
            true joins (measured: docs/results.md).
        ambiguity: a link is kept only if every other candidate of its end and of its start
            costs at least this much more (cost units). 0 keeps every assigned link; larger
            drops links in crowds, where a wrong join is most likely.
    """

    max_gap_s: float = bounded(10.0, 0.0, 1e6, "longest end-to-start gap, s")
    fit_s: float = bounded(1.0, 0.0, 1e6, "end fit window, s")
    min_observed: int = bounded(3, 1, 1e6, "observations an end needs", integer=True)
    pos_sigma: float = bounded(0.5, 0.0, 1e6, "position tolerance, box heights")
    vel_sigma: float = bounded(0.3, 0.0, 1e6, "tolerance growth, box heights per s")
    max_cost: float = bounded(1.0, 0.0, 1e6, "gate on the link cost")
    max_log_height: float = bounded(0.25, 0.0, 1e6, "size change gate, |log h ratio|")
    log_height_per_s: float = bounded(0.05, 0.0, 1e6, "size change allowed per s")
    fill_max_gap_s: float = bounded(6.0, 0.0, 1e6, "longest gap filled without a phone, s")
    crowd_ratio: float = bounded(0.5, 0.0, 1e6, "error / nearest-other-person distance")
    free_target: bool = True
    ambiguity: float = bounded(0.0, 0.0, 1e6, "cost margin over the runner-up")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.pos_sigma <= 0 and self.vel_sigma <= 0:
            raise ValueError("MotionStitchConfig: pos_sigma and vel_sigma cannot both be 0")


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


# ------------------------------------------------------------------ joining and filling
def hidden_states(
    layouts: F64, image_size: tuple[int, int] | None, out_of_view_fraction: float
) -> NDArray[np.int8]:
    """(N,) `State` codes of hidden (predicted) layouts (N, 5): out_of_view where less than
    `out_of_view_fraction` of the box lies inside the image, else occluded (always occluded
    without an image size)."""
    lay = np.asarray(layouts, np.float64).reshape(-1, 5)
    if image_size is None:
        return np.full(len(lay), State.OCCLUDED, np.int8)
    xyxy = bx.layout_to_xyxy(lay)
    x1, y1, x2, y2 = xyxy[:, 0], xyxy[:, 1], xyxy[:, 2], xyxy[:, 3]
    w, h = image_size
    iw = np.maximum(0.0, np.minimum(x2, w) - np.maximum(x1, 0.0))
    ih = np.maximum(0.0, np.minimum(y2, h) - np.maximum(y1, 0.0))
    area = np.maximum((x2 - x1) * (y2 - y1), 1e-9)
    inside = iw * ih / area
    return np.where(inside < out_of_view_fraction, State.OUT_OF_VIEW, State.OCCLUDED).astype(
        np.int8
    )


def spread_of(track: Track) -> F64:
    """(F, 5) spread of a track: its own, else 0 where detected and NaN elsewhere."""
    if track.spread is not None:
        return track.spread
    return np.where(
        (track.sources == Source.DETECTED)[:, None], 0.0, np.full((len(track), 5), np.nan)
    )


def concat_tracks(
    a: Track, b: Track, end: int, resume: int | None = None, b_last: int | None = None
) -> Track:
    """`a` up to frame `end` followed by `b` (b.frames[0] > end), under a's id; with
    `resume`, `b` only up to frame `b_last` (< resume) and then `a` again from `resume`.
    The frames between are left out, for the gap filler."""
    keep = a.frames <= end
    take = np.ones(len(b), bool)
    if resume is not None:
        keep |= a.frames >= resume
        take = b.frames <= (b_last if b_last is not None else resume - 1)
    frames = np.r_[a.frames[keep], b.frames[take]]
    order = np.argsort(frames, kind="stable")
    return Track(
        a.id,
        frames[order],
        np.r_[a.layouts[keep], b.layouts[take]][order],
        np.r_[a.scores[keep], b.scores[take]][order],
        np.r_[a.states[keep], b.states[take]].astype(np.int8)[order],
        np.r_[a.sources[keep], b.sources[take]].astype(np.int8)[order],
        phone_id=(a.phone_id if resume is not None else b.phone_id) or a.phone_id,
        spread=np.r_[spread_of(a)[keep], spread_of(b)[take]][order],
    )


def track_rows(track: Track, keep: NDArray[np.bool_]) -> Track:
    """`track` with only the frames where `keep` (F,) is True."""
    return dataclasses.replace(
        track,
        frames=track.frames[keep],
        layouts=track.layouts[keep],
        scores=track.scores[keep],
        states=track.states[keep],
        sources=track.sources[keep],
        spread=None if track.spread is None else track.spread[keep],
        phones=None if track.phones is None else track.phones[keep],
    )


def without_frames(track: Track, gaps: list[tuple[int, int]]) -> Track:
    """`track` without its frames strictly inside any (lo, hi) of `gaps`."""
    drop = np.zeros(len(track), bool)
    for lo, hi in gaps:
        drop |= (track.frames > lo) & (track.frames < hi)
    return track_rows(track, ~drop) if drop.any() else track


@dataclass(frozen=True, eq=False)
class GapFill:
    """What filling the gaps of joined tracks needs.

    Attributes:
        infiller: the gap filler (`trackfuse.fill.base.Infiller`); None leaves gaps empty.
        times: (K,) seconds of every frame of the run (frame k at times[k - 1]).
        phone_frames: the run's `PhoneFrame | None` per frame (empty: no phone features).
        image_size: (w, h) pixels, for the hidden states; None: every filled frame occluded.
        out_of_view_fraction: the tracker's threshold (`TrackerConfig.out_of_view_fraction`).
        heading: a `trackfuse.heading.HeadingCalibration`: the phone arrays of the tracks
            with a phone carry its bearing (BEARING_PHONE_CHANNELS, 24 columns,
            `HeadingCalibration.with_bearing`); None: PHONE_CHANNELS only.
    """

    infiller: Infiller | None
    times: F64
    phone_frames: Sequence[PhoneFrame | None] = ()
    image_size: tuple[int, int] | None = None
    out_of_view_fraction: float = 0.5
    heading: Any = None

    def fill(self, tracks: list[Track]) -> list[Track]:
        """The missing frames of `tracks` between their first and last frame, filled in one
        batched call (source predicted); tracks come back in order."""
        times = self.times
        spans = [np.arange(t.frames[0], t.frames[-1] + 1) for t in tracks]
        pf_list = self.phone_frames
        heading = self.heading
        n_ch = N_PHONE_FEATURES if heading is None else len(BEARING_PHONE_CHANNELS)
        rows = []
        for tr, span in zip(tracks, spans):
            pos = tr.frames - span[0]
            obs = tr.states == State.OBSERVED
            lay = np.full((len(span), 5), np.nan)
            lay[pos[obs]] = tr.layouts[obs]
            mask = np.zeros(len(span), bool)
            mask[pos[obs]] = True
            phone = None
            if pf_list:
                phone = np.full((len(span), N_PHONE_FEATURES), np.nan)
                if tr.phone_id:
                    for j, f in enumerate(span):
                        pf = pf_list[f - 1] if f - 1 < len(pf_list) else None
                        if pf is not None and tr.phone_id in set(pf.ids.tolist()):
                            phone[j] = pf.features()[pf.index_of(tr.phone_id)]
                if heading is not None:  # NaN bearing without a phone
                    phone = heading.with_bearing([tr.phone_id or None], phone[None])[0]
            rows.append((lay, mask, times[span - 1], phone))
        batch = InfillBatch.pack(rows, self.image_size, phone_channels=n_ch if pf_list else None)
        res = self.infiller.fill(batch)  # type: ignore[union-attr]
        filled_all = np.asarray(res.layouts, np.float64)
        sp_all = None if res.spread is None else np.asarray(res.spread, np.float64)
        return [
            self._with_holes(
                tr,
                span,
                filled_all[i, : len(span)],
                None if sp_all is None else sp_all[i, : len(span)],
            )  # fmt: skip
            for i, (tr, span) in enumerate(zip(tracks, spans))
        ]

    def _with_holes(
        self, track: Track, span: NDArray[np.int64], filled: F64, sp: F64 | None
    ) -> Track:
        """`track` plus the filled frames of `span` it lacked (source predicted)."""
        n = len(span)
        holes = np.ones(n, bool)
        holes[track.frames - span[0]] = False
        holes &= np.isfinite(filled[:, :4]).all(axis=1) & (filled[:, 2] > 0) & (filled[:, 3] > 0)
        if not holes.any():
            return track
        h = np.flatnonzero(holes)
        new_lay = filled[h].copy()
        depth_known = np.isfinite(track.layouts[:, 4])
        if not np.isfinite(new_lay[:, 4]).all() and depth_known.any():
            new_lay[:, 4] = np.where(
                np.isfinite(new_lay[:, 4]),
                new_lay[:, 4],
                np.interp(span[h], track.frames[depth_known], track.layouts[depth_known, 4]),
            )
        new_sp = sp[h] if sp is not None else np.full((len(h), 5), np.nan)
        frames = np.r_[track.frames, span[h]]
        order = np.argsort(frames, kind="stable")
        states = hidden_states(new_lay, self.image_size, self.out_of_view_fraction)
        last_score = track.scores[np.searchsorted(track.frames, span[h]) - 1]
        return Track(
            track.id,
            frames[order],
            np.r_[track.layouts, new_lay][order],
            np.r_[track.scores, last_score][order],
            np.r_[track.states, states].astype(np.int8)[order],
            np.r_[track.sources, np.full(len(h), Source.PREDICTED)].astype(np.int8)[order],
            phone_id=track.phone_id,
            spread=np.r_[spread_of(track), new_sp][order],
        )


def stitch_by_phone(
    tracks: list[Track],
    times: F64,
    max_gap_s: float,
    log: list[tuple[int, int, int, int]] | None = None,
) -> tuple[list[Track], set[int]]:
    """Join time-disjoint tracks that carry the same phone into one id (the earlier one's).

    A later track joins when it starts after the earlier one's last sighting before it (within
    `max_gap_s` seconds), or lies wholly inside a hidden span of the earlier one (that one was
    re-identified after it); the frames between are left out for the gap filler. `log`, when
    given, gets (kept id, absorbed id, last observed frame before, first observed frame
    after) for every junction (two for a track inside a hidden span: into it and out).

    Returns:
        (tracks, ids of the tracks that absorbed another), in the input's order.
    """
    by_phone: dict[str, list[Track]] = {}
    for t in tracks:
        if t.phone_id and (t.states == State.OBSERVED).any():
            by_phone.setdefault(t.phone_id, []).append(t)
    result = {t.id: t for t in tracks}
    gone: set[int] = set()
    joined: set[int] = set()
    for group in by_phone.values():
        group.sort(key=lambda t: int(t.frames[0]))
        head = group[0]
        for nxt in group[1:]:
            seen = head.frames[head.states == State.OBSERVED]
            n_seen = nxt.frames[nxt.states == State.OBSERVED]
            start, last = int(nxt.frames[0]), int(n_seen[-1])
            before, after = seen[seen < start], seen[seen > last]
            if (
                len(before) == 0
                or len(before) + len(after) < len(seen)  # head seen during nxt
                or times[start - 1] - times[before[-1] - 1] > max_gap_s
                or (len(after) and times[after[0] - 1] - times[last - 1] > max_gap_s)
            ):
                head = nxt
                continue
            end = int(before[-1])
            resume = int(after[0]) if len(after) else None
            if log is not None:
                log.append((head.id, nxt.id, end, int(n_seen[0])))
                if resume is not None:  # nxt filled a hidden span: a second junction after it
                    log.append((head.id, nxt.id, last, resume))
            head = concat_tracks(head, nxt, end, resume, last)
            result[head.id] = head
            gone.add(nxt.id)
            joined.add(head.id)
    if not joined:
        return tracks, joined
    return [result[t.id] for t in tracks if t.id not in gone], joined


def stitch_by_motion(
    tracks: list[Track],
    times: F64,
    config: MotionStitchConfig,
    log: list[tuple[int, int, int, int]] | None = None,
) -> tuple[list[Track], dict[int, list[tuple[int, int]]], int]:
    """Join fragments of one person by their motion (`motion_links`, `chains`); `log` as
    `stitch_by_phone`'s.

    Returns:
        (tracks, joined, links): the tracks in the input's order with each chain under its
        first track's id; joined: id -> the (last, first) observed frames of each of its
        joins whose gap must stay empty (no phone on either side and longer than
        `config.fill_max_gap_s`; an empty list where every gap may be filled); links: the
        number of links made.
    """
    links = motion_links(tracks, times, config)
    if not links:
        return tracks, {}, 0
    result: dict[int, Track] = {}
    gone: set[int] = set()
    joined: dict[int, list[tuple[int, int]]] = {}
    for chain in chains(links, len(tracks)):
        head = tracks[chain[0]]
        gaps: list[tuple[int, int]] = []
        for k in chain[1:]:
            nxt = tracks[k]
            first = observed_span(nxt)[0]
            nxt = track_rows(nxt, nxt.frames >= first)
            last = observed_span(head)[1]
            if times[first - 1] - times[last - 1] > config.fill_max_gap_s and not (
                head.phone_id or nxt.phone_id
            ):
                gaps.append((last, first))
            if log is not None:
                log.append((head.id, nxt.id, int(last), int(first)))
            head = concat_tracks(head, nxt, last)
            gone.add(nxt.id)
        result[head.id] = head
        joined[head.id] = gaps
    return [result.get(t.id, t) for t in tracks if t.id not in gone], joined, len(links)

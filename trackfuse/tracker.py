"""Tracking by detection: ByteTrack's association over a batched Kalman filter, with a
visibility mask per track and frame, and hooks for an external identity matcher (phones).

Per frame (`Tracker.update`), all numpy over the active tracks at once:

1. Predict every active track by dt = t - t_prev (trackfuse.kalman). Lost tracks keep their
   centre velocity but not their size velocity (ByteTrack), so hidden boxes do not balloon.
2. Stage 1: high-score detections (score >= high_thresh) against confirmed tracks, tracked
   and lost, on cost 1 - IoU * score (score fusion), gated at `match_thresh`.
3. Stage 2: low-score detections (low_thresh <= score < high_thresh) against the tracks
   that were tracked last frame and are still unmatched, on 1 - IoU, gated at
   `low_match_thresh`: the "low-score rescue" that keeps partly occluded people.
4. Tracked tracks still unmatched become lost.
5. Stage 3: tentative tracks against the remaining high-score detections; a tentative track
   that misses is removed.
6. Unmatched high-score detections with score >= new_track_thresh start tentative tracks.
7. Lost tracks unseen for more than `track_buffer_s` seconds are removed (seconds, not
   frames, so a 7 fps and a 30 fps camera keep a hidden person equally long).
8. The identity hook, if any, sees the frame (`on_frame`) and may re-identify young tracks
   with lost or removed ones (`reidentify`): the young track takes the old id.

Visibility (`trackfuse.types.State`): a matched track is observed; an unmatched one is
out_of_view when less than `out_of_view_fraction` of its predicted box lies inside the image,
occluded otherwise. Source (`trackfuse.types.Source`): detected when matched, kalman when
predicted, predicted when a gap filler wrote it (in `finalize`).

Ids are owned by the tracker instance and start at 1.

Speed: active tracks are a struct of arrays (no per-track objects); the Kalman filter runs
in its exact factored form (trackfuse.kalman), one IoU matrix serves all three stages, and
`_assign` skips the shared solver (trackfuse.association.assignment.linear_assignment) when
the answer is provably the row-wise (or column-wise) minimum, i.e. whenever no two tracks
want the same detection. At a few boxes per frame the cost is numpy's per-call overhead
(~0.5 us a call), so the hot path counts calls: each track's last observation (t, frame,
score, box) is one row of `_obs`, copied from a per-frame detection table in one assignment;
the Kalman steps skip re-checking what update() checked; a frame of at most `_SMALL_PAIRS`
track-detection pairs whose association is stage 1 alone is matched in Python floats
(`_match_small`, bit-identical).
Median update() on a loaded 2-core CPU: ~0.05 ms at 1.4 boxes per frame, ~0.08 ms on
MOT15 KITTI-13 / ETH-Sunnyday public detections (~3 boxes, with low scores and tentative
tracks), ~0.16 ms at 50 boxes.
Memory: the history (a few small arrays per frame) grows with the sequence, for `finalize`;
`TrackerConfig(keep_history=False)` streams (bounded memory, no `finalize`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse import kalman as kf
from trackfuse.association.assignment import linear_assignment
from trackfuse.config import Config, bounded
from trackfuse.fill.base import InfillBatch, Infiller
from trackfuse.types import Detections, PhoneFrame, Source, State, Track

__all__ = [
    "FrameTracks",
    "IdentityHook",
    "ReidCandidates",
    "TrackSnapshot",
    "TrackStatus",
    "Tracker",
    "TrackerConfig",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class TrackStatus(IntEnum):
    """A track's lifecycle stage inside the tracker."""

    TENTATIVE = 0  # born, not yet confirmed (never output by finalize unless confirmed later)
    TRACKED = 1  # confirmed and matched at the last frame
    LOST = 2  # confirmed, unmatched; kept for track_buffer_s seconds
    REMOVED = 3  # dropped from the active set (kept only as a re-identification candidate)


# Plain ints for the hot path (IntEnum attribute access costs microseconds per use).
_TENTATIVE, _TRACKED, _LOST = (
    int(TrackStatus.TENTATIVE),
    int(TrackStatus.TRACKED),
    int(TrackStatus.LOST),
)
# Columns of Tracker._obs and of the per-frame detection table (the same layout, so a matched
# track's row is one copy of its detection's row).
_OBS_T, _OBS_FRAME, _OBS_SCORE, _OBS_BOX = 0, 1, 2, 3
_OBS_COLS = 7
_OBSERVED, _OCCLUDED, _OUT = int(State.OBSERVED), int(State.OCCLUDED), int(State.OUT_OF_VIEW)
_DETECTED, _KALMAN = int(Source.DETECTED), int(Source.KALMAN)
assert (_OBSERVED, _OCCLUDED, _OUT, _DETECTED, _KALMAN, _TRACKED, _LOST) == (
    0,
    1,
    2,
    0,
    1,
    1,
    2,
)  # used below
# Box conversions as (4, 4) matrices on row vectors: one matmul instead of four operations
# (the same arithmetic as trackfuse.boxes, to rounding; tested equal).
_CXCYWH_TO_XYXY = np.array(
    [[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [-0.5, 0.0, 0.5, 0.0], [0.0, -0.5, 0.0, 0.5]]
)
_XYXY_TO_CXCYWH = np.array(
    [[0.5, 0.0, -1.0, 0.0], [0.0, 0.5, 0.0, -1.0], [0.5, 0.0, 1.0, 0.0], [0.0, 0.5, 0.0, 1.0]]
)


def _iou(t_xyxy: F64, t_area: F64, d_xyxy: F64, d_area: F64) -> F64:
    """(n, D) IoU of track boxes (n, 4) with detections (D, 4), xyxy, areas given.

    The hot-path twin of `trackfuse.boxes.iou_matrix` (tested equal): no input checks or
    conversions. Track sizes are at least 1 px and detections have positive area, so the
    union is never zero and the result has no NaN (which `_assign` relies on).
    """
    wh = np.minimum(t_xyxy[:, None, 2:], d_xyxy[None, :, 2:])
    wh -= np.maximum(t_xyxy[:, None, :2], d_xyxy[None, :, :2])
    np.maximum(wh, 0.0, out=wh)
    inter = wh[..., 0] * wh[..., 1]
    union = t_area[:, None] + d_area
    union -= inter
    inter /= union
    return inter


# Frames with at most this many track-detection pairs, every detection high-score and no
# tentative track (stage 1 is then the whole association) are matched by `_match_small` in
# Python floats: at a few boxes numpy's per-call overhead (~0.5 us a call, ~20 calls) costs
# more than the arithmetic.
_SMALL_PAIRS = 6


def _match_small(
    t_xyxy: F64, t_area: F64, d_xyxy: F64, d_area: F64, d_score: F64, cfg: TrackerConfig
) -> tuple[list[int], list[bool]] | None:
    """Stage 1 of `Tracker.update` for a few tracks (n) and detections (D), in Python floats,
    when it is the whole association: the matched detection per track (n,) (-1: none) and
    the used flag per detection (D,); None when some detection is below `high_thresh` (the
    later stages have work) or two tracks want the same detection (a conflict: the numpy
    path and the shared solver decide).

    The same IEEE operations in the same order as `_iou`, the stage-1 cost and `_assign`'s
    row-wise fast path (first minimum, as argmin), so the same answer to the bit (signed
    zeros may differ inside an IoU of 0, which gives the same cost 1.0); tested against the
    numpy path.
    """
    sc = d_score.tolist()
    if min(sc) < cfg.high_thresh:
        return None
    db, da = d_xyxy.tolist(), d_area.tolist()
    thresh, fuse = cfg.match_thresh, cfg.fuse_score
    matched: list[int] = []
    used = [False] * len(db)
    for (x1, y1, x2, y2), a in zip(t_xyxy.tolist(), t_area.tolist()):
        cost = []
        for (u1, v1, u2, v2), b, s in zip(db, da, sc):
            w = min(x2, u2) - max(x1, u1)
            h = min(y2, v2) - max(y1, v1)
            inter = (w if w > 0.0 else 0.0) * (h if h > 0.0 else 0.0)
            iou = inter / ((a + b) - inter)
            cost.append(1.0 - (iou * s if fuse else iou))
        best = min(cost)
        if best > thresh:
            matched.append(-1)
            continue
        j = cost.index(best)
        if used[j]:
            return None
        used[j] = True
        matched.append(j)
    return matched, used


def _assign(cost: F64, thresh: float) -> tuple[I64, I64]:
    """Matched (rows, cols) of `linear_assignment(cost, thresh)`, with exact fast paths.

    The shared solver returns a pairing with the most allowed pairs (cost <= thresh), then
    the least total cost. If every row's cheapest allowed column is a different column, that
    pairing matches every row that can be matched, at the sum of the row minima, a lower
    bound for any pairing: it is optimal, and the solver is skipped. The same holds with
    rows and columns swapped. In most frames each track overlaps only its own detection, so
    the solver (and its per-call overhead) runs only for real conflicts in crowds.

    `cost` must have no NaN (inf marks forbidden pairs): a row's plain argmin is then its
    cheapest allowed column whenever it has one.
    """
    allowed = cost <= thresh
    rows = allowed.any(axis=1).nonzero()[0]
    if len(rows) == 0:
        return rows, rows
    cols = cost.argmin(axis=1)[rows]
    if len(cols) <= 32:  # a Python set is cheaper than array ops for a few tracks
        distinct = len(set(cols.tolist())) == len(cols)
    else:
        mark = np.zeros(cost.shape[1], bool)
        mark[cols] = True
        distinct = np.count_nonzero(mark) == len(cols)
    if distinct:
        return rows, cols
    cols = allowed.any(axis=0).nonzero()[0]
    rows = cost.argmin(axis=0)[cols]
    mark = np.zeros(cost.shape[0], bool)
    mark[rows] = True
    if np.count_nonzero(mark) == len(rows):
        return rows, cols
    m, _, _ = linear_assignment(cost, thresh)
    return m[:, 0], m[:, 1]


@dataclass(frozen=True, kw_only=True)
class TrackerConfig(Config):
    """Tracker settings, with bounds (checked on construction).

    Scores are the detector's confidences on a 0-1 scale (trackfuse's detectors give those;
    `trackfuse track` maps other scales to ranks). Defaults were chosen on the MOT15 train
    sequences, both detection sets at once (public ACF boxes rank-mapped, 7 sequences; SORT's
    Faster R-CNN boxes with their own 0-1 scores, 11 sequences), for HOTA and IDF1 with linear
    gap filling; ByteTrack's values except high 0.5 (was 0.6), new-track 0.8 (0.7), min_hits
    3 and a 2 s buffer. Thresholds trade off as follows:

    Attributes:
        high_thresh: detections at or above it take part in stage 1 and may start tracks.
            Raising it relies more on the low-score rescue (fewer false matches, more misses).
        low_thresh: detections below it are discarded. Lowering it rescues more occluded
            people and more clutter.
        new_track_thresh: a leftover high detection needs this score to start a track.
            Raising it gives fewer false tracks and later births.
        match_thresh: stage-1 gate on 1 - IoU * score. Raising it accepts weaker overlaps
            (fewer lost tracks, more identity swaps in crowds).
        low_match_thresh: stage-2 gate on 1 - IoU for low-score detections.
        unconfirmed_match_thresh: stage-3 gate for tentative tracks.
        fuse_score: multiply IoU by the detection score in stages 1 and 3.
        skip_buffer_per_s: after frames without detection (`update(None)`, detect-every),
            boxes are grown for matching by this fraction of their size per second skipped
            (at most 0.5 each side; a buffered IoU as in C-BIoU), since people move further
            between detector frames than the IoU gates allow. Raising it keeps more tracks
            at low detection rates and risks swapping people who pass close; 0 turns it off.
            Detector frames one frame apart are never buffered.
        min_hits: observations (birth included) that confirm a track. Raising it suppresses
            one-frame false positives but loses the first frames of real tracks online
            (finalize returns them once confirmed).
        confirm_on_first_frame: tracks born in the tracker's first frame are confirmed at
            once (ByteTrack), since there is no earlier frame to have missed them in.
        track_buffer_s: seconds a lost track is kept for re-matching. Raising it recovers
            longer occlusions and risks matching a different person to a stale track.
        track_buffer_phone_s: the lost-track lifetime of a track that holds (or last held)
            a phone, when longer than `track_buffer_s`: the phone vouches for the person
            still being there, so the track waits longer for them to reappear. Only tracks
            with a phone (an identity hook) are affected; camera-only tracking is unchanged.
            Default 2 s = `track_buffer_s` (off): since the offline phone and motion
            stitching re-join people after any gap, a longer wait mostly let a drifting lost
            track grab someone else (camera + phones + PDR, 4 s -> 2 s: six simulated campus
            val scenes IDSW 69 -> 62, long-gap occluded recall 0.411 -> 0.468; nine test
            scenes 99 -> 97; MOT17-derived 640 -> 624, IDF1 0.553 -> 0.559; crowd 275 -> 279).
        min_box_area: detections smaller than this (px^2; zero-area boxes always) are dropped.
        out_of_view_fraction: an unmatched track whose predicted box has less than this
            fraction of its area inside the image is out_of_view, otherwise occluded.
        lost_size_velocity: keep the size velocity while lost (False: zero it, ByteTrack).
        depth_smoothing: weight of a new depth reading in the per-track exponential average
            (1: no smoothing). Raising it follows depth changes faster and noise too.
        observed_box: "filtered" outputs the Kalman-updated box at observed frames (ByteTrack),
            "detection" the raw detection box.
        keep_trailing_lost: finalize keeps the Kalman frames after a track's last
            observation (default: dropped, as they are usually wrong once a track dies).
        reid_window_s: how long after its birth a track may still be re-identified with an
            older one by the identity hook.
        reid_memory_s: how long removed tracks stay re-identification candidates.
        low_stage_phone_lost: lost tracks that hold (or last held) a phone also take part in
            stage 2, the low-score rescue that ByteTrack gives tracked tracks only: a person
            coming out from behind a wall is partly visible and detected with a low score
            (on the simulated campus test scenes, the best detection in the ten frames after a
            long undetected span scored 0.54 at the median), too low for stage 1 and for a
            new track. Tracks without a phone (camera-only tracking) are unaffected. On the
            nine campus test scenes (seeds 2000000-8, camera + phones + linear): 125 -> 123
            identity switches, IDF1 0.609 -> 0.613.
        new_track_thresh_phone: a leftover detection scoring at least this (and under
            new_track_thresh) starts a track when the identity hook's `birth_support` vouches
            for it: a phone that no observed track holds reads a range the detection agrees
            with, i.e. someone with a phone is there. People coming out from behind a wall are
            partly visible and scored low (median 0.54 on the simulated campus scenes), and
            would otherwise wait for a high score to be tracked again. Lowering it starts
            tracks on more partly visible people and on more clutter at a phone's range. No
            hook (camera only): no effect. On the nine campus test scenes (seeds 2000000-8,
            camera + phones + pdr) 0.6 against off (0.8): HOTA 0.558 -> 0.593, IDF1 0.638 ->
            0.673, IDSW 119 -> 113, long-gap occluded recall 0.273 -> 0.329 (0.5: 0.591 /
            0.671 / 116); on MOT17-derived sequences with many phones it adds switches
            (615 -> 643) for HOTA 0.472 -> 0.474.
        keep_history: keep every frame's record for `finalize` (whole tracks, gap filling
            afterwards). False streams: memory stays bounded over any length of run, the
            per-frame results are all there is, and `finalize` raises.
        noise: the Kalman filter's noise levels.
    """

    high_thresh: float = bounded(0.5, 0.0, 1.0, "stage-1 score threshold")
    low_thresh: float = bounded(0.1, 0.0, 1.0, "lowest usable score")
    new_track_thresh: float = bounded(0.8, 0.0, 1.0, "birth score")
    match_thresh: float = bounded(0.8, 0.0, 1.0, "stage-1 cost gate")
    low_match_thresh: float = bounded(0.5, 0.0, 1.0, "stage-2 cost gate")
    unconfirmed_match_thresh: float = bounded(0.7, 0.0, 1.0, "stage-3 cost gate")
    fuse_score: bool = True
    min_hits: int = bounded(3, 1, 100, "observations to confirm", integer=True)
    confirm_on_first_frame: bool = True
    track_buffer_s: float = bounded(2.0, 0.0, 3600.0, "lost-track lifetime, seconds")
    track_buffer_phone_s: float = bounded(2.0, 0.0, 3600.0, "lost-track lifetime with a phone")
    min_box_area: float = bounded(10.0, 0.0, 1e8, "smallest detection, px^2")
    out_of_view_fraction: float = bounded(0.5, 0.0, 1.0, "inside fraction below which out of view")
    lost_size_velocity: bool = False
    depth_smoothing: float = bounded(0.3, 1e-3, 1.0, "EMA weight of new depth")
    observed_box: str = "filtered"
    keep_trailing_lost: bool = False
    reid_window_s: float = bounded(2.0, 0.0, 3600.0, "re-identification window after birth")
    reid_memory_s: float = bounded(600.0, 0.0, 1e9, "how long removed tracks stay candidates")
    low_stage_phone_lost: bool = True
    keep_history: bool = True
    new_track_thresh_phone: float = bounded(0.6, 0.0, 1.0, "birth score a phone vouches for")
    skip_buffer_per_s: float = bounded(2.0, 0.0, 100.0, "IoU buffer per skipped second")
    noise: kf.KalmanNoise = field(default_factory=kf.KalmanNoise)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if self.low_thresh > self.high_thresh:
            raise ValueError(
                f"TrackerConfig.low_thresh={self.low_thresh} > high_thresh={self.high_thresh}"
            )
        if self.observed_box not in ("filtered", "detection"):
            raise ValueError(
                f"TrackerConfig.observed_box must be 'filtered' or 'detection', "
                f"got {self.observed_box!r}"
            )
        if not isinstance(self.noise, kf.KalmanNoise):
            raise ValueError("TrackerConfig.noise must be a trackfuse.kalman.KalmanNoise")


class FrameTracks:
    """The tracker's output for one frame: every confirmed track that is not removed.

    Attributes (read-only arrays):
        frame: frame number (1-based, counts update() calls). t: seconds.
        ids: (K,) int64 track ids.
        boxes: (K, 4) xyxy pixels (observed: filtered or detection box; hidden: prediction).
        layouts: (K, 5) [cx, cy, w, h, depth] (depth: smoothed metres, NaN unknown).
        states: (K,) int8 `State` codes. sources: (K,) int8 `Source` codes.
        scores: (K,) the matched detection's score, else the last one.
        phone_ids: (K,) object array of str, '' where no phone is matched.

    Built from the tracker's per-frame arrays and a row selection, which is applied on first
    access of each attribute (a caller that reads nothing costs the tracker nothing).
    """

    __slots__ = ("frame", "t", "_rows", "_raw", "_cache")
    _FIELDS = ("ids", "layouts", "states", "sources", "scores", "phone_ids")

    def __init__(
        self,
        frame: int,
        t: float,
        ids: I64,
        layouts: F64,
        states: NDArray[np.int8],
        sources: NDArray[np.int8],
        scores: F64,
        phone_ids: NDArray[np.object_],
        rows: NDArray | slice | None = None,
    ) -> None:
        self.frame = int(frame)
        self.t = float(t)
        self._raw = (ids, layouts, states, sources, scores, phone_ids)
        self._rows = rows
        self._cache: dict[str, NDArray] = {}

    def _get(self, k: int) -> NDArray:
        name = self._FIELDS[k]
        out = self._cache.get(name)
        if out is None:
            out = self._raw[k] if self._rows is None else self._raw[k][self._rows]
            self._cache[name] = out
        return out

    ids = property(lambda self: self._get(0), doc="(K,) int64 track ids")
    layouts = property(lambda self: self._get(1), doc="(K, 5) [cx, cy, w, h, depth]")
    states = property(lambda self: self._get(2), doc="(K,) int8 State codes")
    sources = property(lambda self: self._get(3), doc="(K,) int8 Source codes")
    scores = property(lambda self: self._get(4), doc="(K,) detection scores")
    phone_ids = property(lambda self: self._get(5), doc="(K,) phone ids, '' for none")

    def __len__(self) -> int:
        return len(self.ids)

    def __repr__(self) -> str:
        return f"FrameTracks(frame={self.frame}, t={self.t}, ids={self.ids.tolist()})"

    @property
    def boxes(self) -> F64:
        """(K, 4) xyxy pixels, from the layouts (computed on access)."""
        return bx.layout_to_xyxy(self.layouts)

    def __getitem__(self, index: NDArray | slice) -> FrameTracks:
        return FrameTracks(
            self.frame, self.t, self.ids, self.layouts, self.states, self.sources,
            self.scores, self.phone_ids, rows=index,
        )  # fmt: skip

    @property
    def observed(self) -> FrameTracks:
        """Only the tracks matched to a detection in this frame."""
        return self[self.states == State.OBSERVED]


@dataclass(frozen=True, eq=False)
class TrackSnapshot:
    """Active tracks at one frame, for an identity matcher (the phone matcher, issue 4).

    Attributes:
        frame, t: frame number and seconds.
        ids: (K,) track ids. status: (K,) `TrackStatus` codes (tentative/tracked/lost).
        layouts: (K, 5) current [cx, cy, w, h, depth] (px, px, px, px, m).
        velocities: (K, 4) Kalman [vcx, vcy, vw, vh] in px/s. Together with depth and the
            camera intrinsics this gives the ground-plane motion.
        foot_points: (K, 2) bottom-centre pixel [cx, cy + h/2] (where a person meets the ground).
        depth_rate: (K,) smoothed d(depth)/dt, m/s (NaN while unknown).
        states: (K,) `State` codes at this frame. first_t: (K,) seconds of each track's birth.
        phone_ids: (K,) object, '' where none.
    """

    frame: int
    t: float
    ids: I64
    status: NDArray[np.int8]
    layouts: F64
    velocities: F64
    foot_points: F64
    depth_rate: F64
    states: NDArray[np.int8]
    first_t: F64
    phone_ids: NDArray[np.object_]

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, rows: NDArray) -> TrackSnapshot:
        """The snapshot of the tracks at `rows` (indices or a boolean mask)."""
        return TrackSnapshot(
            self.frame, self.t, self.ids[rows], self.status[rows], self.layouts[rows],
            self.velocities[rows], self.foot_points[rows], self.depth_rate[rows],
            self.states[rows], self.first_t[rows], self.phone_ids[rows],
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class ReidCandidates:
    """Older tracks a young track may be re-identified with (lost or removed, confirmed).

    Attributes:
        ids: (C,) track ids. lost: (C,) True while still in the track buffer, False if removed.
        last_t: (C,) seconds of the last observation. last_frame: (C,) its frame number.
        layouts: (C, 5) layout at the last observation. velocities: (C, 4) px/s then.
        phone_ids: (C,) object, '' where none.
    """

    ids: I64
    lost: NDArray[np.bool_]
    last_t: F64
    last_frame: I64
    layouts: F64
    velocities: F64
    phone_ids: NDArray[np.object_]

    def __len__(self) -> int:
        return len(self.ids)


@runtime_checkable
class IdentityHook(Protocol):
    """An external identity matcher (e.g. camera-to-phone matching) the tracker calls.

    on_frame(snapshot, phones): called once per update, after association, with the
        confirmed (tracked or lost) and tentative tracks; returns {track_id: phone_id} for
        tracks whose phone changed ('' or None clears it), or None for no change.
    reidentify(new_tracks, candidates): called when there are young tracked tracks (confirmed, born
        less than `reid_window_s` ago, not yet re-identified) and candidates; returns
        {new_track_id: old_track_id}. The young track then takes the old id; the frames
        between the old track's last observation and the young one's birth become hidden
        frames for the gap filler. Each old id may be used once; it must have been last seen
        before the young track was born.
    """

    def on_frame(
        self, snapshot: TrackSnapshot, phones: PhoneFrame | None
    ) -> Mapping[int, str | None] | None: ...

    def reidentify(
        self, new_tracks: TrackSnapshot, candidates: ReidCandidates
    ) -> Mapping[int, int]: ...


_ARRAYS = (
    "_ids",
    "_mean",
    "_cov",
    "_status",
    "_hits",
    "_first_t",
    "_first_frame",
    "_obs",
    "_depth",
    "_depth_rate",
    "_depth_t",
    "_phone",
    "_reid_done",
    "_cur_det",
    "_state",
)


def _buffered(xyxy: F64, b: float) -> tuple[F64, F64]:
    """(boxes grown by b x their width / height on each side, their areas)."""
    wh = xyxy[:, 2:] - xyxy[:, :2]
    g = np.concatenate([xyxy[:, :2] - b * wh, xyxy[:, 2:] + b * wh], axis=1)
    return g, ((1 + 2 * b) ** 2) * wh[:, 0] * wh[:, 1]


def _interpolate_skipped(piece: dict, times: F64) -> None:
    """In place: the rows of one dense track piece that the detector skipped while the track
    was observed (state observed, source kalman) get the linear interpolation in time of the
    detected rows around them (source predicted); rows past the last detection keep the
    Kalman prediction. Depth is interpolated where both ends have one."""
    state, source = piece["state"], piece["source"]
    skip = (state == State.OBSERVED) & (source == Source.KALMAN)
    det = np.flatnonzero(source == Source.DETECTED)
    if not skip.any() or len(det) < 2:
        return
    inside = np.zeros(len(skip), bool)
    inside[det[0] : det[-1] + 1] = True
    rows = np.flatnonzero(skip & inside)
    if not len(rows):
        return
    t = times[piece["frames"] - 1]
    lay = piece["lay"]
    for c in range(lay.shape[1]):
        ok = det[np.isfinite(lay[det, c])]
        if len(ok) >= 2:
            lay[rows, c] = np.interp(t[rows], t[ok], lay[ok, c])
    source[rows] = Source.PREDICTED


class Tracker:
    """ByteTrack-style multi-object tracker over a batched Kalman filter.

    Args:
        config: settings (defaults: `TrackerConfig()`).
        image_size: (width, height) pixels, for the out-of-view test; None: never out of view.
        frame_rate: frames per second, used for t when update() gets t=None
            (t = (frame - 1) / frame_rate, the sequence-format convention).
        identity_hook: optional `IdentityHook` (phone matcher).
    """

    def __init__(
        self,
        config: TrackerConfig | None = None,
        image_size: tuple[float, float] | None = None,
        frame_rate: float = 30.0,
        identity_hook: IdentityHook | None = None,
    ) -> None:
        self.config = config if config is not None else TrackerConfig()
        if not np.isfinite(frame_rate) or frame_rate <= 0:
            raise ValueError(f"frame_rate must be positive, got {frame_rate}")
        if image_size is not None:
            w, h = (float(v) for v in image_size)
            if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
                raise ValueError(f"image_size must be positive (width, height), got {image_size}")
            image_size = (w, h)
        self.image_size = image_size
        self._image_wh = None if image_size is None else np.array(image_size, dtype=np.float64)
        self.frame_rate = float(frame_rate)
        self.identity_hook = identity_hook
        cfg = self.config
        self._min_area = max(cfg.min_box_area, np.finfo(np.float64).tiny)  # always > 0
        self._birth_thresh = max(cfg.new_track_thresh, cfg.high_thresh)
        self._phone_birth_thresh = max(cfg.new_track_thresh_phone, cfg.high_thresh)
        self.frame = 0  # frames seen so far (the last frame's number)
        self.t: float | None = None
        self._next_id = 1
        self._init_active()
        # History, one entry per frame (finalize concatenates).
        self._frame_times: list[float] = []
        self._hist: list[tuple[I64, F64, NDArray[np.int8], F64]] = []  # ids, layouts, state, score
        self._skipped: set[int] = set()  # frames updated without detections (detect-every)
        self._skipped_s = 0.0  # seconds of such frames since the last detector frame
        self._phone_frames: list[PhoneFrame | None] = []
        self._confirmed: set[int] = set()
        self._alias: dict[int, int] = {}  # re-identified id -> the id it took
        #: the re-identifications of the latest update (and `relink` calls since): {young: old}
        self.relinked_now: dict[int, int] = {}
        # {young id: (old's last observed frame, young's first)} of this update's relinks
        self.relinked_frames: dict[int, tuple[int, int]] = {}
        self._phone_of: dict[int, str] = {}  # the last phone each id had
        # Removed confirmed tracks (re-identification candidates).
        self._dormant = {
            "ids": np.zeros(0, np.int64),
            "last_t": np.zeros(0),
            "last_frame": np.zeros(0, np.int64),
            "layouts": np.zeros((0, 5)),
            "velocities": np.zeros((0, 4)),
        }

    # -- active-track storage (struct of arrays) ------------------------------------------
    def _init_active(self) -> None:
        self._ids = np.zeros(0, np.int64)
        self._mean = np.zeros((0, kf.DIM_X))
        self._cov = np.zeros((0, 3, kf.DIM_Z))  # factored (trackfuse.kalman)
        self._status = np.zeros(0, np.int8)
        self._hits = np.zeros(0, np.int64)
        self._first_t = np.zeros(0)
        self._first_frame = np.zeros(0, np.int64)  # frame number of each track's birth
        # The last observation, one row per track (one fancy assignment per frame instead of
        # four): [t (s), frame number (exact in float64), score, cx, cy, w, h (the detection
        # box, px)]. `_OBS_*` name the columns.
        self._obs = np.zeros((0, _OBS_COLS))
        self._depth = np.zeros(0)
        self._depth_rate = np.zeros(0)
        self._depth_t = np.zeros(0)
        self._phone = np.zeros(0, dtype=object)
        self._reid_done = np.zeros(0, bool)
        self._cur_det = np.zeros(0, np.int64)  # this frame's matched detection, -1 if none
        self._state = np.zeros(0, np.int8)  # State code this frame (observed/occluded/out)
        self._n_tentative = 0

    @property
    def _last_t(self) -> F64:
        """(n,) seconds of each active track's last observation (a view of `_obs`)."""
        return self._obs[:, _OBS_T]

    @property
    def _last_frame(self) -> I64:
        """(n,) frame number of each active track's last observation (a copy)."""
        return self._obs[:, _OBS_FRAME].astype(np.int64)

    @property
    def _score(self) -> F64:
        """(n,) score of each active track's last detection (a view of `_obs`)."""
        return self._obs[:, _OBS_SCORE]

    @property
    def _obs_box(self) -> F64:
        """(n, 4) last detection box [cx, cy, w, h] px (a view of `_obs`)."""
        return self._obs[:, _OBS_BOX:]

    def _keep(self, keep: NDArray[np.bool_]) -> None:
        for name in _ARRAYS:
            setattr(self, name, getattr(self, name)[keep])

    @property
    def num_active(self) -> int:
        """Tracks currently held (tentative, tracked and lost)."""
        return len(self._ids)

    # -- the per-frame step ---------------------------------------------------------------
    def update(
        self,
        detections: Detections,
        phones: PhoneFrame | None = None,
        t: float | None = None,
    ) -> FrameTracks:
        """Advance one frame.

        Args:
            detections: this frame's detections (may be empty). Scores on a 0-1 scale.
                None: the detector did not run this frame (`--detect-every N`): the tracks
                are predicted only (`_predict_only`), keeping their last visibility state,
                their source kalman; their lost-time still counts in seconds.
            phones: this frame's phone readings, passed to the identity hook and kept for
                the gap filler; None when there are no phones.
            t: frame time in seconds (irregular spacing allowed; must not go backwards);
                None: (frame - 1) / frame_rate.

        Returns:
            `FrameTracks` of the confirmed tracks (observed and hidden) at this frame.
        """
        if detections is not None and not isinstance(detections, Detections):
            raise TypeError(
                f"detections must be trackfuse.types.Detections or None, got {type(detections)}"
            )
        cfg = self.config
        frame = self.frame + 1
        t = (frame - 1) / self.frame_rate if t is None else float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite seconds, got {t}")
        if self.t is not None and t < self.t:
            raise ValueError(f"t went backwards: {t} after {self.t}")
        dt = 0.0 if self.t is None else t - self.t
        self.frame, self.t = frame, t
        self.relinked_now = {}
        self.relinked_frames = {}
        if detections is None:
            return self._predict_only(dt, phones)

        # The detection table, one row per detection in `_obs`'s layout: [t, frame, score,
        # cx, cy, w, h]. A matched track copies its detection's row in one assignment.
        det_xyxy = detections.boxes
        det_depth = detections.depth
        tab = np.empty((len(det_xyxy), _OBS_COLS))
        np.matmul(det_xyxy, _XYXY_TO_CXCYWH, out=tab[:, _OBS_BOX:])
        tab[:, _OBS_T : _OBS_FRAME + 1] = (t, frame)
        tab[:, _OBS_SCORE] = detections.scores
        det_area = tab[:, _OBS_BOX + 2] * tab[:, _OBS_BOX + 3]
        # Usable detections: area of at least min_box_area (and > 0), score >= low_thresh.
        usable = (det_area >= self._min_area) & (tab[:, _OBS_SCORE] >= cfg.low_thresh)
        if np.count_nonzero(usable) < len(usable):
            keep_det = usable.nonzero()[0]
            tab, det_xyxy, det_depth, det_area = (
                tab[keep_det],
                det_xyxy[keep_det],
                det_depth[keep_det],
                det_area[keep_det],
            )
        det_score = tab[:, _OBS_SCORE]
        n, n_det = len(self._ids), len(tab)
        high = det_score >= cfg.high_thresh

        # 1. Predict every active track (lost ones carry no size velocity, see below).
        status = self._status
        has_tent = self._n_tentative > 0
        tentative = status == _TENTATIVE if has_tent else None
        if n:
            # dt is finite and >= 0 (checked above): the unchecked step.
            self._mean, self._cov = kf.predict_factored_unchecked(
                self._mean, self._cov, dt, cfg.noise
            )
            box = self._mean[:, :4]
            np.maximum(box[:, 2:], kf.MIN_SIZE_PX, out=box[:, 2:])
            t_xyxy = box @ _CXCYWH_TO_XYXY  # predicted boxes (and the hidden tracks' final ones)
            t_area = box[:, 2] * box[:, 3]
        m_xyxy, m_area, d_xyxy, d_area = (t_xyxy, t_area, det_xyxy, det_area) if n else (
            None, None, det_xyxy, det_area)  # fmt: skip
        skipped = self._skipped_s
        self._skipped_s = 0.0
        if n and n_det and skipped > 0 and cfg.skip_buffer_per_s > 0:
            b = min(0.5, cfg.skip_buffer_per_s * skipped)
            m_xyxy, m_area = _buffered(t_xyxy, b)
            d_xyxy, d_area = _buffered(det_xyxy, b)
        small = None
        if n and n_det and n * n_det <= _SMALL_PAIRS and not has_tent:
            small = _match_small(m_xyxy, m_area, d_xyxy, d_area, det_score, cfg)
        if small is not None:  # stage 1 was the whole association, done in Python floats
            matched = np.array(small[0], np.int64)
            used = np.array(small[1], bool)
        else:
            matched = np.empty(n, np.int64)  # index of the matched usable detection, -1: none
            matched.fill(-1)
            used = np.zeros(n_det, bool)
        if n and n_det and small is None:
            iou = _iou(m_xyxy, m_area, d_xyxy, d_area)  # (n, D)
            fused = iou * det_score if cfg.fuse_score else iou
            n_high = np.count_nonzero(high)
            all_high = n_high == n_det
            # 2. Stage 1: confirmed tracks (tracked + lost) vs high detections, cost
            #    1 - IoU * score; pairs outside the stage may not match (inf).
            cost = 1.0 - fused
            if has_tent:
                cost[tentative] = np.inf
            if not all_high:
                cost[:, ~high] = np.inf
            r, c = _assign(cost, cfg.match_thresh)
            matched[r] = c
            used[c] = True
            # 3. Stage 2: tracked tracks still unmatched vs low detections, cost 1 - IoU.
            if not all_high and len(r) < n:
                rows = (status == _TRACKED) & (matched < 0)
                if cfg.low_stage_phone_lost and self._phone_of:
                    # lost tracks that hold a phone may re-find a partly visible person
                    rows |= (status == _LOST) & (matched < 0) & self._had_phone()
                if np.count_nonzero(rows):
                    cost = 1.0 - iou
                    cost[~rows] = np.inf
                    cost[:, high] = np.inf
                    r, c = _assign(cost, cfg.low_match_thresh)
                    matched[r] = c
                    used[c] = True
            # 5. Stage 3: tentative tracks vs the remaining high detections.
            free_high = high & ~used if has_tent else None
            if has_tent and np.count_nonzero(free_high):
                cost = 1.0 - fused
                cost[~tentative] = np.inf
                cost[:, ~free_high] = np.inf
                r, c = _assign(cost, cfg.unconfirmed_match_thresh)
                matched[r] = c
                used[c] = True

        # Kalman update of all matched tracks in one call.
        hidden = matched < 0
        n_hit = n - int(np.count_nonzero(hidden))
        if n_hit:
            if n_hit == n:  # every track matched: no row selection
                sel = slice(None)
                j = matched
                obs = tab[j]
                self._mean, self._cov = kf.update_factored_unchecked(
                    self._mean, self._cov, obs[:, _OBS_BOX:], cfg.noise
                )
            else:
                sel = (~hidden).nonzero()[0]
                j = matched[sel]
                obs = tab[j]
                self._mean[sel], self._cov[sel] = kf.update_factored_unchecked(
                    self._mean[sel], self._cov[sel], obs[:, _OBS_BOX:], cfg.noise
                )
            if has_tent:  # hits only matter until confirmation
                self._hits[sel] += 1
            self._obs[sel] = obs  # last t, frame, score and detection box
            if not math.isnan(np.fmax.reduce(det_depth)):  # some detection has a depth
                depth = det_depth[j]
                if not math.isnan(np.fmax.reduce(depth)):  # some matched one has
                    self._update_depth(np.arange(n)[sel], depth, t)

        # Lifecycle. Matched -> tracked (a lost track is re-found); unmatched -> lost, and
        # its size velocity is zeroed so a hidden box keeps its size (ByteTrack). Tentative
        # tracks stay tentative until min_hits observations; unmatched ones are removed.
        if n:
            if n_hit < n:
                self._mean[hidden, 6:] = 0.0
                state = hidden.astype(np.int8)  # _OCCLUDED where hidden
                new_status = state + 1  # _TRACKED, _LOST where hidden
                if self._image_wh is not None:  # out of view: mostly outside the image
                    inside = np.minimum(t_xyxy[:, 2:], self._image_wh)
                    inside -= np.maximum(t_xyxy[:, :2], 0.0)
                    np.maximum(inside, 0.0, out=inside)
                    out = inside[:, 0] * inside[:, 1] < cfg.out_of_view_fraction * t_area
                    state += out & hidden  # _OUT = _OCCLUDED + 1
                # 7. Lost past the buffer (only unmatched tracks can be: the others were
                # observed at t).
                drop = self._obs[:, _OBS_T] < t - cfg.track_buffer_s
                if self._phone_of and self.identity_hook is not None and drop.any():
                    drop &= ~self._keeps_phone_longer(t)
            else:
                state = np.zeros(n, np.int8)
                new_status = state + 1  # all _TRACKED
                drop = None
            if has_tent:
                seen_tent = tentative & ~hidden
                wait = seen_tent & (self._hits < cfg.min_hits)
                new_status[wait] = _TENTATIVE
                promote = seen_tent ^ wait  # (wait is a subset of seen_tent)
                if np.count_nonzero(promote):
                    self._confirmed.update(self._ids[promote].tolist())
                dead_tent = tentative ^ seen_tent  # tentative & hidden
                self._n_tentative = int(np.count_nonzero(wait))
                if drop is None:
                    drop = dead_tent
                else:
                    drop |= dead_tent
                expired = drop & ~dead_tent
            else:
                expired = drop
            self._status = new_status
            self._state = state
            self._cur_det = matched
            if drop is not None and np.count_nonzero(drop):
                if np.count_nonzero(expired):
                    self._make_dormant(expired)  # re-identification candidates
                self._keep(~drop)

        # 6. Births from unmatched high detections.
        if n_hit < n_det:
            free = ~used
            born = np.flatnonzero(free & (det_score >= self._birth_thresh))
            if self.identity_hook is not None and self._birth_thresh > self._phone_birth_thresh:
                born = self._phone_births(born, free, tab, det_depth, phones)
            if len(born):
                self._birth(tab[born], det_depth[born], t, frame, born)

        # Per-frame visibility and sources (every track observed when every track matched:
        # the others were born now).
        out = self._frame_output(all_observed=n_hit == n)
        if cfg.keep_history:
            self._phone_frames.append(phones)
            self._frame_times.append(t)

        # 8. The identity hook (may relabel young tracks and drop their old selves).
        if self.identity_hook is not None:
            self._call_hook(phones, out)
            out = self._frame_output()
        if cfg.keep_history:
            self._hist.append(out[0])
        return out[1]

    def _predict_only(self, dt: float, phones: PhoneFrame | None) -> FrameTracks:
        """A frame the detector skipped (`update(None)`, `--detect-every`): every track's
        Kalman prediction, no association, births, deaths or identity-hook call. Each track
        keeps the visibility state of the last detector frame; its source is kalman."""
        cfg = self.config
        n = len(self._ids)
        self._skipped_s += dt
        if n:
            self._mean, self._cov = kf.predict_factored_unchecked(
                self._mean, self._cov, dt, cfg.noise
            )
            np.maximum(self._mean[:, 2:4], kf.MIN_SIZE_PX, out=self._mean[:, 2:4])
        self._cur_det = np.full(n, -1, np.int64)
        state = self._state.copy()
        layouts = np.empty((n, 5))
        layouts[:, :4] = self._mean[:, :4]
        layouts[:, 4] = self._depth
        source = np.ones(n, np.int8)  # kalman
        source.setflags(write=False)
        record, ft = self._pack(layouts, state, source)
        if cfg.keep_history:
            self._phone_frames.append(phones)
            self._frame_times.append(self.t)
            self._hist.append(record)
            self._skipped.add(self.frame)
        return ft

    # -- helpers of update ------------------------------------------------------------------
    def _birth(self, obs: F64, depth: F64, t: float, frame: int, det_rows: I64) -> None:
        """New tracks from detection-table rows `obs` (k, 7) (the `_obs` layout, a fresh
        array: it becomes the tracks' `_obs`), depths (k,) m and detection indices (k,)."""
        k = len(obs)
        mean, cov = kf.initiate_factored(obs[:, _OBS_BOX:], self.config.noise)
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        first = self.frame == 1 and self.config.confirm_on_first_frame
        confirm = first or self.config.min_hits <= 1
        st = np.full(k, _TRACKED if confirm else _TENTATIVE, np.int8)
        if confirm:
            self._confirmed.update(ids.tolist())
        else:
            self._n_tentative += k
        new = {
            "_ids": ids,
            "_mean": mean,
            "_cov": cov,
            "_status": st,
            "_hits": np.ones(k, np.int64),
            "_first_t": np.full(k, t),
            "_first_frame": np.full(k, frame, np.int64),
            "_obs": obs,
            "_depth": depth.copy(),
            "_depth_rate": np.full(k, np.nan),
            "_depth_t": np.where(np.isfinite(depth), t, np.nan),
            "_phone": np.full(k, "", dtype=object),
            "_reid_done": np.zeros(k, bool),
            "_cur_det": det_rows.astype(np.int64),
            "_state": np.zeros(k, np.int8),
        }
        for name in _ARRAYS:
            setattr(self, name, np.concatenate([getattr(self, name), new[name]]))

    def _had_phone(self) -> NDArray[np.bool_]:
        """(n,) True for the active tracks whose id has held a phone."""
        return np.fromiter((int(i) in self._phone_of for i in self._ids.tolist()), bool,
                           len(self._ids))  # fmt: skip

    def _phone_births(
        self, born: I64, free: NDArray[np.bool_], tab: F64, det_depth: F64,
        phones: PhoneFrame | None,
    ) -> I64:  # fmt: skip
        """`born` plus the leftover detections scoring in [new_track_thresh_phone,
        new_track_thresh) that the identity hook's `birth_support` vouches for (a phone nobody
        tracked holds reads their range), sorted."""
        fn = getattr(self.identity_hook, "birth_support", None)
        if fn is None or phones is None:
            return born
        score = tab[:, _OBS_SCORE]
        cand = np.flatnonzero(
            free & (score >= self._phone_birth_thresh) & (score < self._birth_thresh)
        )
        if not len(cand):
            return born
        lay = np.empty((len(cand), 5))
        lay[:, :4] = tab[cand, _OBS_BOX:]
        lay[:, 4] = det_depth[cand]
        ok = fn(lay, phones)
        if ok is None:
            return born
        ok = np.asarray(ok, dtype=bool).reshape(-1)
        if ok.shape != (len(cand),):
            raise ValueError(
                f"identity hook birth_support returned shape {ok.shape}, expected ({len(cand)},)"
            )
        return np.sort(np.r_[born, cand[ok]]) if ok.any() else born

    def _keeps_phone_longer(self, t: float) -> NDArray[np.bool_]:
        """(n,) tracks past `track_buffer_s` that still hold a phone (their own now, or the
        last one they had) and are within `track_buffer_phone_s`."""
        cfg = self.config
        if cfg.track_buffer_phone_s <= cfg.track_buffer_s:
            return np.zeros(len(self._ids), bool)
        holds = self._phone != ""
        if not holds.all():
            holds |= self._had_phone()
        return holds & (self._obs[:, _OBS_T] >= t - cfg.track_buffer_phone_s)

    def _update_depth(self, rows: I64, depth: F64, t: float) -> None:
        """Exponential averages of depth and of its rate for the matched `rows` (NaN: none)."""
        ok = ~np.isnan(depth)
        if np.count_nonzero(ok) < len(ok):
            rows, depth = rows[ok], depth[ok]
        a = self.config.depth_smoothing
        old = self._depth[rows]
        new = old + a * (depth - old)  # NaN where the track had no depth yet
        first = np.isnan(new)
        new[first] = depth[first]
        # Rate: (new - old) / dt, averaged the same way; dt >= 1 us so t repeats stay finite.
        rate = (new - old) / np.maximum(t - self._depth_t[rows], 1e-6)
        prev = self._depth_rate[rows]
        avg = prev + a * (rate - prev)
        fresh = np.isnan(avg)
        avg[fresh] = rate[fresh]
        self._depth_rate[rows] = avg
        self._depth[rows] = new
        self._depth_t[rows] = t

    def _make_dormant(self, rows: NDArray[np.bool_]) -> None:
        ids = self._ids[rows]
        conf = np.isin(ids, np.fromiter(self._confirmed, np.int64, len(self._confirmed)))
        if not conf.any():
            return
        d = self._dormant
        lay = np.concatenate([self._obs_box[rows][conf], self._depth[rows][conf, None]], axis=1)
        d["ids"] = np.concatenate([d["ids"], ids[conf]])
        d["last_t"] = np.concatenate([d["last_t"], self._last_t[rows][conf]])
        d["last_frame"] = np.concatenate([d["last_frame"], self._last_frame[rows][conf]])
        d["layouts"] = np.concatenate([d["layouts"], lay])
        d["velocities"] = np.concatenate([d["velocities"], self._mean[rows][conf, 4:]])
        # Forget candidates older than reid_memory_s.
        fresh = self.t - d["last_t"] <= self.config.reid_memory_s
        if not fresh.all():
            for key in d:
                d[key] = d[key][fresh]

    def _frame_output(self, all_observed: bool = False) -> tuple[tuple, FrameTracks]:
        """(history record of all active tracks, FrameTracks of the confirmed ones).
        `all_observed`: the caller knows every state is observed (sources all detected)."""
        state = self._state
        hidden = None if all_observed else state != _OBSERVED
        cxcywh = self._mean[:, :4]
        if self.config.observed_box == "detection":
            cxcywh = cxcywh.copy()
            obs = slice(None) if hidden is None else np.flatnonzero(~hidden)
            cxcywh[obs] = self._obs[obs, _OBS_BOX:]  # observed now: this frame's detection
        layouts = np.empty((len(cxcywh), 5))
        layouts[:, :4] = cxcywh
        layouts[:, 4] = self._depth
        # detected 0, kalman 1 (asserted at import); all observed: zeros, like the states
        source = state if hidden is None else hidden.view(np.int8)
        source.setflags(write=False)  # (cheaper than .flags.writeable = False)
        # The ids array is shared, not copied: it is only ever replaced, never written in
        # place (`_apply_reid` copies before relabelling).
        return self._pack(layouts, state, source)

    def _pack(
        self, layouts: F64, state: NDArray[np.int8], source: NDArray[np.int8]
    ) -> tuple[tuple, FrameTracks]:
        """(history record, FrameTracks) of this frame's arrays (read-only from here on). The
        scores are copied: a (n,) column, where sharing `_obs` would keep (n, 7) per frame in
        the history."""
        record = (self._ids, layouts, state, self._obs[:, _OBS_SCORE].copy())
        for arr in record:  # shared with FrameTracks below: the history must not change
            arr.setflags(write=False)
        ft = FrameTracks(
            self.frame, self.t, record[0], layouts, state, source, record[3],
            # Phones change in place only through the identity hook: copy only then.
            self._phone if self.identity_hook is None else self._phone.copy(),
            rows=None if self._n_tentative == 0 else self._status != _TENTATIVE,
        )  # fmt: skip
        return record, ft

    def _inside_fraction(self, cxcywh: F64) -> F64:
        """(k,) fraction of each box (k, 4) [cx, cy, w, h] (w, h > 0) inside the image."""
        half = 0.5 * cxcywh[:, 2:]
        lo = np.maximum(cxcywh[:, :2] - half, 0.0)
        hi = np.minimum(cxcywh[:, :2] + half, self._image_wh)
        inside = np.maximum(hi - lo, 0.0)
        return (inside[:, 0] * inside[:, 1]) / (4.0 * half[:, 0] * half[:, 1])

    # -- identity hook ----------------------------------------------------------------------
    def snapshot(self, states: NDArray[np.int8] | None = None) -> TrackSnapshot:
        """The active tracks now (all statuses), for an identity matcher."""
        lay = np.concatenate([self._mean[:, :4], self._depth[:, None]], axis=1)
        foot = np.stack([lay[:, 0], lay[:, 1] + lay[:, 3] / 2], axis=1)
        if states is None:
            states = np.where(self._last_frame == self.frame, _OBSERVED, _OCCLUDED)
        return TrackSnapshot(
            self.frame,
            float(self.t if self.t is not None else 0.0),
            self._ids.copy(),
            self._status.copy(),
            lay,
            self._mean[:, 4:].copy(),
            foot,
            self._depth_rate.copy(),
            np.asarray(states, np.int8).copy(),
            self._first_t.copy(),
            self._phone.copy(),
        )

    def _call_hook(self, phones: PhoneFrame | None, out: tuple[tuple, FrameTracks]) -> None:
        hook = self.identity_hook
        assert hook is not None
        snap = self.snapshot(out[0][2])
        assign = hook.on_frame(snap, phones)
        if assign:
            for tid, pid in assign.items():
                rows = np.flatnonzero(self._ids == int(tid))
                if len(rows) == 0:
                    raise ValueError(f"identity hook assigned a phone to unknown track {tid}")
                self._phone[rows] = "" if pid is None else str(pid)
                if pid:
                    self._phone_of[int(tid)] = str(pid)
        # Young confirmed tracks, not yet re-identified.
        self._reid_done |= self.t - self._first_t > self.config.reid_window_s
        young = (
            (self._status == _TRACKED)
            & ~self._reid_done
            & (self.t - self._first_t <= self.config.reid_window_s)
        )
        if not young.any():
            return
        cands = self._candidates()
        if len(cands) == 0:
            return
        new_snap = self.snapshot(out[0][2]).select(np.flatnonzero(young))
        mapping = hook.reidentify(new_snap, cands)
        if mapping:
            self._apply_reid(dict(mapping), new_snap, cands)

    def young_tracks(self, window_s: float) -> TrackSnapshot:
        """The confirmed tracks observed this frame that were born at most `window_s` seconds
        ago and not yet re-identified: the young tracks `relink` accepts."""
        young = (
            (self._status == _TRACKED)
            & ~self._reid_done
            & (self.t - self._first_t <= float(window_s))
            & (self._last_frame == self.frame)
        )
        return self.snapshot().select(np.flatnonzero(young))

    def reid_candidates(self) -> ReidCandidates:
        """The older tracks a young track may take the id of now (lost, or removed within
        `reid_memory_s`; confirmed)."""
        return self._candidates()

    def relink(self, mapping: Mapping[int, int], window_s: float | None = None) -> None:
        """Re-identify young tracks from outside the identity hook (e.g. the pipeline's phone
        ghosts, `trackfuse.relink`): each young track `new` takes the id `old` as a hook's
        `reidentify` answer would (the frames between become hidden frames for the gap
        filler; `resolve_id(new)` gives `old` from then on).

        Args:
            mapping: {young track id: old track id}; the young ids from
                `young_tracks(window_s)`, the old ones from `reid_candidates()`.
            window_s: the young tracks' window (default `TrackerConfig.reid_window_s`).
        Raises:
            ValueError: a young id is not young, an old id is not a candidate or is used
                twice, or the old track was seen after the young one was born.
        """
        if not mapping:
            return
        w = self.config.reid_window_s if window_s is None else float(window_s)
        self._apply_reid(dict(mapping), self.young_tracks(w), self._candidates())

    def resolve_id(self, track_id: int) -> int:
        """The id a track id stands for now, after every re-identification."""
        return int(self._resolve(np.array([int(track_id)], np.int64))[0])

    def _candidates(self) -> ReidCandidates:
        lost = self._status == TrackStatus.LOST
        d = self._dormant
        lay_lost = np.concatenate([self._obs_box[lost], self._depth[lost, None]], axis=1)
        ids = np.concatenate([self._ids[lost], d["ids"]])
        phone = np.array([self._phone_of.get(int(i), "") for i in ids], dtype=object)
        return ReidCandidates(
            ids,
            np.concatenate([np.ones(lost.sum(), bool), np.zeros(len(d["ids"]), bool)]),
            np.concatenate([self._last_t[lost], d["last_t"]]),
            np.concatenate([self._last_frame[lost], d["last_frame"]]),
            np.concatenate([lay_lost, d["layouts"]]),
            np.concatenate([self._mean[lost, 4:], d["velocities"]]),
            phone,
        )

    def _apply_reid(
        self, mapping: dict[int, int], new: TrackSnapshot, cands: ReidCandidates
    ) -> None:
        used: set[int] = set()
        for new_id, old_id in mapping.items():
            new_id, old_id = int(new_id), int(old_id)
            hits = np.flatnonzero(new.ids == new_id)
            if len(hits) == 0:
                raise ValueError(f"reidentify mapped {new_id}, which is not a young track")
            ci = np.flatnonzero(cands.ids == old_id)
            if len(ci) == 0:
                raise ValueError(f"reidentify mapped {new_id} to {old_id}, not a candidate")
            if old_id in used:
                raise ValueError(f"reidentify used old id {old_id} twice")
            if cands.last_t[ci[0]] >= new.first_t[hits[0]]:
                raise ValueError(
                    f"reidentify: track {old_id} was seen at t={cands.last_t[ci[0]]}, not "
                    f"before track {new_id} was born (t={new.first_t[hits[0]]})"
                )
            used.add(old_id)
            # The old track leaves the active set / the dormant pool; the young one takes its id.
            drop = self._ids == old_id
            if drop.any():
                self._keep(~drop)
            d = self._dormant
            keep_d = d["ids"] != old_id
            for key in d:
                d[key] = d[key][keep_d]
            row = self._ids == new_id
            self._ids = self._ids.copy()  # the history shares (read-only) the old array
            self._ids[row] = old_id
            self._reid_done[row] = True
            if not self._phone[row][0] and old_id in self._phone_of:
                self._phone[row] = self._phone_of[old_id]
            elif self._phone[row][0]:
                self._phone_of[old_id] = str(self._phone[row][0])
            self._alias[new_id] = old_id
            self.relinked_now[new_id] = old_id
            # the join's frames: old's last observation, the young track's first (its birth)
            self.relinked_frames[new_id] = (
                int(cands.last_frame[ci[0]]),
                int(self._first_frame[row][0]),
            )
            self._confirmed.add(old_id)

    # -- offline ---------------------------------------------------------------------------
    def _resolve(self, ids: I64) -> I64:
        if not self._alias:
            return ids
        out = ids.copy()
        for _ in range(len(self._alias) + 1):  # chains of re-identifications
            mapped = np.array([self._alias.get(int(i), int(i)) for i in out], np.int64)
            if np.array_equal(mapped, out):
                break
            out = mapped
        return out

    def reserve_ids(self, k: int) -> int:
        """Reserve `k` track ids that no live or future track will get (offline cuts of a
        track into pieces); returns the first."""
        first = self._next_id
        self._next_id += max(0, int(k))
        return first

    def finalize(self, infiller: Infiller | None = None, *, heading: Any = None) -> list[Track]:  # noqa: ANN401
        """Whole histories of the confirmed tracks, hidden spans filled by `infiller`.

        A track runs from its first to its last observation (plus the trailing Kalman frames
        when `keep_trailing_lost`). Frames in between without a detection are hidden; with an
        infiller, all of them, of all tracks, are filled in one batched `fill` call and marked
        source predicted (state occluded or out_of_view from the filled box). Frames the
        infiller leaves NaN keep their Kalman box, or are dropped where there is none (a
        re-identified track's frames after the old track was removed). Without an infiller
        hidden frames keep their Kalman boxes (source kalman).

        `heading`: a `trackfuse.heading.HeadingCalibration`; the phone arrays of the tracks
        with a phone then carry its bearing (BEARING_PHONE_CHANNELS, 24 columns,
        `HeadingCalibration.with_bearing`). None: PHONE_CHANNELS.

        Returns:
            Tracks sorted by id; the tracker can keep running afterwards.
        """
        if not self.config.keep_history:
            raise RuntimeError(
                "finalize needs the tracker's history; this tracker streams "
                "(TrackerConfig.keep_history=False): use the per-frame results"
            )
        if not self._hist:
            return []
        sizes = [len(h[0]) for h in self._hist]
        frames = np.repeat(np.arange(1, len(self._hist) + 1, dtype=np.int64), sizes)
        ids = np.concatenate([h[0] for h in self._hist])
        lay = np.concatenate([h[1] for h in self._hist])
        state = np.concatenate([h[2] for h in self._hist])
        source = np.where(state == State.OBSERVED, Source.DETECTED, Source.KALMAN).astype(np.int8)
        if self._skipped:  # frames the detector skipped: predicted, whatever their state
            source[np.isin(frames, np.fromiter(self._skipped, np.int64))] = Source.KALMAN
        score = np.concatenate([h[3] for h in self._hist])
        ids = self._resolve(ids)
        conf = np.fromiter(self._resolve_set(), np.int64)
        keep = np.isin(ids, conf)
        frames, ids, lay, state, source, score = (
            a[keep] for a in (frames, ids, lay, state, source, score)
        )
        # One row per (id, frame): observed rows win over the Kalman rows of a re-identified
        # track's old self at the same frame.
        order = np.lexsort((state != State.OBSERVED, frames, ids))
        frames, ids, lay, state, source, score = (
            a[order] for a in (frames, ids, lay, state, source, score)
        )
        first = np.ones(len(ids), bool)
        first[1:] = (ids[1:] != ids[:-1]) | (frames[1:] != frames[:-1])
        frames, ids, lay, state, source, score = (
            a[first] for a in (frames, ids, lay, state, source, score)
        )
        times = np.asarray(self._frame_times)
        bounds = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1], True])
        pieces = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            obs = np.flatnonzero(state[a:b] == State.OBSERVED)
            if len(obs) == 0:
                continue
            lo = a + obs[0]
            hi = b if self.config.keep_trailing_lost else a + obs[-1] + 1
            pieces.append(self._dense(int(ids[a]), frames[lo:hi], lay[lo:hi], state[lo:hi],
                                      source[lo:hi], score[lo:hi]))  # fmt: skip
        if self._skipped:
            for p in pieces:
                _interpolate_skipped(p, times)
        if infiller is not None:
            self._fill(pieces, infiller, times, heading)
        tracks = []
        for p in pieces:
            ok = np.isfinite(p["lay"][:, :4]).all(axis=1)
            spread = p.get("spread")
            tracks.append(
                Track(
                    p["id"],
                    p["frames"][ok],
                    p["lay"][ok],
                    p["score"][ok],
                    p["state"][ok],
                    p["source"][ok],
                    phone_id=self._phone_of.get(p["id"]) or None,
                    spread=None if spread is None else spread[ok],
                )
            )
        return tracks

    def _resolve_set(self) -> list[int]:
        return sorted(set(self._resolve(np.array(sorted(self._confirmed), np.int64)).tolist()))

    @staticmethod
    def _dense(tid: int, frames: I64, lay: F64, state, source, score) -> dict:
        """Expand one track's rows onto every frame number from first to last (NaN holes)."""
        span = np.arange(frames[0], frames[-1] + 1)
        pos = frames - frames[0]
        n = len(span)
        d_lay = np.full((n, 5), np.nan)
        d_lay[pos] = lay
        d_state = np.full(n, State.OCCLUDED, np.int8)
        d_state[pos] = state
        d_source = np.full(n, Source.KALMAN, np.int8)
        d_source[pos] = source
        d_score = np.full(n, np.nan)
        d_score[pos] = score
        # Hidden frames carry the last detected score.
        filled = np.maximum.accumulate(np.where(np.isfinite(d_score), np.arange(n), 0))
        d_score = d_score[filled]
        return {"id": tid, "frames": span, "lay": d_lay, "state": d_state,
                "source": d_source, "score": d_score}  # fmt: skip

    def _fill(
        self,
        pieces: list[dict],
        infiller: Infiller,
        times: F64,
        heading: Any = None,  # noqa: ANN401
    ) -> None:
        gapped = [p for p in pieces if (p["state"] != State.OBSERVED).any()]
        if not gapped:
            return
        with_phone = [self._phone_of.get(p["id"]) for p in gapped]
        n_phone = n_batch = None
        if any(with_phone) and any(pf is not None for pf in self._phone_frames):
            from trackfuse.channels import BEARING_PHONE_CHANNELS, PHONE_CHANNELS

            n_phone = len(PHONE_CHANNELS)
            n_batch = n_phone if heading is None else len(BEARING_PHONE_CHANNELS)
        rows = []
        for i, p in enumerate(gapped):
            obs = p["state"] == State.OBSERVED
            lay = np.where(obs[:, None], p["lay"], np.nan)
            ph = None
            pid = with_phone[i]
            if n_phone is not None and pid:
                ph = np.full((len(p["frames"]), n_phone), np.nan)
                for k, fr in enumerate(p["frames"]):
                    pf = self._phone_frames[fr - 1]
                    if pf is not None and pid in set(pf.ids.tolist()):
                        ph[k] = pf.features()[pf.index_of(pid)]
                if heading is not None:
                    ph = heading.with_bearing([pid], ph[None])[0]
            rows.append((lay, obs, times[p["frames"] - 1], ph))
        batch = InfillBatch.pack(rows, self.image_size, phone_channels=n_batch)
        layouts = batch.layouts
        result = infiller.fill(batch)
        out = np.asarray(result.layouts, dtype=np.float64)
        if out.shape != layouts.shape:
            raise ValueError(
                f"{infiller.name} returned layouts {out.shape}, expected {layouts.shape}"
            )
        spread = None if result.spread is None else np.asarray(result.spread, dtype=np.float64)
        for i, p in enumerate(gapped):
            n = len(p["frames"])
            hidden = p["state"] != State.OBSERVED
            new = out[i, :n]
            good = hidden & np.isfinite(new[:, :4]).all(axis=1)
            if good.any():
                new_lay = new[good].copy()
                # Depth the filler could not fill keeps the Kalman-time (smoothed) depth.
                keep_depth = ~np.isfinite(new_lay[:, 4])
                new_lay[keep_depth, 4] = p["lay"][good][keep_depth, 4]
                p["lay"][good] = new_lay
                p["source"][good] = Source.PREDICTED
                st = np.full(good.sum(), State.OCCLUDED, np.int8)
                if self.image_size is not None:
                    frac = self._inside_fraction(new_lay[:, :4])
                    st[frac < self.config.out_of_view_fraction] = State.OUT_OF_VIEW
                p["state"][good] = st
            if spread is not None:
                sp = np.zeros((n, 5))
                sp[hidden] = spread[i, :n][hidden]
                p["spread"] = sp

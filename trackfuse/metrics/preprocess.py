"""MOTChallenge evaluation data: ground truth and tracker boxes per frame, filtered as TrackEval.

`prepare_sequence` turns flat MOTChallenge rows (ground truth and tracker output of one
sequence) into per-frame arrays with the pairwise IoU, after exactly the preprocessing of
TrackEval's `MotChallenge2DBox.get_preprocessed_seq_data` (class "pedestrian"):

MOT16 / MOT17 / MOT20 (benchmark "MOT16+"; gt with MOTChallenge classes 1..13)
  1. Per frame, tracker boxes are matched one-to-one to *all* gt boxes (Hungarian on IoU,
     pairs with IoU < 0.5 may not match). Tracker boxes matched to a gt box of a distractor
     class are removed: 2 person_on_vehicle, 7 static_person, 8 distractor, 12 reflection
     (and 6 non_mot_vehicle on MOT20). Tracker boxes matched to zero-marked class-1 gt are
     kept, as TrackEval keeps them.
  2. Only gt rows with consider != 0 and class 1 (pedestrian) are evaluated.
MOT15 (no classes: the class column is -1)
  Only rows with consider == 0 are removed; tracker boxes are never removed.

`benchmark="auto"` picks MOT15 when the gt has no class column or a class outside 1..13
(MOT15 stores -1 there), MOT20 when the sequence name starts with "MOT20", MOT16+ otherwise.

Boxes are [left, top, width, height] in pixels (tlwh); frames are numbered from 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from trackfuse.boxes import iou_matrix, tlwh_to_xyxy

__all__ = [
    "DISTRACTOR_CLASSES",
    "DISTRACTOR_CLASSES_MOT20",
    "PEDESTRIAN",
    "EvalSequence",
    "prepare_sequence",
    "resolve_benchmark",
]

PEDESTRIAN = 1
# person_on_vehicle, static_person, distractor, reflection (TrackEval's distractor_class_names)
DISTRACTOR_CLASSES: tuple[int, ...] = (2, 7, 8, 12)
# MOT20 adds non_mot_vehicle
DISTRACTOR_CLASSES_MOT20: tuple[int, ...] = (2, 7, 8, 12, 6)
VALID_CLASSES = np.arange(1, 14)
_EPS = np.finfo(float).eps
BENCHMARKS = ("auto", "MOT15", "MOT16+", "MOT20")

IntArray = NDArray[np.int64]
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class EvalSequence:
    """One sequence ready for evaluation: per frame t = 0 .. num_frames-1 (frame t + 1).

    Attributes:
        name: sequence name (for messages and tables).
        num_frames: number of frames (seqLength).
        frame_rate: frames per second (used by the occlusion gap split).
        gt_ids: per frame, evaluated gt ids (G_t,) int64 (the ids of gt.txt).
        gt_tlwh: per frame, (G_t, 4) gt boxes, pixels.
        tr_ids: per frame, tracker ids kept after preprocessing (T_t,) int64.
        tr_tlwh: per frame, (T_t, 4) tracker boxes, pixels.
        similarity: per frame, (G_t, T_t) IoU in [0, 1].
        benchmark: "MOT15", "MOT16+" or "MOT20": the preprocessing that was applied.
        removed_tracker_boxes: tracker boxes removed as matches of distractor gt.
    """

    name: str
    num_frames: int
    frame_rate: float
    gt_ids: list[IntArray]
    gt_tlwh: list[F64]
    tr_ids: list[IntArray]
    tr_tlwh: list[F64]
    similarity: list[F64]
    benchmark: str
    removed_tracker_boxes: int = 0

    @property
    def num_gt_dets(self) -> int:
        """Evaluated gt boxes over the sequence."""
        return int(sum(len(x) for x in self.gt_ids))

    @property
    def num_tracker_dets(self) -> int:
        """Tracker boxes over the sequence (after preprocessing)."""
        return int(sum(len(x) for x in self.tr_ids))

    @property
    def unique_gt_ids(self) -> IntArray:
        """Sorted distinct evaluated gt ids."""
        return _unique_concat(self.gt_ids)

    @property
    def unique_tracker_ids(self) -> IntArray:
        """Sorted distinct tracker ids."""
        return _unique_concat(self.tr_ids)


def _unique_concat(parts: list[IntArray]) -> IntArray:
    if not parts:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate(parts)).astype(np.int64)


def resolve_benchmark(benchmark: str, name: str, classes: ArrayLike | None) -> str:
    """The preprocessing to apply: "MOT15", "MOT16+" or "MOT20" (see the module docstring)."""
    if benchmark not in BENCHMARKS:
        raise ValueError(f"benchmark must be one of {BENCHMARKS}, got {benchmark!r}")
    if benchmark != "auto":
        return benchmark
    if classes is None:
        return "MOT15"
    cls = np.asarray(classes)
    if cls.size and not np.isin(cls, VALID_CLASSES).all():
        return "MOT15"
    return "MOT20" if name.upper().startswith("MOT20") else "MOT16+"


def _split_by_frame(frames: IntArray, num_frames: int, *arrays: NDArray) -> list[list[NDArray]]:
    """Split row-aligned arrays into per-frame lists (frames 1..num_frames), stable order."""
    order = np.argsort(frames, kind="stable")
    f = frames[order]
    bounds = np.searchsorted(f, np.arange(1, num_frames + 2))
    out = []
    for arr in arrays:
        a = arr[order]
        out.append([a[bounds[t] : bounds[t + 1]] for t in range(num_frames)])
    return out


def _check_rows(
    what: str, frames: IntArray, ids: IntArray, tlwh: F64, num_frames: int, source: str
) -> None:
    """Raise ValueError naming the file and the first bad row (frame range, NaN, duplicates)."""
    n = len(frames)
    if ids.shape != (n,) or tlwh.shape != (n, 4):
        raise ValueError(
            f"{source}: {what} arrays are not aligned: frames {frames.shape}, ids {ids.shape}, "
            f"tlwh {tlwh.shape}"
        )
    bad = np.flatnonzero((frames < 1) | (frames > num_frames))
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"{source}: {what} row {i + 1} has frame {frames[i]} outside 1..{num_frames} "
            f"(seqLength); {bad.size} such rows"
        )
    bad = np.flatnonzero(~np.isfinite(tlwh).all(axis=1))
    if bad.size:
        i = bad[0]
        raise ValueError(f"{source}: {what} row {i + 1} (frame {frames[i]}) has a non-finite box")
    if n:
        code = frames.astype(np.int64) * (int(ids.max()) - int(ids.min()) + 1) + (ids - ids.min())
        uniq, first, counts = np.unique(code, return_index=True, return_counts=True)
        if (counts > 1).any():
            i = first[np.flatnonzero(counts > 1)[0]]
            raise ValueError(
                f"{source}: {what} id {ids[i]} appears more than once in frame {frames[i]} "
                f"(row {i + 1}); ids must be unique per frame"
            )


def prepare_sequence(
    gt_frames: ArrayLike,
    gt_ids: ArrayLike,
    gt_tlwh: ArrayLike,
    tr_frames: ArrayLike,
    tr_ids: ArrayLike,
    tr_tlwh: ArrayLike,
    *,
    num_frames: int,
    gt_consider: ArrayLike | None = None,
    gt_classes: ArrayLike | None = None,
    frame_rate: float = 30.0,
    name: str = "",
    benchmark: str = "auto",
    gt_source: str = "ground truth",
    tr_source: str = "tracks",
) -> EvalSequence:
    """Filter one sequence as TrackEval's MotChallenge2DBox does and pair boxes per frame.

    Args:
        gt_frames, gt_ids, gt_tlwh: gt rows (N,), (N,), (N, 4) pixels.
        tr_frames, tr_ids, tr_tlwh: tracker rows (M,), (M,), (M, 4) pixels.
        num_frames: seqLength; rows outside 1..num_frames are an error (as in TrackEval).
        gt_consider: (N,) the 7th gt column (0 = ignore the row); None = all considered.
        gt_classes: (N,) the 8th gt column (MOTChallenge class); None = no classes (MOT15).
        frame_rate: frames per second, stored for time-based metrics.
        name: the sequence name; benchmark: "auto", "MOT15", "MOT16+" or "MOT20".
        gt_source, tr_source: what to name in error messages (e.g. the file paths).

    Raises:
        ValueError: naming the source, row and frame: misaligned arrays, a frame outside the
            sequence, a non-finite box, an id twice in a frame, or (MOT16+/MOT20) a gt class
            outside 1..13.
    """
    gf = np.asarray(gt_frames, dtype=np.int64).reshape(-1)
    gi = np.asarray(gt_ids, dtype=np.int64).reshape(-1)
    gb = np.asarray(gt_tlwh, dtype=np.float64).reshape(-1, 4)
    tf = np.asarray(tr_frames, dtype=np.int64).reshape(-1)
    ti = np.asarray(tr_ids, dtype=np.int64).reshape(-1)
    tb = np.asarray(tr_tlwh, dtype=np.float64).reshape(-1, 4)
    num_frames = int(num_frames)
    if num_frames < 1:
        raise ValueError(f"{name or gt_source}: num_frames must be >= 1, got {num_frames}")
    _check_rows("gt", gf, gi, gb, num_frames, gt_source)
    _check_rows("tracker", tf, ti, tb, num_frames, tr_source)
    consider = (
        np.ones(len(gf), dtype=np.int64)
        if gt_consider is None
        else np.asarray(gt_consider, dtype=np.float64).reshape(-1).astype(np.int64)
    )
    classes_in = None if gt_classes is None else np.asarray(gt_classes).reshape(-1)
    bench = resolve_benchmark(benchmark, name, classes_in)
    classes = (
        np.full(len(gf), PEDESTRIAN, dtype=np.int64)
        if classes_in is None
        else classes_in.astype(np.float64).astype(np.int64)
    )
    if consider.shape != gf.shape or classes.shape != gf.shape:
        raise ValueError(f"{gt_source}: consider/classes not aligned with the gt rows")
    if bench != "MOT15":
        bad = np.flatnonzero(~np.isin(classes, VALID_CLASSES))
        if bad.size:
            i = bad[0]
            raise ValueError(
                f"{gt_source}: row {i + 1} (frame {gf[i]}) has class {classes[i]}, not a "
                f"MOTChallenge class 1..13; evaluate it as MOT15 (no classes) instead"
            )
    distractors = np.asarray(DISTRACTOR_CLASSES_MOT20 if bench == "MOT20" else DISTRACTOR_CLASSES)

    g_ids, g_box, g_cons, g_cls = _split_by_frame(gf, num_frames, gi, gb, consider, classes)
    t_ids, t_box = _split_by_frame(tf, num_frames, ti, tb)
    out_g_ids, out_g_box, out_t_ids, out_t_box, out_sim = [], [], [], [], []
    removed = 0
    for t in range(num_frames):
        sim = iou_matrix(tlwh_to_xyxy(g_box[t]), tlwh_to_xyxy(t_box[t]))
        keep_tr = np.ones(len(t_ids[t]), dtype=bool)
        if bench != "MOT15" and sim.size:
            scores = np.where(sim < 0.5 - _EPS, 0.0, sim)
            rows, cols = linear_sum_assignment(-scores)
            ok = scores[rows, cols] > _EPS
            rows, cols = rows[ok], cols[ok]
            drop = cols[np.isin(g_cls[t][rows], distractors)]
            keep_tr[drop] = False
            removed += int(drop.size)
        if bench != "MOT15":
            keep_gt = (g_cons[t] != 0) & (g_cls[t] == PEDESTRIAN)
        else:
            keep_gt = g_cons[t] != 0
        out_g_ids.append(g_ids[t][keep_gt])
        out_g_box.append(g_box[t][keep_gt])
        out_t_ids.append(t_ids[t][keep_tr])
        out_t_box.append(t_box[t][keep_tr])
        out_sim.append(sim[keep_gt][:, keep_tr])
    return EvalSequence(
        name=name,
        num_frames=num_frames,
        frame_rate=float(frame_rate),
        gt_ids=out_g_ids,
        gt_tlwh=out_g_box,
        tr_ids=out_t_ids,
        tr_tlwh=out_t_box,
        similarity=out_sim,
        benchmark=bench,
        removed_tracker_boxes=removed,
    )

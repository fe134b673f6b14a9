"""Occlusion recovery: how well tracks cover ground-truth boxes that the detector missed.

A gt box is *undetected* when, in its frame, the one-to-one Hungarian matching between the
evaluated gt boxes and the detections (IoU, pairs below `det_iou` may not match) leaves it
unmatched. Per gt id, maximal runs of consecutive frames (in frame numbers) in which the id is
present and undetected form *gaps*; a gap is short when it lasts less than `long_gap_s`
seconds (run length / frame rate), long otherwise.

Over the undetected gt boxes, the tracker boxes are matched one-to-one per frame to *all*
evaluated gt boxes (Hungarian maximising IoU, positive IoU only), so a track box can cover one
person only:
- occluded_recall: fraction of undetected gt boxes whose matched track box has
  IoU >= `iou_threshold` (default 0.5);
- occluded_iou: mean IoU of the matched track box over the undetected gt boxes, 0 for a box
  that no track box covers (so it falls both with misses and with poor localisation).
Both come overall and split into short and long gaps (`_short`, `_long`). A split with no
undetected box gives NaN (null in JSON). Counts (`OcclusionCounts`) add over sequences.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from trackfuse.boxes import iou_matrix, tlwh_to_xyxy
from trackfuse.metrics.preprocess import EvalSequence

__all__ = ["OcclusionCounts", "occlusion_recovery", "undetected_mask"]


@dataclass(frozen=True)
class OcclusionCounts:
    """Sums over undetected gt boxes, per gap length (short < long_gap_s <= long)."""

    boxes_short: int = 0
    boxes_long: int = 0
    recovered_short: int = 0
    recovered_long: int = 0
    iou_sum_short: float = 0.0
    iou_sum_long: float = 0.0
    gaps_short: int = 0
    gaps_long: int = 0

    def __add__(self, other: OcclusionCounts) -> OcclusionCounts:
        return OcclusionCounts(
            **{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)}
        )

    def summary(self) -> dict[str, float | int]:
        """occluded_recall[_short|_long], occluded_iou[_short|_long] (fractions, NaN where no
        box), occluded_boxes[_short|_long], occluded_gaps_short/_long (counts)."""
        nan = float("nan")
        n = self.boxes_short + self.boxes_long
        rec = self.recovered_short + self.recovered_long
        iou = self.iou_sum_short + self.iou_sum_long
        return {
            "occluded_recall": rec / n if n else nan,
            "occluded_recall_short": (
                self.recovered_short / self.boxes_short if self.boxes_short else nan
            ),
            "occluded_recall_long": self.recovered_long / self.boxes_long
            if self.boxes_long
            else nan,
            "occluded_iou": iou / n if n else nan,
            "occluded_iou_short": self.iou_sum_short / self.boxes_short
            if self.boxes_short
            else nan,
            "occluded_iou_long": self.iou_sum_long / self.boxes_long if self.boxes_long else nan,
            "occluded_boxes": int(n),
            "occluded_boxes_short": int(self.boxes_short),
            "occluded_boxes_long": int(self.boxes_long),
            "occluded_gaps_short": int(self.gaps_short),
            "occluded_gaps_long": int(self.gaps_long),
        }


def _match_iou(sim: np.ndarray, min_iou: float) -> np.ndarray:
    """Per gt row, the IoU of its one-to-one Hungarian partner (0 where none), (G,)."""
    out = np.zeros(sim.shape[0])
    if sim.size == 0:
        return out
    score = np.where(sim >= min_iou, sim, 0.0)
    rows, cols = linear_sum_assignment(-score)
    ok = score[rows, cols] > 0
    out[rows[ok]] = sim[rows[ok], cols[ok]]
    return out


def undetected_mask(
    seq: EvalSequence,
    det_frames: ArrayLike,
    det_tlwh: ArrayLike,
    *,
    det_iou: float = 0.5,
) -> list[np.ndarray]:
    """Per frame, (G_t,) bool: True where the evaluated gt box has no detection.

    Args:
        seq: the prepared sequence (its evaluated gt boxes are used).
        det_frames: (D,) frame numbers of the detections (1-based); rows outside the sequence
            are ignored.
        det_tlwh: (D, 4) detection boxes, pixels.
        det_iou: IoU at which a detection counts as detecting a gt box.
    """
    df = np.asarray(det_frames, dtype=np.int64).reshape(-1)
    db = np.asarray(det_tlwh, dtype=np.float64).reshape(-1, 4)
    if db.shape[0] != df.shape[0]:
        raise ValueError(f"detections: {df.shape[0]} frames but {db.shape[0]} boxes")
    order = np.argsort(df, kind="stable")
    df, db = df[order], db[order]
    bounds = np.searchsorted(df, np.arange(1, seq.num_frames + 2))
    out = []
    for t in range(seq.num_frames):
        boxes = db[bounds[t] : bounds[t + 1]]
        sim = iou_matrix(tlwh_to_xyxy(seq.gt_tlwh[t]), tlwh_to_xyxy(boxes))
        out.append(_match_iou(sim, det_iou) <= 0)
    return out


def occlusion_recovery(
    seq: EvalSequence,
    undetected: list[np.ndarray],
    *,
    iou_threshold: float = 0.5,
    long_gap_s: float = 1.0,
) -> OcclusionCounts:
    """Occlusion-recovery counts of one sequence (see the module docstring).

    Args:
        seq: prepared sequence (gt, tracker boxes and their IoU per frame).
        undetected: per frame (G_t,) bool, from `undetected_mask`.
        iou_threshold: IoU at which a track box recovers a gt box (raising it asks for
            tighter boxes in the gaps).
        long_gap_s: gaps lasting at least this many seconds are "long".
    """
    if len(undetected) != seq.num_frames:
        raise ValueError(f"undetected: {len(undetected)} frames, sequence has {seq.num_frames}")
    frames, ids, ious = [], [], []
    for t in range(seq.num_frames):
        u = np.asarray(undetected[t], dtype=bool)
        if u.shape != seq.gt_ids[t].shape:
            raise ValueError(f"undetected[{t}]: shape {u.shape}, gt has {seq.gt_ids[t].shape}")
        if not u.any():
            continue
        best = _match_iou(seq.similarity[t], 1e-12)
        frames.append(np.full(int(u.sum()), t + 1))
        ids.append(seq.gt_ids[t][u])
        ious.append(best[u])
    if not frames:
        return OcclusionCounts()
    f = np.concatenate(frames)
    i = np.concatenate(ids)
    iou = np.concatenate(ious)
    order = np.lexsort((f, i))
    f, i, iou = f[order], i[order], iou[order]
    # gap starts where the id changes or the frame is not the previous one + 1
    start = np.ones(len(f), dtype=bool)
    start[1:] = (i[1:] != i[:-1]) | (f[1:] != f[:-1] + 1)
    gap = np.cumsum(start) - 1
    length = np.bincount(gap)
    is_long = (length[gap] / seq.frame_rate) >= long_gap_s - 1e-9
    rec = iou >= iou_threshold - 1e-12
    gap_long = length / seq.frame_rate >= long_gap_s - 1e-9
    return OcclusionCounts(
        boxes_short=int((~is_long).sum()),
        boxes_long=int(is_long.sum()),
        recovered_short=int((rec & ~is_long).sum()),
        recovered_long=int((rec & is_long).sum()),
        iou_sum_short=float(iou[~is_long].sum()),
        iou_sum_long=float(iou[is_long].sum()),
        gaps_short=int((~gap_long).sum()),
        gaps_long=int(gap_long.sum()),
    )

"""CLEAR MOT and identity metrics through motmetrics 1.4.0, on distances trackfuse computes.

motmetrics 1.4.0 is the engine (matching with the previous frame's correspondences kept,
switches, fragmentations, the global IDF1 assignment), but two of its parts break on NumPy 2 /
pandas >= 2: `mm.distances.iou_matrix` (np.asfarray) and `merge_event_dataframes`
(DataFrame.append). So: the distance given to `MOTAccumulator.update` is 1 - IoU from the
prepared sequence (NaN, "may not pair", where IoU < 0.5, as TrackEval's threshold), each
sequence is computed on its own with `mm.metrics.create().compute`, and sequences combine by
summing counts and recomputing the ratios (`combine_clear`), which is what TrackEval's combined
row does. Nothing in numpy or pandas is patched.

MOTP here is TrackEval's: the mean IoU of the matched pairs, a fraction in [0, 1] (higher is
better); motmetrics' own `motp` is the mean distance 1 - IoU (`motp_distance`).

Against TrackEval (its reference run on MOT17 train, tests/test_metrics_parity.py): IDF1 and
the identity counts are equal; MOTA differs by at most 4e-4 per sequence, because motmetrics
keeps a gt's last correspondence across frames where it was unmatched while TrackEval's CLEAR
prefers only the previous frame's; MT/PT/ML/Frag follow motmetrics' definitions and can
differ from TrackEval's by a few tracks.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import motmetrics as mm
import numpy as np
from numpy.typing import NDArray

from trackfuse.metrics.preprocess import EvalSequence

__all__ = ["ClearCounts", "MatchTable", "clear_identity", "combine_clear"]

_MM_METRICS = [
    "num_frames",
    "num_matches",
    "num_switches",
    "num_false_positives",
    "num_misses",
    "num_objects",
    "num_predictions",
    "num_unique_objects",
    "mostly_tracked",
    "partially_tracked",
    "mostly_lost",
    "num_fragmentations",
    "motp",
    "idtp",
    "idfp",
    "idfn",
]


@dataclass(frozen=True)
class MatchTable:
    """The CLEAR matching, one row per matched (gt, track) pair and frame, (K,) each."""

    frames: NDArray[np.int64]
    gt_ids: NDArray[np.int64]
    track_ids: NDArray[np.int64]
    iou: NDArray[np.float64]


@dataclass(frozen=True)
class ClearCounts:
    """Integer counts of one sequence (or the sum of several) and the IoU sum of matches.

    `ratios()` gives MOTA, MOTP, MODA, IDF1, IDP, IDR, Recall, Precision as fractions.
    """

    frames: int = 0
    matches: int = 0
    switches: int = 0
    fp: int = 0
    fn: int = 0
    gt: int = 0
    predictions: int = 0
    gt_ids: int = 0
    mt: int = 0
    pt: int = 0
    ml: int = 0
    frag: int = 0
    idtp: int = 0
    idfp: int = 0
    idfn: int = 0
    iou_sum: float = 0.0

    def __add__(self, other: ClearCounts) -> ClearCounts:
        return ClearCounts(
            **{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)}
        )

    def ratios(self) -> dict[str, float]:
        """MOTA = 1 - (FN + FP + IDSW) / GT; MOTP = mean IoU of matches; IDF1 = 2 IDTP /
        (2 IDTP + IDFP + IDFN); IDP = IDTP / (IDTP + IDFP); IDR = IDTP / (IDTP + IDFN).
        Empty denominators give NaN (MOTA of an empty gt), or 0 for the identity ratios."""
        nan = float("nan")
        gt = self.gt
        return {
            "MOTA": 1.0 - (self.fn + self.fp + self.switches) / gt if gt else nan,
            "MODA": 1.0 - (self.fn + self.fp) / gt if gt else nan,
            "MOTP": self.iou_sum / self.matches if self.matches else nan,
            "motp_distance": 1.0 - self.iou_sum / self.matches if self.matches else nan,
            "Recall": self.matches / gt if gt else nan,
            "Precision": self.matches / self.predictions if self.predictions else nan,
            "IDF1": _div(2 * self.idtp, 2 * self.idtp + self.idfp + self.idfn),
            "IDP": _div(self.idtp, self.idtp + self.idfp),
            "IDR": _div(self.idtp, self.idtp + self.idfn),
        }


def _div(a: float, b: float) -> float:
    return float(a) / b if b else 0.0


def _accumulate(seq: EvalSequence) -> mm.MOTAccumulator:
    acc = mm.MOTAccumulator(auto_id=False)
    for t in range(seq.num_frames):
        sim = seq.similarity[t]
        dist = np.where(sim >= 0.5 - np.finfo(float).eps, 1.0 - sim, np.nan)
        acc.update(seq.gt_ids[t].tolist(), seq.tr_ids[t].tolist(), dist, frameid=t + 1)
    return acc


def clear_identity(seq: EvalSequence) -> tuple[ClearCounts, MatchTable]:
    """CLEAR MOT + identity counts of one sequence, and the per-frame matching.

    Returns:
        counts: integer counts (see `ClearCounts`); `counts.ratios()` for MOTA, IDF1, ...
        matches: the (gt, track) pairs matched by CLEAR in each frame (MATCH and SWITCH
            events), used by the phone-identity and occlusion metrics.
    """
    acc = _accumulate(seq)
    mh = mm.metrics.create()
    row = mh.compute(acc, metrics=_MM_METRICS, name=seq.name or "seq").iloc[0]
    ev = acc.mot_events
    is_match = ev["Type"].isin(["MATCH", "SWITCH"]).to_numpy()
    frames = ev.index.get_level_values(0).to_numpy()[is_match].astype(np.int64)
    oid = ev["OId"].to_numpy()[is_match].astype(np.int64)
    hid = ev["HId"].to_numpy()[is_match].astype(np.int64)
    dist = ev["D"].to_numpy()[is_match].astype(np.float64)
    matches = MatchTable(frames=frames, gt_ids=oid, track_ids=hid, iou=1.0 - dist)
    counts = ClearCounts(
        frames=int(row["num_frames"]),
        # CLEAR true positives: motmetrics' MATCH plus SWITCH events (num_matches excludes
        # the switches)
        matches=int(len(frames)),
        switches=int(row["num_switches"]),
        fp=int(row["num_false_positives"]),
        fn=int(row["num_misses"]),
        gt=int(row["num_objects"]),
        predictions=int(row["num_predictions"]),
        gt_ids=int(row["num_unique_objects"]),
        mt=int(row["mostly_tracked"]),
        pt=int(row["partially_tracked"]),
        ml=int(row["mostly_lost"]),
        frag=int(row["num_fragmentations"]),
        idtp=int(round(float(row["idtp"]))),
        idfp=int(round(float(row["idfp"]))),
        idfn=int(round(float(row["idfn"]))),
        iou_sum=float(matches.iou.sum()),
    )
    return counts, matches


def combine_clear(parts: list[ClearCounts]) -> ClearCounts:
    """Sum the counts of several sequences (ratios are then recomputed from the sums)."""
    total = ClearCounts()
    for p in parts:
        total = total + p
    return total

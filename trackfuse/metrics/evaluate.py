"""One sequence's full evaluation, and the combined figure over several sequences.

`evaluate_sequence` runs the MOTChallenge preprocessing, HOTA, CLEAR/identity, the occlusion
recovery (when detections are given) and the phone-identity metrics (when phone assignments
and owners are given) and returns the counts; `SequenceEvaluation.metrics()` flattens them to
the dict `trackfuse evaluate` writes. `combine` sums counts over sequences (TrackEval's way).

Keys of `metrics()` (ratios are fractions in [0, 1]; counts are ints; NaN = undefined):
  HOTA DetA AssA LocA DetRe DetPr AssRe AssPr HOTA(0) LocA(0)       (TrackEval HOTA, alpha mean)
  MOTA MOTP MODA IDF1 IDP IDR Recall Precision                       (MOTP = mean IoU of matches)
  IDSW FP FN MT PT ML Frag GT_Dets Dets GT_IDs CLR_TP IDTP IDFP IDFN (counts)
  occluded_recall[_short|_long] occluded_iou[_short|_long] occluded_boxes[...] occluded_gaps_*
                                                   (NaN / 0 when no detections were given)
  phone_IDP owner_phone_recall phone_time_to_correct_mean_s / _median_s phone_* counts
                                                                     (only with phones + owners)
  joins_KIND joins_KIND_wrong joins_KIND_unknown (KIND reid ghost phone motion), joins_phone_all
  joins_phone_all_wrong          (only with the tracker's joins.json: `trackfuse.metrics.joins`)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from trackfuse.io.joins import read_joins
from trackfuse.metrics.hota import HotaResult, combine_hota, hota
from trackfuse.metrics.identity import IdentityCounts, phone_identity
from trackfuse.metrics.joins import JoinCounts, score_joins
from trackfuse.metrics.mot import ClearCounts, clear_identity, combine_clear
from trackfuse.metrics.occlusion import OcclusionCounts, occlusion_recovery, undetected_mask
from trackfuse.metrics.preprocess import prepare_sequence
from trackfuse.types import Join

__all__ = ["SequenceEvaluation", "combine", "evaluate_folder", "evaluate_sequence"]


@dataclass(frozen=True)
class SequenceEvaluation:
    """Counts of one sequence (or of several combined)."""

    name: str
    hota: HotaResult
    clear: ClearCounts
    occlusion: OcclusionCounts | None = None
    identity: IdentityCounts | None = None
    removed_tracker_boxes: int = 0
    joins: JoinCounts | None = None

    def metrics(self) -> dict[str, float | int]:
        """The flat dict of figures (see the module docstring for the keys)."""
        c = self.clear
        out: dict[str, float | int] = dict(self.hota.summary())
        out.update(c.ratios())
        out.update(
            {
                "IDSW": c.switches,
                "FP": c.fp,
                "FN": c.fn,
                "MT": c.mt,
                "PT": c.pt,
                "ML": c.ml,
                "Frag": c.frag,
                "GT_Dets": c.gt,
                "Dets": c.predictions,
                "GT_IDs": c.gt_ids,
                "CLR_TP": c.matches,
                "IDTP": c.idtp,
                "IDFP": c.idfp,
                "IDFN": c.idfn,
                "removed_distractor_matches": self.removed_tracker_boxes,
            }
        )
        # occlusion keys are always present: NaN ratios and 0 counts without detections
        out.update((self.occlusion or OcclusionCounts()).summary())
        if self.identity is not None:
            out.update(self.identity.summary())
        if self.joins is not None:
            out.update(self.joins.summary())
        return out


def evaluate_sequence(
    gt_frames: ArrayLike,
    gt_ids: ArrayLike,
    gt_tlwh: ArrayLike,
    tr_frames: ArrayLike,
    tr_ids: ArrayLike,
    tr_tlwh: ArrayLike,
    *,
    num_frames: int,
    frame_rate: float,
    name: str = "",
    gt_consider: ArrayLike | None = None,
    gt_classes: ArrayLike | None = None,
    det_frames: ArrayLike | None = None,
    det_tlwh: ArrayLike | None = None,
    phone_rows: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    owners: dict[str, int] | None = None,
    benchmark: str = "auto",
    occluded_iou_threshold: float = 0.5,
    long_gap_s: float = 1.0,
    gt_source: str = "ground truth",
    tr_source: str = "tracks",
    joins: Iterable[Join] | None = None,
) -> SequenceEvaluation:
    """Evaluate one sequence from arrays (boxes tlwh pixels, frames 1-based).

    Args:
        det_frames, det_tlwh: the detections the tracker was given; enable the occlusion
            metrics (gt boxes without a detection at IoU 0.5).
        phone_rows: (frames, track_ids, phone_ids) per track-frame, with `owners`
            (phone id -> gt id), enable the phone-identity metrics; only the rows that are
            evaluated tracker boxes (present in the tracker arrays, kept by the
            preprocessing) count.
        benchmark: MOTChallenge preprocessing ("auto", "MOT15", "MOT16+", "MOT20").
        occluded_iou_threshold: IoU at which a track box recovers an undetected gt box.
        long_gap_s: gaps of at least this many seconds are "long".
        joins: the tracker's joins (`trackfuse.metrics.joins`), scored against the matching.
    """
    seq = prepare_sequence(
        gt_frames,
        gt_ids,
        gt_tlwh,
        tr_frames,
        tr_ids,
        tr_tlwh,
        num_frames=num_frames,
        gt_consider=gt_consider,
        gt_classes=gt_classes,
        frame_rate=frame_rate,
        name=name,
        benchmark=benchmark,
        gt_source=gt_source,
        tr_source=tr_source,
    )
    h = hota(seq)
    counts, matches = clear_identity(seq)
    occ = None
    if det_frames is not None and det_tlwh is not None:
        und = undetected_mask(seq, det_frames, det_tlwh)
        occ = occlusion_recovery(
            seq, und, iou_threshold=occluded_iou_threshold, long_gap_s=long_gap_s
        )
    ident = None
    if phone_rows is not None and owners:
        f, t, p = (np.asarray(a).reshape(-1) for a in phone_rows)
        # only the evaluated track boxes count (tracks.txt rows kept by the preprocessing; an
        # out-of-view box of tracks.csv cannot be checked against the ground truth)
        tf_kept = np.concatenate([np.full(len(ids), k + 1) for k, ids in enumerate(seq.tr_ids)])
        ti_kept = np.concatenate(seq.tr_ids)
        span = int(max(np.max(t, initial=0), np.max(ti_kept, initial=0))) + 1
        kept = np.isin(f.astype(np.int64) * span + t.astype(np.int64), tf_kept * span + ti_kept)
        f, t, p = f[kept], t[kept], p[kept]
        gf = np.concatenate([np.full(len(ids), k + 1) for k, ids in enumerate(seq.gt_ids)])
        gi = np.concatenate(seq.gt_ids)
        ident = phone_identity(
            f,
            t,
            p,
            matches,
            owners,
            frame_rate=frame_rate,
            owner_gt_frames=gf,
            owner_gt_ids=gi,
        )
    return SequenceEvaluation(
        name=name,
        hota=h,
        clear=counts,
        occlusion=occ,
        identity=ident,
        removed_tracker_boxes=seq.removed_tracker_boxes,
        joins=None if joins is None else score_joins(joins, matches, frame_rate),
    )


_C = TypeVar("_C", OcclusionCounts, IdentityCounts, JoinCounts)


def _total(counts: list[_C | None], zero: _C) -> _C | None:
    """The sum of the counts that are there (None when none is)."""
    have = [c for c in counts if c is not None]
    if not have:
        return None
    out = zero
    for c in have:
        out = out + c
    return out


def combine(parts: list[SequenceEvaluation], name: str = "COMBINED") -> SequenceEvaluation:
    """Combine sequences: HOTA as TrackEval, counts summed; occlusion, identity and joins over
    the sequences that have them (None when none has)."""
    occ_sum = _total([p.occlusion for p in parts], OcclusionCounts())
    ident_sum = _total([p.identity for p in parts], IdentityCounts())
    join_sum = _total([p.joins for p in parts], JoinCounts())
    return SequenceEvaluation(
        name=name,
        hota=combine_hota([p.hota for p in parts]),
        clear=combine_clear([p.clear for p in parts]),
        occlusion=occ_sum,
        identity=ident_sum,
        removed_tracker_boxes=sum(p.removed_tracker_boxes for p in parts),
        joins=join_sum,
    )


def evaluate_folder(
    seq_dir: str | Path,
    tracks: str | Path,
    *,
    det: str | Path | None = None,
    benchmark: str = "auto",
    occluded_iou_threshold: float = 0.5,
    long_gap_s: float = 1.0,
    all_owners: bool = False,
) -> SequenceEvaluation:
    """Evaluate `tracks` (a tracks.txt, or a folder holding tracks.txt and optionally
    tracks.csv) against the sequence folder `seq_dir` (seqinfo.ini, gt/gt.txt required;
    det/det.txt, or the det.txt file `det`, enables the occlusion metrics; phones/owners.csv
    plus phone ids in tracks.csv enable the identity metrics; joins.json beside tracks.txt
    the join precision, `trackfuse.metrics.joins`). `all_owners`: the identity metrics
    even when no track carries a phone (a phones-on run that abstained on the whole
    sequence: its owners' frames count as uncovered in `combine`'s pooled coverage, instead
    of the sequence being left out); by default such a tracks.csv (a camera-only run) has
    none.

    Raises:
        FileNotFoundError: no gt/gt.txt or no tracks.txt.
        ValueError: bad rows, naming the file and line.
    """
    from trackfuse.io.datasets import Sequence, read_mot_file, read_tracks_csv

    seq = Sequence.open(seq_dir)
    if seq.gt is None:
        raise FileNotFoundError(f"{Path(seq_dir) / 'gt' / 'gt.txt'}: ground truth not found")
    tp = Path(tracks)
    txt = tp / "tracks.txt" if tp.is_dir() else tp
    if not txt.is_file():
        raise FileNotFoundError(f"{txt}: tracker output not found")
    frames, ids, tlwh, _ = read_mot_file(txt)
    phone_rows = None
    csv = txt.with_name("tracks.csv")
    if seq.owners and csv.is_file():
        tracks_list = read_tracks_csv(csv)
        if tracks_list and (all_owners or any(t.phone_id for t in tracks_list)):
            phone_rows = (
                np.concatenate([t.frames for t in tracks_list]),
                np.concatenate([np.full(len(t), t.id) for t in tracks_list]),
                np.concatenate([t.phone_rows() for t in tracks_list]),
            )
    gt = seq.gt
    if det is not None:
        from trackfuse.io.datasets import read_det

        det_path = Path(det)
        if det_path.is_dir():
            det_path = det_path / "det" / "det.txt"
        if not det_path.is_file():
            raise FileNotFoundError(f"{det_path}: detections not found")
        det = read_det(det_path)
    else:
        det = seq.det
    return evaluate_sequence(
        gt.frames,
        gt.ids,
        gt.tlwh,
        frames,
        ids,
        tlwh,
        num_frames=seq.info.seq_length,
        frame_rate=seq.info.frame_rate,
        name=seq.info.name,
        gt_consider=gt.consider.astype(np.int64),
        gt_classes=gt.classes,
        det_frames=None if det is None else det.frames,
        det_tlwh=None if det is None else det.tlwh,
        phone_rows=phone_rows,
        owners=seq.owners,
        benchmark=benchmark,
        occluded_iou_threshold=occluded_iou_threshold,
        long_gap_s=long_gap_s,
        gt_source=str(Path(seq_dir) / "gt" / "gt.txt"),
        tr_source=str(txt),
        joins=read_joins(jf)
        if txt.name == "tracks.txt" and (jf := txt.with_name("joins.json")).is_file()
        else None,
    )


def to_json_value(v: float | int) -> float | int | None:
    """NaN -> None (JSON null); numpy scalars -> Python numbers."""
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return None if math.isnan(f) else f

"""HOTA (Luiten et al., IJCV 2020), computed as TrackEval's `metrics/hota.py` computes it.

For each localisation threshold alpha in 0.05, 0.10, ..., 0.95:
  1. Global alignment: for every gt id i and tracker id j,
     A(i, j) = S(i, j) / (n_i + n_j - S(i, j)), where S sums over frames the
     similarity-normalised IoU  iou / (row sum + column sum - iou) of the frame's IoU matrix,
     and n_i, n_j are the numbers of boxes of the ids.
  2. Per frame, Hungarian matching maximising A(i, j) * IoU; a matched pair counts as a true
     positive at alpha when IoU >= alpha (TP), the rest of the gt boxes are FN, of the tracker
     boxes FP. LocA sums the IoU of the TPs.
  3. AssA = sum over TP pairs (i, j) of TPA / (TPA + FNA + FPA) / TP, with
     TPA = matches of (i, j), FNA = n_i - TPA, FPA = n_j - TPA (AssRe, AssPr alike).
  4. DetA = TP / (TP + FN + FP), HOTA = sqrt(DetA * AssA). Reported values are means over
     the 19 alphas; HOTA(0) and LocA(0) are the alpha = 0.05 values.
Sequences combine (`combine_hota`) by summing TP/FN/FP and weighting AssA/AssRe/AssPr/LocA by
TP, as TrackEval's `combine_sequences`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from trackfuse.metrics.preprocess import EvalSequence

__all__ = ["ALPHAS", "HotaResult", "combine_hota", "hota"]

ALPHAS: NDArray[np.float64] = np.arange(0.05, 0.99, 0.05)  # 19 thresholds, as TrackEval
_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class HotaResult:
    """Per-alpha HOTA statistics, each (19,) over `ALPHAS`; fractions in [0, 1]."""

    tp: NDArray[np.float64]
    fn: NDArray[np.float64]
    fp: NDArray[np.float64]
    ass_a: NDArray[np.float64]
    ass_re: NDArray[np.float64]
    ass_pr: NDArray[np.float64]
    loc_a: NDArray[np.float64]

    @property
    def det_re(self) -> NDArray[np.float64]:
        return self.tp / np.maximum(1.0, self.tp + self.fn)

    @property
    def det_pr(self) -> NDArray[np.float64]:
        return self.tp / np.maximum(1.0, self.tp + self.fp)

    @property
    def det_a(self) -> NDArray[np.float64]:
        return self.tp / np.maximum(1.0, self.tp + self.fn + self.fp)

    @property
    def hota_alpha(self) -> NDArray[np.float64]:
        """HOTA per alpha (19,)."""
        return np.sqrt(self.det_a * self.ass_a)

    def summary(self) -> dict[str, float]:
        """Alpha-averaged figures: HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA, HOTA(0),
        LocA(0), as fractions."""
        return {
            "HOTA": float(self.hota_alpha.mean()),
            "DetA": float(self.det_a.mean()),
            "AssA": float(self.ass_a.mean()),
            "DetRe": float(self.det_re.mean()),
            "DetPr": float(self.det_pr.mean()),
            "AssRe": float(self.ass_re.mean()),
            "AssPr": float(self.ass_pr.mean()),
            "LocA": float(self.loc_a.mean()),
            "HOTA(0)": float(self.hota_alpha[0]),
            "LocA(0)": float(self.loc_a[0]),
        }


def _empty_result(num_gt: int, num_tr: int) -> HotaResult:
    n = len(ALPHAS)
    z = np.zeros(n)
    return HotaResult(
        tp=z.copy(),
        fn=np.full(n, float(num_gt)),
        fp=np.full(n, float(num_tr)),
        ass_a=z.copy(),
        ass_re=z.copy(),
        ass_pr=z.copy(),
        loc_a=np.ones(n),
    )


def hota(seq: EvalSequence) -> HotaResult:
    """HOTA statistics of one prepared sequence (see the module docstring for the algorithm).

    Runs one pass over the frames for the global alignment and one for the matching; the 19
    thresholds are evaluated together on the matched pairs.
    """
    num_gt, num_tr = seq.num_gt_dets, seq.num_tracker_dets
    if num_gt == 0 or num_tr == 0:
        return _empty_result(num_gt, num_tr)
    gt_uni, tr_uni = seq.unique_gt_ids, seq.unique_tracker_ids
    n_g, n_t = len(gt_uni), len(tr_uni)
    gidx = [np.searchsorted(gt_uni, ids) for ids in seq.gt_ids]
    tidx = [np.searchsorted(tr_uni, ids) for ids in seq.tr_ids]

    # 1. global alignment score between ids
    potential = np.zeros((n_g, n_t))
    gt_count = np.zeros(n_g)
    tr_count = np.zeros(n_t)
    for g, tr, sim in zip(gidx, tidx, seq.similarity):
        gt_count[g] += 1
        tr_count[tr] += 1
        if sim.size == 0:
            continue
        denom = sim.sum(0)[None, :] + sim.sum(1)[:, None] - sim
        sim_iou = np.zeros_like(sim)
        ok = denom > _EPS
        sim_iou[ok] = sim[ok] / denom[ok]
        potential[g[:, None], tr[None, :]] += sim_iou
    global_score = potential / (gt_count[:, None] + tr_count[None, :] - potential)

    # 2. per-frame matching; keep every matched pair with its IoU
    n_alpha = len(ALPHAS)
    fn = np.zeros(n_alpha)
    fp = np.zeros(n_alpha)
    pair_g, pair_t, pair_sim = [], [], []
    for g, tr, sim in zip(gidx, tidx, seq.similarity):
        if len(g) == 0 or len(tr) == 0:
            fn += len(g)
            fp += len(tr)
            continue
        score = global_score[g[:, None], tr[None, :]] * sim
        rows, cols = linear_sum_assignment(-score)
        s = sim[rows, cols]
        # TP at alpha: s >= alpha - eps; counts of unmatched added below per alpha
        matched = (s[None, :] >= ALPHAS[:, None] - _EPS).sum(axis=1)
        fn += len(g) - matched
        fp += len(tr) - matched
        pair_g.append(g[rows])
        pair_t.append(tr[cols])
        pair_sim.append(s)
    pg = np.concatenate(pair_g) if pair_g else np.zeros(0, dtype=np.int64)
    pt = np.concatenate(pair_t) if pair_t else np.zeros(0, dtype=np.int64)
    ps = np.concatenate(pair_sim) if pair_sim else np.zeros(0)
    is_tp = ps[None, :] >= ALPHAS[:, None] - _EPS  # (A, P)
    tp = is_tp.sum(axis=1).astype(np.float64)
    loc_sum = (is_tp * ps[None, :]).sum(axis=1)

    # 3. association: matches per (gt id, tracker id) pair at each alpha
    code = pg * n_t + pt
    uniq, inv = np.unique(code, return_inverse=True)
    counts = np.stack([np.bincount(inv, weights=m, minlength=len(uniq)) for m in is_tp])  # (A, U)
    ug, ut = uniq // n_t, uniq % n_t
    union = gt_count[ug][None, :] + tr_count[ut][None, :] - counts
    ass_a = (counts * counts / np.maximum(1.0, union)).sum(1) / np.maximum(1.0, tp)
    ass_re = (counts * counts / np.maximum(1.0, gt_count[ug][None, :])).sum(1) / np.maximum(1.0, tp)
    ass_pr = (counts * counts / np.maximum(1.0, tr_count[ut][None, :])).sum(1) / np.maximum(1.0, tp)
    loc_a = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, tp)
    return HotaResult(tp=tp, fn=fn, fp=fp, ass_a=ass_a, ass_re=ass_re, ass_pr=ass_pr, loc_a=loc_a)


def combine_hota(results: list[HotaResult]) -> HotaResult:
    """Combine sequences as TrackEval: sum TP/FN/FP, TP-weighted AssA/AssRe/AssPr and LocA."""
    if not results:
        return _empty_result(0, 0)
    tp = np.sum([r.tp for r in results], axis=0)
    fn = np.sum([r.fn for r in results], axis=0)
    fp = np.sum([r.fp for r in results], axis=0)

    def weighted(attr: str) -> NDArray[np.float64]:
        num = np.sum([getattr(r, attr) * r.tp for r in results], axis=0)
        return num / np.maximum(1.0, tp)

    loc_num = np.sum([r.loc_a * r.tp for r in results], axis=0)
    loc_a = np.maximum(1e-10, loc_num) / np.maximum(1e-10, tp)
    return HotaResult(
        tp=tp,
        fn=fn,
        fp=fp,
        ass_a=weighted("ass_a"),
        ass_re=weighted("ass_re"),
        ass_pr=weighted("ass_pr"),
        loc_a=loc_a,
    )

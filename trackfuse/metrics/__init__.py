"""Evaluation: MOTChallenge preprocessing, HOTA (as TrackEval), CLEAR/identity (motmetrics),
occlusion recovery, the LTrajDiff trajectory metrics and the phone-identity metrics.

`evaluate_sequence` / `combine` tie them together into the flat dict that
`trackfuse evaluate` prints and writes (keys in `trackfuse.metrics.evaluate`).
"""

from trackfuse.metrics.evaluate import SequenceEvaluation, combine, evaluate_sequence
from trackfuse.metrics.hota import ALPHAS, HotaResult, combine_hota, hota
from trackfuse.metrics.identity import IdentityCounts, phone_identity
from trackfuse.metrics.mot import ClearCounts, MatchTable, clear_identity, combine_clear
from trackfuse.metrics.occlusion import OcclusionCounts, occlusion_recovery, undetected_mask
from trackfuse.metrics.preprocess import EvalSequence, prepare_sequence
from trackfuse.metrics.trajectory import iou_d, iou_d_per_frame, mse_t, mse_t_per_frame

__all__ = [
    "ALPHAS",
    "ClearCounts",
    "EvalSequence",
    "HotaResult",
    "IdentityCounts",
    "MatchTable",
    "OcclusionCounts",
    "SequenceEvaluation",
    "clear_identity",
    "combine",
    "combine_clear",
    "combine_hota",
    "evaluate_sequence",
    "hota",
    "iou_d",
    "iou_d_per_frame",
    "mse_t",
    "mse_t_per_frame",
    "occlusion_recovery",
    "phone_identity",
    "prepare_sequence",
    "undetected_mask",
]

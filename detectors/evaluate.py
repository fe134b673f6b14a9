"""Per-frame detection and depth accuracy of a detector on a sequence with ground truth.

Used to document the detectors on simulated scenes (docs/INTERFACES.md, trackfuse.detectors)
and runnable on any sequence folder:

    python -m trackfuse.detectors.evaluate SEQ [--detector mog2] [--depth ground] [--frames N]

Matching: per frame, detections and evaluated ground-truth boxes (`GroundTruth.evaluated`)
are paired one-to-one by the assignment solver on IoU, pairs below `iou_threshold` (0.5, the
MOTChallenge/PASCAL criterion) dropped. Recall counts ground-truth boxes with visibility >=
`min_visibility` (a fully hidden person cannot be detected); precision counts a detection as
correct when it matches any evaluated ground-truth box.

Depth: each estimator is run on (a) the ground-truth boxes themselves (the estimator's own
error) and (b) the matched detections (what the tracker gets), against gt/depth.txt.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.association.assignment import linear_assignment
from trackfuse.detectors.base import Detector
from trackfuse.detectors.depth import DepthEstimator
from trackfuse.io.datasets import Sequence

__all__ = ["DepthErrors", "DetectionScores", "depth_errors", "evaluate_detector", "main"]


@dataclass(frozen=True)
class DetectionScores:
    """Detection accuracy at one IoU threshold over a run of frames."""

    frames: int
    gt_boxes: int  # evaluated gt boxes with visibility >= min_visibility
    detections: int
    recall: float  # matched visible gt / visible gt
    precision: float  # matched detections / detections
    mean_iou: float  # over matched pairs
    seconds_per_frame: float


@dataclass(frozen=True)
class DepthErrors:
    """Depth error statistics over boxes that have a ground-truth depth and an estimate."""

    n: int  # boxes with both
    coverage: float  # fraction of boxes with gt depth that got an estimate
    median_abs_m: float
    median_rel: float  # |est - gt| / gt
    p90_rel: float
    median_signed_rel: float  # bias: (est - gt) / gt


def depth_errors(estimate: NDArray, truth: NDArray) -> DepthErrors:
    """Statistics of `estimate` (N,) against `truth` (N,) metres (NaN entries ignored)."""
    est = np.asarray(estimate, dtype=np.float64).reshape(-1)
    gt = np.asarray(truth, dtype=np.float64).reshape(-1)
    has_gt = np.isfinite(gt)
    both = has_gt & np.isfinite(est)
    n = int(both.sum())
    if n == 0:
        return DepthErrors(0, 0.0, float("nan"), float("nan"), float("nan"), float("nan"))
    err = est[both] - gt[both]
    rel = err / gt[both]
    return DepthErrors(
        n=n,
        coverage=n / int(has_gt.sum()),
        median_abs_m=float(np.median(np.abs(err))),
        median_rel=float(np.median(np.abs(rel))),
        p90_rel=float(np.quantile(np.abs(rel), 0.9)),
        median_signed_rel=float(np.median(rel)),
    )


def evaluate_detector(
    sequence: Sequence,
    detector: Detector,
    *,
    estimators: dict[str, DepthEstimator] | None = None,
    frames: int | None = None,
    iou_threshold: float = 0.5,
    min_visibility: float = 0.5,
) -> dict[str, object]:
    """Run `detector` on the first `frames` frames (all by default) of `sequence`.

    Returns {"detection": DetectionScores as dict, "depth": {name: {"gt_boxes": DepthErrors,
    "detections": DepthErrors}}} (depth only where the sequence has gt/depth.txt).
    Frames are read with `Sequence.read_frame`; a detector that ignores frames (file) is
    still given them. Raises ValueError when the sequence has no ground truth.
    """
    if sequence.gt is None:
        raise ValueError(f"{sequence.path}: no gt/gt.txt to evaluate against")
    n_frames = sequence.num_frames if frames is None else min(frames, sequence.num_frames)
    gt_all = sequence.gt.subset(sequence.gt.evaluated)
    estimators = estimators or {}
    tp = n_gt = n_det = 0
    ious: list[float] = []
    per_est: dict[str, dict[str, list[NDArray]]] = {
        k: {"gt_est": [], "gt_true": [], "det_est": [], "det_true": []} for k in estimators
    }
    seconds = 0.0
    for k in range(1, n_frames + 1):
        frame = sequence.read_frame(k) if sequence.has_frames else None
        t0 = time.perf_counter()
        dets = detector.detect(frame, k)
        seconds += time.perf_counter() - t0
        gt = gt_all.frame(k)
        gt_xyxy = bx.tlwh_to_xyxy(gt.tlwh)
        vis = np.where(np.isfinite(gt.visibility), gt.visibility, 1.0)
        visible = vis >= min_visibility
        iou = bx.iou_matrix(gt_xyxy, dets.boxes)
        matches, _, _ = linear_assignment(1.0 - iou, 1.0 - iou_threshold)
        gi, di = matches[:, 0], matches[:, 1]
        tp += int(visible[gi].sum())
        n_gt += int(visible.sum())
        n_det += len(dets)
        ious.extend(iou[gi, di].tolist())
        if sequence.gt_depth is None or not estimators:
            continue
        true_gt = sequence.gt_depth.lookup(np.full(len(gt), k), gt.ids)
        for name, est in estimators.items():
            acc = per_est[name]
            acc["gt_est"].append(est.estimate(gt_xyxy[visible], k))
            acc["gt_true"].append(true_gt[visible])
            acc["det_est"].append(est.estimate(dets.boxes[di], k))
            acc["det_true"].append(true_gt[gi])
    tp_det = len(ious)  # matched detections (visible or not)
    scores = DetectionScores(
        frames=n_frames,
        gt_boxes=n_gt,
        detections=n_det,
        recall=tp / n_gt if n_gt else float("nan"),
        precision=tp_det / n_det if n_det else float("nan"),
        mean_iou=float(np.mean(ious)) if ious else float("nan"),
        seconds_per_frame=seconds / max(n_frames, 1),
    )
    depth: dict[str, dict[str, dict[str, float]]] = {}
    for name, acc in per_est.items():
        cat = {key: np.concatenate(v) if v else np.zeros(0) for key, v in acc.items()}
        depth[name] = {
            "gt_boxes": asdict(depth_errors(cat["gt_est"], cat["gt_true"])),
            "detections": asdict(depth_errors(cat["det_est"], cat["det_true"])),
        }
    return {"detection": asdict(scores), "depth": depth}


def main(argv: list[str] | None = None) -> int:
    """Command line: print the evaluation of one detector on sequence folders as JSON."""
    from trackfuse.detectors.depth import GroundPlaneDepth, HeightPriorDepth
    from trackfuse.detectors.factory import make_detector

    parser = argparse.ArgumentParser(prog="python -m trackfuse.detectors.evaluate")
    parser.add_argument("sequences", nargs="+", help="sequence folders with gt/gt.txt")
    parser.add_argument("--detector", default="mog2", help="file | mog2 | hog | onnx:PATH")
    parser.add_argument("--frames", type=int, default=None, help="first N frames only")
    args = parser.parse_args(argv)
    report = {}
    for path in args.sequences:
        seq = Sequence.open(path)
        estimators: dict[str, DepthEstimator] = {}
        if seq.camera is not None:
            estimators["height_prior"] = HeightPriorDepth(seq.camera)
            estimators["height_prior_no_pitch"] = HeightPriorDepth(seq.camera, use_pitch=False)
            if seq.camera.height_m is not None:
                estimators["ground_plane"] = GroundPlaneDepth(
                    seq.camera, image_height=seq.image_size[1]
                )
        detector = make_detector(args.detector, seq)
        report[seq.name] = evaluate_detector(
            seq, detector, estimators=estimators, frames=args.frames
        )
    json.dump(report, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

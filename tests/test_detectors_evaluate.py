"""evaluate_detector on a hand-built sequence whose recall, precision and depth errors are known,
and (slow) the detectors and depth estimators on the simulator's campus scene."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trackfuse.detectors import FileDetector, HeightPriorDepth
from trackfuse.detectors.evaluate import depth_errors, evaluate_detector, main
from trackfuse.geometry import CameraModel
from trackfuse.io.datasets import (
    DepthTable,
    GroundTruth,
    SeqInfo,
    Sequence,
    write_gt,
    write_gt_depth,
    write_seqinfo,
)


def _seq(tmp_path: Path) -> Path:
    root = tmp_path / "S"
    (root / "gt").mkdir(parents=True)
    (root / "det").mkdir()
    write_seqinfo(root / "seqinfo.ini", SeqInfo("S", 10.0, 2, 640, 480))
    # Frame 1: gt 1 and 2 visible, gt 3 hidden (visibility 0.1). Frame 2: gt 1 only.
    gt = GroundTruth(
        frames=[1, 1, 1, 2],
        ids=[1, 2, 3, 1],
        tlwh=[[10, 10, 20, 40], [100, 10, 20, 40], [200, 10, 20, 40], [12, 10, 20, 40]],
        consider=[1, 1, 1, 1],
        classes=[1, 1, 1, 1],
        visibility=[1.0, 1.0, 0.1, 1.0],
    )
    write_gt(root / "gt" / "gt.txt", gt)
    write_gt_depth(
        root / "gt" / "depth.txt", DepthTable([1, 1, 1, 2], [1, 2, 3, 1], [10, 20, 5, 8])
    )
    (root / "det" / "det.txt").write_text(
        "1,-1,10,10,20,40,0.9,-1,-1,-1\n"  # gt 1: IoU 1
        "1,-1,300,300,20,40,0.8,-1,-1,-1\n"  # nothing there: false positive
        "1,-1,200,10,20,40,0.7,-1,-1,-1\n"  # the hidden gt 3: correct, not in recall
        "2,-1,40,10,20,40,0.9,-1,-1,-1\n"  # gt 1 moved to 12: IoU 0 -> miss and FP
    )
    return root


def test_scores_and_depth_errors(tmp_path: Path):
    seq = Sequence.open(_seq(tmp_path))
    fy = 10.0 * 40.0 / 1.7  # the height prior reads every 40 px box as 10 m
    est = {"prior": HeightPriorDepth(CameraModel(fy, fy, 320.0, 240.0), body_radius_m=0.0)}
    report = evaluate_detector(seq, FileDetector.from_sequence(seq), estimators=est)
    d = report["detection"]
    assert d["gt_boxes"] == 3  # two visible in frame 1, one in frame 2
    assert d["detections"] == 4
    assert d["recall"] == pytest.approx(1 / 3)
    assert d["precision"] == pytest.approx(2 / 4)
    assert d["mean_iou"] == pytest.approx(1.0)
    prior = report["depth"]["prior"]
    # Estimate 10 m for every 40 px box; gt boxes (visible): truths 10, 20, 8.
    g = prior["gt_boxes"]
    assert g["n"] == 3
    assert g["median_abs_m"] == pytest.approx(2.0)
    assert g["median_rel"] == pytest.approx(0.25)
    # Matched detections: gt 1 (10 m) and gt 3 (5 m).
    m = prior["detections"]
    assert m["n"] == 2
    assert m["median_abs_m"] == pytest.approx(2.5)


def test_depth_errors_edge_cases():
    e = depth_errors([np.nan, 2.0, 3.0], [1.0, 2.0, np.nan])
    assert e.n == 1 and e.coverage == 0.5 and e.median_abs_m == 0.0
    assert depth_errors([], []).n == 0


def test_command_line(tmp_path: Path, capsys):
    assert main([str(_seq(tmp_path)), "--detector", "file"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["S"]["detection"]["recall"] == pytest.approx(1 / 3)


def test_no_ground_truth(tmp_path: Path):
    root = tmp_path / "N"
    root.mkdir()
    write_seqinfo(root / "seqinfo.ini", SeqInfo("N", 10.0, 2, 640, 480))
    seq = Sequence.open(root)
    with pytest.raises(ValueError, match="gt"):
        evaluate_detector(seq, FileDetector.from_path(_seq(tmp_path)))

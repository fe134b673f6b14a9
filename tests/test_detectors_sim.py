"""The detectors and depth estimators on the simulator's campus scenes (trackfuse.sim).

Recall and precision at IoU 0.5 (one-to-one matching) against the simulator's ground truth;
recall over people at least half visible, precision against every in-view person.
"""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.association.assignment import linear_assignment
from trackfuse.boxes import iou_matrix, tlwh_to_xyxy
from trackfuse.detectors import GroundPlaneDepth, HeightPriorDepth, MOG2Detector
from trackfuse.detectors.evaluate import depth_errors
from trackfuse.geometry import CameraModel

sim = pytest.importorskip("trackfuse.sim")


def _run(seed: int, frames: int, **kw):
    """MOG2 over a rendered campus scene -> recall, precision, (matched est, gt depth)."""
    scene = sim.simulate_scene("campus", seed, frames=frames)
    renderer, gt = scene.renderer(), scene.gt
    cam = scene.world.camera
    camera = CameraModel(
        cam.fx, cam.fy, cam.cx, cam.cy, float(cam.position[0, 2]), float(np.degrees(cam.pitch[0]))
    )
    ground = GroundPlaneDepth(camera, image_height=cam.height)
    det = MOG2Detector(**kw)
    tp = n_gt = n_det = n_ok = 0
    est, true = [], []
    for k in range(frames):
        out = det.detect(renderer.frame(k), k + 1)
        if k < det.config.warmup_frames:
            assert len(out) == 0
            continue
        in_view = gt.in_view[k]
        boxes = tlwh_to_xyxy(gt.tlwh[k][in_view])
        visible = gt.visibility[k][in_view] >= 0.5
        iou = iou_matrix(boxes, out.boxes)
        m, _, _ = linear_assignment(1.0 - iou, 0.5)
        tp += int(visible[m[:, 0]].sum())
        n_gt += int(visible.sum())
        n_ok += len(m)
        n_det += len(out)
        est.append(ground.estimate(out.boxes[m[:, 1]], k + 1))
        true.append(gt.depth[k][in_view][m[:, 0]])
    return tp / n_gt, n_ok / n_det, np.concatenate(est), np.concatenate(true)


def test_mog2_finds_the_people_in_a_campus_scene():
    # Measured: recall 0.73, precision 0.97 (seed 0, 100 frames, 75 after the warm-up).
    recall, precision, est, true = _run(0, 100, process_scale=0.5)
    assert recall >= 0.65
    assert precision >= 0.85
    # Ground-plane depth of the detections: within a few per cent of the simulator's.
    errors = depth_errors(est, true)
    assert errors.coverage > 0.95
    assert errors.median_rel < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7, 8, 9])
def test_mog2_on_longer_campus_scenes(seed):
    # Seeds not used during development: people walking in overlapping pairs make
    # one box, so recall and precision vary more from scene to scene.
    recall, precision, est, true = _run(seed, 300, process_scale=0.5)
    assert recall >= 0.6
    assert precision >= 0.65
    assert depth_errors(est, true).median_rel < 0.03


def test_height_prior_on_the_simulators_boxes():
    # The simulator's own boxes (vertical cylinders, heights 1.5-1.9 m): the prior's error is
    # the spread of people's heights around 1.7 m.
    scene = sim.simulate_scene("campus", 1, frames=50, render=False)
    cam = scene.world.camera
    camera = CameraModel(cam.fx, cam.fy, cam.cx, cam.cy, pitch_deg=float(np.degrees(cam.pitch[0])))
    ok = scene.gt.in_view & (scene.gt.visibility >= 0.5)
    boxes = tlwh_to_xyxy(scene.gt.tlwh[ok])
    errors = depth_errors(HeightPriorDepth(camera).estimate(boxes, 1), scene.gt.depth[ok])
    assert errors.median_rel < 0.12
    heights = scene.world.people.height
    assert errors.p90_rel <= np.abs(heights / 1.7 - 1).max() + 0.03

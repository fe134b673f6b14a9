"""Simulator geometry: camera projection, ground-truth boxes, ray-cast visibility, detector model.

Scenes are built by hand: a camera 1.6 m high looking along +y (no pitch), people standing
still, walls placed so the expected visibility is known.
"""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.sim.detections import DetectorConfig, detection_probability, simulate_detections
from trackfuse.sim.visibility import ground_truth_frames
from trackfuse.sim.world import World, static_world

N_FRAMES = 300


def make_world(
    people_xy, walls=(), n_frames: int = N_FRAMES, heights=None, pitch_deg: float = 0.0
) -> World:
    """A static world. people_xy: (N, 2); walls: tuples (cx, cy, length, thickness, height)."""
    return static_world(people_xy, walls=np.asarray(walls, float).reshape(-1, 5), heights=heights,
                        pitch_deg=pitch_deg, n_frames=n_frames)  # fmt: skip


def test_projection_round_trip_and_axis():
    w = make_world([[0.0, 10.0]], pitch_deg=15.0)
    cam = w.camera
    uv, z = cam.project(np.array([[[0.0, 10.0, 1.6 - 10.0 * np.tan(np.radians(15.0))]]]), [0])
    # On the optical axis: the principal point, at depth = distance along the axis.
    np.testing.assert_allclose(uv[0, 0], [640.0, 360.0], atol=1e-9)
    np.testing.assert_allclose(z[0, 0], 10.0 / np.cos(np.radians(15.0)), rtol=1e-12)
    # Ground points lift back onto the ground plane.
    pts = np.array([[[-3.0, 8.0, 0.0], [2.5, 14.0, 0.0]]])
    uv, _ = cam.project(pts, [0])
    np.testing.assert_allclose(cam.ground_points(uv[0], 0), pts[0, :, :2], atol=1e-9)
    # Behind the camera: NaN pixels.
    uv, z = cam.project(np.array([[[0.0, -5.0, 1.0]]]), [0])
    assert np.isnan(uv).all() and z[0, 0] < 0


def test_unoccluded_person_box_depth_and_visibility():
    w = make_world([[0.0, 10.0]])
    gt = ground_truth_frames(w)
    x, y, bw, bh = gt.tlwh[0, 0]
    # Height of a 1.7 m person at 10 m with fx 800: about 136 px (the near rim is at 9.75 m).
    assert 130 < bh < 145
    assert 38 < bw < 43  # 0.5 m wide
    assert abs((x + bw / 2) - 640.0) < 1e-6
    assert gt.depth[0, 0] == pytest.approx(10.0)
    assert gt.visibility[0, 0] == 1.0 and gt.in_view[0, 0]


def test_person_fully_behind_wall_has_visibility_zero_and_no_detection():
    # Wall 4 m wide, 3 m high, 4 m in front of the person: hides every ray to the person.
    w = make_world([[0.0, 10.0]], walls=[(0.0, 6.0, 4.0, 0.3, 3.0)])
    gt = ground_truth_frames(w)
    assert gt.in_view.all()  # in the image, but hidden
    assert (gt.visibility == 0).all()
    det = simulate_detections(
        gt, w.camera, np.random.default_rng(0), DetectorConfig(fp_per_frame=0.0)
    )
    assert len(det.frames) == 0  # never detected in 300 frames
    assert gt.los_blocked.all()  # the wall also blocks the Wi-Fi line of sight


def test_person_half_behind_wall_has_visibility_about_half():
    # The wall's right edge lies on the camera ray through the person's centre.
    w = make_world([[0.0, 10.0]], walls=[(-2.0, 6.0, 4.0, 0.3, 3.0)])
    gt = ground_truth_frames(w)
    assert gt.visibility[0, 0] == pytest.approx(0.5, abs=0.07)
    det = simulate_detections(
        gt, w.camera, np.random.default_rng(0), DetectorConfig(fp_per_frame=0.0)
    )
    rate = len(det.frames) / N_FRAMES
    p = detection_probability(
        np.array([gt.visibility[0, 0]]), np.array([gt.tlwh[0, 0, 3]]), DetectorConfig()
    )
    assert 0.2 < rate < 0.97
    assert rate == pytest.approx(float(p[0]), abs=0.08)


def test_low_wall_hides_lower_part_only():
    # A 1 m wall just in front of the person hides their legs: roughly the lower half.
    w = make_world([[0.0, 10.0]], walls=[(0.0, 9.0, 3.0, 0.2, 1.0)])
    gt = ground_truth_frames(w)
    assert 0.3 < gt.visibility[0, 0] < 0.6


def test_people_occlude_each_other_by_depth():
    # Person 2 stands right behind person 1 on the same ray.
    w = make_world([[0.0, 6.0], [0.0, 12.0]])
    gt = ground_truth_frames(w)
    assert gt.visibility[0, 0] == 1.0  # the near one is never hidden by the far one
    assert gt.visibility[0, 1] < 0.5
    # Side by side, 3 m apart: nobody is hidden.
    w = make_world([[-1.5, 8.0], [1.5, 8.0]])
    assert (ground_truth_frames(w).visibility[0] == 1.0).all()


def test_out_of_view_and_truncated_boxes():
    # Behind the camera, far outside the field of view, and half outside the left border.
    half_fov_x = 640.0 / 800.0 * 8.0
    w = make_world([[0.0, -5.0], [30.0, 5.0], [-half_fov_x, 8.0]])
    gt = ground_truth_frames(w)
    assert not gt.in_view[0, 0] and not gt.in_view[0, 1]
    assert gt.visibility[0, 0] == 0.0
    assert gt.in_view[0, 2]
    assert gt.tlwh[0, 2, 0] < 0  # kept unclipped, as MOTChallenge does
    assert gt.visibility[0, 2] == pytest.approx(0.5, abs=0.07)  # the part outside is not visible


def test_detection_model_monotone_and_jitter_scales_with_size():
    cfg = DetectorConfig()
    vis = np.linspace(0, 1, 21)
    p = detection_probability(vis, np.full(21, 100.0), cfg)
    assert p[0] == 0.0 and (np.diff(p) >= 0).all() and p[-1] == pytest.approx(cfg.p_max)
    assert detection_probability(np.array([1.0]), np.array([5.0]), cfg)[0] == 0.0  # too small
    # Jitter proportional to size: relative centre error is the same near and far.
    errs = []
    for y in (6.0, 18.0):
        w = make_world([[0.0, y]], n_frames=400)
        gt = ground_truth_frames(w)
        det = simulate_detections(
            gt, w.camera, np.random.default_rng(1), DetectorConfig(fp_per_frame=0.0)
        )
        cx = det.tlwh[:, 0] + det.tlwh[:, 2] / 2
        errs.append(np.std(cx - 640.0) / gt.tlwh[0, 0, 2])
        # Depth estimates: unbiased in log, relative noise as configured.
        np.testing.assert_allclose(np.std(np.log(det.depth / y)), cfg.depth_rel_noise, rtol=0.15)
        assert (det.scores > 0).all() and (det.scores < 1).all()
    assert errs[0] == pytest.approx(errs[1], rel=0.25)


def test_false_positives_rate():
    w = make_world([[0.0, 10.0]], n_frames=500)
    gt = ground_truth_frames(w)
    det = simulate_detections(
        gt, w.camera, np.random.default_rng(2), DetectorConfig(fp_per_frame=1.0)
    )
    fp = det.person < 0
    assert 0.8 < fp.sum() / 500 < 1.2
    assert det.scores[fp].mean() < det.scores[~fp].mean()  # false positives score lower


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"vis_lo": 0.7, "vis_hi": 0.6}, "vis_hi"),
        ({"p_max": 1.5}, "p_max"),
        ({"fp_per_frame": -1.0}, "fp_per_frame"),
        ({"depth_rel_noise": float("nan")}, "depth_rel_noise"),
    ],
)
def test_detector_config_bounds(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DetectorConfig(**kwargs)

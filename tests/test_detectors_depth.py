"""Depth estimators against an independent pinhole projection of standing people, and
depth-map folders written by the test."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from trackfuse.detectors import (
    ChainedDepth,
    DepthMapDepth,
    GroundPlaneDepth,
    HeightPriorDepth,
    WithDepth,
)
from trackfuse.geometry import CameraModel
from trackfuse.types import Detections

FX = FY = 800.0
CX, CY = 640.0, 360.0
W, H = 1280, 720


def _project_people(xy: np.ndarray, cam_height: float, pitch_deg: float, height=1.7, radius=0.0):
    """World people (N, 2) ground metres (camera at the origin looking along +x) ->
    boxes (N, 4) xyxy and the camera-frame z of each person's centre (N,).

    A person is a vertical cylinder (a line when radius is 0); its box is the extent of the
    projected bottom and top circles. World: z up. Camera axes in world coordinates,
    written out from the rotation: forward (cos p, 0, -sin p), right (0, -1, 0), down
    (-sin p, 0, -cos p).
    """
    p = np.deg2rad(pitch_deg)
    fwd = np.array([np.cos(p), 0.0, -np.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.array([-np.sin(p), 0.0, -np.cos(p)])
    centre_cam = np.array([0.0, 0.0, cam_height])

    def to_image(points):  # (..., 3) world -> u, v, z
        rel = points - centre_cam
        x, y, z = rel @ right, rel @ down, rel @ fwd
        return CX + FX * x / z, CY + FY * y / z, z

    ang = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    ring = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (R, 2)
    circle = xy[:, None, :] + ring[None]  # (N, R, 2)
    n, r = circle.shape[:2]
    feet = np.concatenate([circle, np.zeros((n, r, 1))], axis=2)
    head = np.concatenate([circle, np.full((n, r, 1), height)], axis=2)
    u, v, _ = to_image(np.concatenate([feet, head], axis=1))  # (N, 2R)
    mid = np.column_stack([xy, np.full(n, height / 2)])
    u_mid, _, z_mid = to_image(mid)
    if radius == 0.0:  # a line: give the box a width
        half_w = 0.2 * (v.max(axis=1) - v.min(axis=1))
        boxes = np.column_stack([u_mid - half_w, v.min(axis=1), u_mid + half_w, v.max(axis=1)])
    else:
        boxes = np.column_stack([u.min(axis=1), v.min(axis=1), u.max(axis=1), v.max(axis=1)])
    return boxes, z_mid


PEOPLE = np.array([[4.0, 0.0], [8.0, 2.0], [15.0, -3.0], [25.0, 5.0], [6.0, -2.5]])


@pytest.mark.parametrize("pitch_deg", [0.0, 8.0, 20.0])
def test_ground_plane_is_exact_for_standing_people(pitch_deg):
    boxes, z_true = _project_people(PEOPLE, 3.0, pitch_deg)
    cam = CameraModel(FX, FY, CX, CY, height_m=3.0, pitch_deg=pitch_deg)
    est = GroundPlaneDepth(cam, body_radius_m=0.0).estimate(boxes, 1)
    if pitch_deg == 0.0:  # feet above the horizon row never meet the ground: all below here
        assert np.isfinite(est).all()
    np.testing.assert_allclose(est, z_true, rtol=1e-9)
    feet = GroundPlaneDepth(cam, target_height_m=0.0, body_radius_m=0.0).estimate(boxes, 1)
    np.testing.assert_allclose(feet - est, 0.85 * np.sin(np.deg2rad(pitch_deg)), atol=1e-9)


def test_ground_plane_rejects_horizon_and_cut_boxes():
    cam = CameraModel(FX, FY, CX, CY, height_m=3.0, pitch_deg=0.0)
    boxes = np.array(
        [
            [600, 100, 640, 300],  # bottom above the horizon (y2 < cy): no ground hit
            [600, 400, 640, 720],  # bottom on the image edge: feet cut off
            [600, 300, 640, 361],  # 1 px below the horizon: 2400 m, beyond max_depth_m
        ],
        dtype=float,
    )
    est = GroundPlaneDepth(cam, image_height=H).estimate(boxes, 1)
    assert np.isnan(est).all()
    # The height prior fills in what the ground plane cannot tell.
    line = HeightPriorDepth(cam, body_radius_m=0.0)
    chain = ChainedDepth([GroundPlaneDepth(cam, image_height=H), line])
    np.testing.assert_allclose(chain.estimate(boxes, 1), FY * 1.7 / (boxes[:, 3] - boxes[:, 1]))
    with pytest.raises(ValueError, match="height_m"):
        GroundPlaneDepth(CameraModel(FX, FY, CX, CY))


@pytest.mark.parametrize("pitch_deg", [0.0, 10.0, 25.0])
def test_height_prior_with_pitch_is_exact_for_the_prior_height(pitch_deg):
    boxes, z_true = _project_people(PEOPLE, 4.0, pitch_deg)
    cam = CameraModel(FX, FY, CX, CY, pitch_deg=pitch_deg)
    line = HeightPriorDepth(cam, body_radius_m=0.0)
    np.testing.assert_allclose(line.estimate(boxes, 1), z_true, rtol=1e-9)
    plain = HeightPriorDepth(cam, use_pitch=False, body_radius_m=0.0).estimate(boxes, 1)
    np.testing.assert_allclose(plain, FY * 1.7 / (boxes[:, 3] - boxes[:, 1]))
    rel = np.abs(plain - z_true) / z_true
    if pitch_deg == 0.0:
        assert rel.max() < 1e-9
    else:  # ignoring the pitch is wrong, and more so at a steeper pitch
        assert rel.max() > 0.005
    # A person 10% taller than the prior reads about 10% nearer.
    tall, z_tall = _project_people(PEOPLE, 4.0, pitch_deg, height=1.87)
    ratio = line.estimate(tall, 1) / z_tall
    np.testing.assert_allclose(ratio, 1 / 1.1, rtol=0.02)


@pytest.mark.parametrize("pitch_deg", [0.0, 15.0])
def test_body_radius_models_cylinder_boxes(pitch_deg):
    # Boxes of 0.2 m-radius cylinders: the box bottom is the nearest foot, the top the far
    # edge of the head, so a line model reads them too near; the cylinder model does not.
    boxes, z_true = _project_people(PEOPLE, 3.5, pitch_deg, radius=0.2)
    ground = CameraModel(FX, FY, CX, CY, height_m=3.5, pitch_deg=pitch_deg)
    for est_cyl, est_line, tol in [
        (GroundPlaneDepth(ground), GroundPlaneDepth(ground, body_radius_m=0.0), 0.005),
        (HeightPriorDepth(ground), HeightPriorDepth(ground, body_radius_m=0.0), 0.02),
    ]:
        rel_cyl = np.abs(est_cyl.estimate(boxes, 1) / z_true - 1.0)
        rel_line = np.abs(est_line.estimate(boxes, 1) / z_true - 1.0)
        assert rel_cyl.max() < tol, (type(est_cyl).__name__, rel_cyl)
        assert np.median(rel_cyl) < np.median(rel_line)


def test_height_prior_small_boxes_are_nan():
    cam = CameraModel(FX, FY, CX, CY)
    prior = HeightPriorDepth(cam, min_height_px=4.0, body_radius_m=0.0)
    est = prior.estimate([[0, 0, 1, 2], [0, 0, 5, 40]], 1)
    assert np.isnan(est[0]) and est[1] == pytest.approx(FY * 1.7 / 40)
    with pytest.raises(ValueError, match="shape"):
        HeightPriorDepth(cam).estimate(np.zeros((2, 3)), 1)
    assert HeightPriorDepth(cam).estimate(np.zeros((0, 4)), 1).shape == (0,)


def _maps(folder: Path) -> None:
    folder.mkdir()
    metres = np.full((120, 160), 9.0)
    metres[40:80, 60:100] = 3.0  # a person at 3 m in front of a wall at 9 m
    metres[58:62, 78:82] = 0.0  # invalid pixels (no return) inside the person
    np.save(folder / "000001.npy", metres)
    mm = (metres * 1000).astype(np.uint16)
    mm[40:80, 60:100] = 4500
    cv2.imwrite(str(folder / "frame_000002.png"), mm)


def test_depth_map_folder(tmp_path: Path):
    _maps(tmp_path / "depth")
    est = DepthMapDepth(tmp_path / "depth")
    # The box holds the person plus background margins; its centre half is the person.
    boxes = np.array(
        [[50, 30, 110, 90], [0, 0, 20, 20], [140, 100, 180, 130]], dtype=float
    )  # the last partly outside
    np.testing.assert_allclose(est.estimate(boxes, 1), [3.0, 9.0, 9.0])
    np.testing.assert_allclose(est.estimate(boxes, 2), [4.5, 9.0, 9.0])  # mm PNG
    assert np.isnan(est.estimate(boxes, 3)).all()  # no map for frame 3
    assert np.isnan(est.estimate([[500, 500, 600, 600]], 1)).all()  # outside the map
    # A map at half the frame resolution: boxes are scaled to it.
    half = DepthMapDepth(tmp_path / "depth", image_size=(320, 240))
    np.testing.assert_allclose(half.estimate(boxes * 2, 1), [3.0, 9.0, 9.0])
    # The whole box (central_fraction 1) is mostly wall: the median moves to 9 m.
    assert DepthMapDepth(tmp_path / "depth", central_fraction=1.0).estimate(boxes[:1], 1)[0] == 9.0


def test_depth_map_errors(tmp_path: Path):
    with pytest.raises(FileNotFoundError):
        DepthMapDepth(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no depth maps"):
        DepthMapDepth(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    np.save(tmp_path / "bad" / "1.npy", np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="2-D"):
        DepthMapDepth(tmp_path / "bad").estimate([[0, 0, 1, 1]], 1)


class _Fixed:
    def detect(self, frame, frame_index):
        return Detections(
            np.array([[600.0, 300.0, 640.0, 400.0], [100.0, 300.0, 140.0, 380.0]]),
            np.array([0.9, 0.8]),
            depth=np.array([5.0, np.nan]),
        )


def test_with_depth_keeps_known_depth_unless_overwrite():
    cam = CameraModel(FX, FY, CX, CY)
    prior = HeightPriorDepth(cam, body_radius_m=0.0)
    out = WithDepth(_Fixed(), prior).detect(None, 1)
    np.testing.assert_allclose(out.depth, [5.0, FY * 1.7 / 80])
    over = WithDepth(_Fixed(), prior, overwrite=True).detect(None, 1)
    np.testing.assert_allclose(over.depth, [FY * 1.7 / 100, FY * 1.7 / 80])
    assert len(prior.with_depth(Detections.empty(), 1)) == 0

"""Range from the camera and ground-plane positions through the pinhole model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import trackfuse.geometry as geo
from trackfuse.geometry import (
    CameraModel,
    centre_depth,
    ground_depth,
    ground_motion,
    ground_positions,
    resolve_camera,
    track_range,
)

CAM = CameraModel(fx=900.0, fy=950.0, cx=630.0, cy=350.0, height_m=4.0, pitch_deg=12.0)


def _project(points_level: np.ndarray, cam: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Level-frame points (..., 3) (x right, y down, z forward) -> pixels (..., 2), depth (...)."""
    th = np.deg2rad(cam.pitch_deg)
    x, y, z = np.moveaxis(points_level, -1, 0)
    yc = np.cos(th) * y - np.sin(th) * z
    zc = np.sin(th) * y + np.cos(th) * z
    uv = np.stack([cam.fx * x / zc + cam.cx, cam.fy * yc / zc + cam.cy], -1)
    return uv, zc


def test_range_is_the_distance_to_the_box_centre():
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(-8, 8, 50), rng.uniform(0, 3, 50), rng.uniform(3, 40, 50)], -1)
    uv, zc = _project(pts, CAM)
    layouts = np.concatenate([uv, np.full((50, 2), 80.0), zc[:, None]], axis=1)
    np.testing.assert_allclose(track_range(layouts, CAM), np.linalg.norm(pts, axis=1), rtol=1e-12)
    # ground positions undo the pitch: (x, z) of the level frame
    np.testing.assert_allclose(ground_positions(layouts, CAM), pts[:, [0, 2]], atol=1e-9)


def test_range_at_the_principal_point_is_the_depth_and_grows_off_axis():
    lay = np.array([[630.0, 350.0, 50, 100, 10.0], [630.0 + 900.0, 350.0, 50, 100, 10.0]])
    r = track_range(lay, CAM)
    assert r[0] == pytest.approx(10.0)
    assert r[1] == pytest.approx(10.0 * np.sqrt(2.0))  # 45 degrees off axis


def test_missing_depth_falls_back_to_the_ground_plane():
    # a person standing at (x=2, z=12): feet on the ground, centre 0.9 m up
    feet = np.array([2.0, CAM.height_m, 12.0])
    centre = np.array([2.0, CAM.height_m - 0.9, 12.0])
    (u_f, v_f), z_f = _project(feet, CAM)
    (u_c, v_c), _ = _project(centre, CAM)
    h = 2 * (v_f - v_c)  # box from 1.8 m to the ground, centred on the body centre
    lay = np.array([u_c, v_c, 60.0, h, np.nan])
    assert ground_depth(lay, CAM) == pytest.approx(z_f, rel=1e-9)
    assert centre_depth(lay, CAM) == pytest.approx(z_f, rel=1e-9)
    assert np.isfinite(track_range(lay, CAM))
    flat = CameraModel(fx=900.0, fy=950.0, cx=630.0, cy=350.0)  # no height: unknown
    assert np.isnan(track_range(lay, flat))
    # above the horizon the ray never meets the ground
    assert np.isnan(ground_depth(np.array([630.0, -2000.0, 10.0, 10.0, np.nan]), CAM))


def test_layout_shape_is_checked():
    with pytest.raises(ValueError, match="layouts"):
        track_range(np.zeros((3, 4)), CAM)


def test_default_camera_warns_once():
    geo._warned_default = False
    with pytest.warns(UserWarning, match="default camera"):
        cam = resolve_camera(None, (1920, 1080))
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (1920.0, 1920.0, 960.0, 540.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resolve_camera(None, (1920, 1080))
    assert resolve_camera(CAM, (1, 1)) is CAM


def test_bad_cameras_are_rejected():
    class NoFocal:
        cx = cy = 1.0

    with pytest.raises(TypeError, match="fx"):
        resolve_camera(NoFocal(), (640, 480))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fx"):
        CameraModel(fx=0.0, fy=1.0, cx=0.0, cy=0.0)
    with pytest.raises(ValueError):
        CameraModel.default(0, 480)


def test_accepts_datasets_camera_model():
    from trackfuse.geometry import CameraModel

    cam = CameraModel(900.0, 950.0, 630.0, 350.0, 4.0, 12.0)
    lay = np.array([[700.0, 400.0, 50.0, 120.0, 9.0]])
    np.testing.assert_allclose(track_range(lay, cam), track_range(lay, CAM))


def test_ground_motion_speed_and_heading():
    t = np.arange(30) / 10.0
    heading = 0.7
    pos = np.stack([1.3 * t * np.cos(heading), 5 + 1.3 * t * np.sin(heading)], -1)[None]
    pos[0, 12:15] = np.nan  # unseen frames
    speed, head = ground_motion(pos, t, baseline_s=1.0)
    ok = np.isfinite(speed[0])
    assert not ok[0] and ok[1:12].all() and not ok[12:15].any() and ok[15:].all()
    np.testing.assert_allclose(speed[0, ok], 1.3, rtol=1e-9)
    np.testing.assert_allclose(head[0, ok], heading, atol=1e-9)
    with pytest.raises(ValueError, match="positions"):
        ground_motion(np.zeros((3, 2)), t[:3])


def test_ground_motion_matches_the_definition_with_gaps():
    """Each frame's velocity from the latest valid frame at least baseline_s older, else the
    earliest valid one before it: checked against a direct loop on gappy, uneven tracks."""
    rng = np.random.default_rng(5)
    n, t_len, base = 4, 60, 0.8
    times = np.cumsum(rng.uniform(0.03, 0.3, t_len))
    pos = rng.normal(size=(n, t_len, 2)).cumsum(1)
    pos[rng.random((n, t_len)) < 0.4] = np.nan
    speed, head = ground_motion(pos, times, baseline_s=base)
    for i in range(n):
        valid = np.flatnonzero(np.isfinite(pos[i]).all(-1))
        for k in range(t_len):
            old = [j for j in valid if j < k and times[j] <= times[k] - base + 1e-9]
            first = [j for j in valid if j < k]
            j = old[-1] if old else (first[0] if first else None)
            if j is None or k not in valid:
                assert np.isnan(speed[i, k])
                continue
            v = (pos[i, k] - pos[i, j]) / (times[k] - times[j])
            assert speed[i, k] == pytest.approx(np.hypot(*v))
            assert head[i, k] == pytest.approx(np.arctan2(v[1], v[0]))


def test_range_from_a_receiver_below_the_camera():
    rng = np.random.default_rng(3)
    pts = np.stack([rng.uniform(-8, 8, 20), rng.uniform(2, 3.5, 20), rng.uniform(3, 30, 20)], -1)
    uv, zc = _project(pts, CAM)
    layouts = np.concatenate([uv, np.full((20, 2), 80.0), zc[:, None]], axis=1)
    receiver = np.array([0.0, CAM.height_m - 1.5, 0.0])  # 1.5 m above the ground, level frame
    got = track_range(layouts, CAM, receiver_height_m=1.5)
    np.testing.assert_allclose(got, np.linalg.norm(pts - receiver, axis=1), rtol=1e-12)
    # unknown camera height: the receiver is taken to be at the camera
    flat = CameraModel(fx=900.0, fy=950.0, cx=630.0, cy=350.0)
    np.testing.assert_allclose(
        track_range(layouts, flat, receiver_height_m=1.5), track_range(layouts, flat)
    )

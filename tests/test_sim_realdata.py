"""Phones for real trajectories: boxes lifted to the ground, sensor models on MOT17 ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.channels import LIN
from trackfuse.io import datasets as ds
from trackfuse.sim.realdata import lift_boxes_to_ground, phones_for_sequence, phones_for_tracks
from trackfuse.sim.visibility import cylinder_boxes
from trackfuse.sim.world import static_world


def test_lifting_inverts_the_simulator_projection():
    # People walking at known ground positions, seen by a level camera.
    xy = np.array([[-3.0, 8.0], [0.0, 12.0], [4.0, 20.0]])
    world = static_world(xy, camera_height_m=1.6, heights=np.full(3, 1.7))
    xyxy, depth, _ = cylinder_boxes(
        world.camera, xy[None], world.people.radius, world.people.height
    )
    tlwh = np.concatenate([xyxy[0, :, :2], xyxy[0, :, 2:] - xyxy[0, :, :2]], -1)
    cam = world.camera
    ground, d = lift_boxes_to_ground(tlwh, cam.fx, cam.fy, cam.cx, person_height_m=1.7)
    np.testing.assert_allclose(d, depth[0], rtol=0.04)  # the box also spans the cylinder's depth
    np.testing.assert_allclose(ground, xy, rtol=0.05, atol=0.1)
    with pytest.raises(ValueError, match="positive height"):
        lift_boxes_to_ground([[0, 0, 10, 0]], 800, 800, 640)


def test_phones_for_tracks_bridges_gaps():
    # One track walking away, with a 3 s gap in the annotations.
    fr = np.concatenate([np.arange(1, 51), np.arange(81, 151)])
    depth = 5 + 0.12 * (fr - 1)  # 1.2 m/s at 10 Hz
    h = 800 * 1.7 / depth
    tlwh = np.stack([np.full_like(h, 640 - 10), 360 - h / 2, np.full_like(h, 20), h], -1)
    cam = ds.CameraModel(800.0, 800.0, 640.0, 360.0, height_m=2.0)
    sig = phones_for_tracks(
        fr, np.ones(len(fr), int), tlwh, 10.0, cam, [1], np.random.default_rng(0)
    )[1]
    t = sig.imu_t + sig.clock_offset_s
    assert t.min() < 0.05 and t.max() > 14.8 and np.diff(t).max() < 0.03  # no hole at 5-8 s
    assert sig.walking.mean() > 0.9
    expect = np.sqrt((5 + 1.2 * (sig.wifi_t + sig.clock_offset_s)) ** 2 + (2.0 - 1.1) ** 2)
    np.testing.assert_allclose(sig.true_range, expect, atol=0.15)
    with pytest.raises(ValueError, match="at least 2 frames"):
        phones_for_tracks([1], [7], [[0, 0, 10, 40]], 10.0, cam, [7], np.random.default_rng(0))


def test_phones_for_mot17_ground_truth(shared_data, tmp_path):
    seq = ds.Sequence.open(shared_data / "MOT17" / "train" / "MOT17-02-FRCNN")
    imu, wifi, owners, signals = phones_for_sequence(seq, n_phones=3, seed=4)
    gt = seq.gt.subset(seq.gt.evaluated)
    assert len(owners) == 3 and set(owners.values()) <= set(np.unique(gt.ids).tolist())
    assert set(np.unique(imu.phone_ids)) == set(owners) == set(np.unique(wifi.phone_ids))
    for pid, gid in owners.items():
        frames = gt.frames[gt.ids == gid]
        sig = signals[pid]
        span = (frames.max() - frames.min()) / seq.info.frame_rate
        t = sig.imu_t + sig.clock_offset_s
        assert t.max() - t.min() == pytest.approx(span, abs=0.05)
        assert len(t) == pytest.approx(span * 50, abs=2)  # 50 Hz
        assert np.isfinite(sig.imu).all() and (sig.ftm_range >= 0).all()
        # Phone ranges agree with depth from the box height (camera.json is absent: fx = width).
        tlwh = gt.tlwh[gt.ids == gid]
        _, depth = lift_boxes_to_ground(tlwh, 1920.0, 1920.0, 960.0)
        assert np.median(sig.true_range) == pytest.approx(np.median(depth), rel=0.35)
        if sig.walking.mean() > 0.8:
            assert np.linalg.norm(sig.imu[:, LIN], axis=1).mean() > 0.5  # gait shows
    # The tables round-trip through the phone file writers.
    ds.write_imu(tmp_path / "imu.csv", imu)
    ds.write_wifi(tmp_path / "wifi.csv", wifi)
    np.testing.assert_array_equal(ds.read_imu(tmp_path / "imu.csv").values, imu.values)
    np.testing.assert_array_equal(ds.read_wifi(tmp_path / "wifi.csv").ftm_range, wifi.ftm_range)
    # Same seed, same phones and readings.
    again = phones_for_sequence(seq, n_phones=3, seed=4)
    assert np.array_equal(again[0].values, imu.values) and again[2] == owners
    with pytest.raises(ValueError, match="tracks have"):
        phones_for_sequence(seq, n_phones=10_000)

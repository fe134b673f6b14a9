"""Heading calibration (trackfuse.heading): offsets, jumps, walking, bad input, north, heading.json."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trackfuse.geometry import CameraModel
from trackfuse.heading import (
    HeadingConfig,
    HeadingEstimator,
    camera_north,
    circular_mean_deg,
    image_direction,
    mag_bearing_deg,
    phone_bearing_deg,
    phone_up,
    pointing_axis,
    wrap_deg,
)

DT = 0.1


def hand_pose(hold_yaw_deg: float, tilt_deg: float = 40.0) -> Rotation:
    """Body <- phone for a phone in the hand, screen up, top ahead, tilted towards the user,
    turned `hold_yaw_deg` clockwise from the walking direction."""
    base = Rotation.from_matrix(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    return (
        Rotation.from_euler("z", -hold_yaw_deg, degrees=True)
        * base
        * Rotation.from_euler("x", tilt_deg, degrees=True)
    )


def walk(seconds: float, seed: int) -> np.ndarray:
    """Track bearings (T,) degrees: a walk that turns every few seconds."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    turns = rng.uniform(-180, 180, n // 50 + 1)
    return wrap_deg(np.repeat(turns, 50)[:n])


def quats(
    tau: np.ndarray, north_deg: float, pose: Rotation, rng: np.random.Generator
) -> np.ndarray:
    """(T, 4) w, x, y, z orientations of a phone carried with `pose` by a person walking along
    track bearings `tau`, under a camera whose optical axis has compass bearing `north_deg`;
    3 degrees of heading noise."""
    bearing = north_deg + tau + rng.normal(0, 3.0, len(tau))  # compass bearing of walking
    body = Rotation.from_euler("z", (90.0 - bearing)[:, None], degrees=True)  # from east, CCW
    return (body * pose).as_quat()[:, [3, 0, 1, 2]]


def run(est: HeadingEstimator, tau_obs: np.ndarray, walking: np.ndarray, q: np.ndarray) -> list:
    hist = []
    for k in range(len(tau_obs)):
        est.update(k * DT, tau_obs[k : k + 1], walking[k : k + 1], q[k : k + 1])
        hist.append((est.offset_deg[0], est.std_deg[0], est.walking_s[0]))
    return hist


def test_offset_recovered_on_known_rotation_and_std_shrinks() -> None:
    rng = np.random.default_rng(0)
    north, hold = 120.0, -25.0
    tau = walk(60.0, 1)
    q = quats(tau, north, hand_pose(hold), rng)
    noisy = tau + rng.normal(0, 15.0, len(tau))  # a track's direction is noisy
    outliers = rng.random(len(tau)) < 0.1
    noisy[outliers] = rng.uniform(-180, 180, outliers.sum())
    est = HeadingEstimator(["p"])
    hist = run(est, noisy, np.ones(len(tau), bool), q)
    assert abs(wrap_deg(est.offset_deg[0] - (north + hold))) < 3.0
    assert est.walking_s[0] == pytest.approx(60.0 - DT, abs=0.2)
    std_10 = next(h[1] for h in hist if h[2] >= 10)
    assert est.std_deg[0] < std_10 < 30.0
    assert est.std_deg[0] < 5.0
    assert len(est.segments()[0]) == 1 and est.segments()[0][0].reason == "start"


def test_jump_detected_and_estimate_restarts() -> None:
    rng = np.random.default_rng(2)
    north, t_jump = -40.0, 40.0
    tau = walk(80.0, 3)
    n_before = int(t_jump / DT)
    q = np.concatenate(
        [quats(tau[:n_before], north, hand_pose(0.0), rng),
         quats(tau[n_before:], north, hand_pose(100.0), rng)]
    )  # fmt: skip
    est = HeadingEstimator(["p"])
    run(est, tau + rng.normal(0, 10.0, len(tau)), np.ones(len(tau), bool), q)
    segs = est.segments()[0]
    assert [s.reason for s in segs] == ["start", "jump"]
    assert abs(segs[1].start_s - t_jump) < 3.0
    assert abs(wrap_deg(segs[0].offset_deg - north)) < 5.0
    assert abs(wrap_deg(est.offset_deg[0] - (north + 100.0))) < 5.0


def test_posture_change_restarts() -> None:
    rng = np.random.default_rng(4)
    tau = walk(40.0, 5)
    pocket = Rotation.from_euler("x", -90, degrees=True) * hand_pose(0.0, 0.0)  # upright
    q = np.concatenate([quats(tau[:200], 0.0, hand_pose(0.0), rng),
                        quats(tau[200:], 0.0, pocket, rng)])  # fmt: skip
    est = HeadingEstimator(["p"])
    run(est, tau, np.ones(len(tau), bool), q)
    assert [s.reason for s in est.segments()[0]] == ["start", "posture"]


def test_stationary_frames_ignored() -> None:
    rng = np.random.default_rng(6)
    tau = walk(40.0, 7)
    q = quats(tau, 10.0, hand_pose(5.0), rng)
    walking = np.ones(len(tau), bool)
    walking[::2] = False  # half the frames standing, with a wildly wrong direction
    obs = np.where(walking, tau, wrap_deg(tau + 150.0))
    est = HeadingEstimator(["p"])
    run(est, obs, walking, q)
    assert abs(wrap_deg(est.offset_deg[0] - 15.0)) < 3.0
    assert est.walking_s[0] == pytest.approx(20.0, abs=0.3)


def test_nan_and_out_of_range_input() -> None:
    est = HeadingEstimator(["a", "b"])
    q = np.array([[1.0, 0.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0]])  # b: not a unit quaternion
    for k in range(100):
        est.update(k * DT, np.array([0.0, 0.0]), np.array([True, True]), q)
        est.update(
            k * DT + 0.05, np.array([np.nan, 0.0]), np.array([True, True]), np.full((2, 4), np.nan)
        )
    assert np.isfinite(est.offset_deg[0]) and np.isnan(est.offset_deg[1])
    assert est.std_deg[1] == math.inf and est.walking_s[1] == 0.0
    assert est.walking_s[0] == pytest.approx(5.0, abs=0.2)  # NaN frames count no walking
    with pytest.raises(ValueError, match="shape"):
        est.update(20.0, np.zeros(3), np.ones(3, bool))
    with pytest.raises(ValueError, match="decrease"):
        est.update(1.0, np.zeros(2), np.ones(2, bool))
    with pytest.raises(ValueError, match="must be finite"):
        est.update(math.nan, np.zeros(2), np.ones(2, bool))
    with pytest.raises(ValueError, match="distinct"):
        HeadingEstimator(["a", "a"])
    with pytest.raises(ValueError, match="jump_deg"):
        HeadingConfig(jump_deg=500.0)
    with pytest.raises(ValueError, match="quat"):
        phone_up(np.zeros((2, 3)))
    assert np.isnan(circular_mean_deg([np.nan, np.nan])[0])


def test_magnetometer_bearing_matches_quaternion() -> None:
    rng = np.random.default_rng(8)
    r = Rotation.from_quat(rng.normal(size=(20, 4)))  # phone -> east, north, up
    q = r.as_quat()[:, [3, 0, 1, 2]]
    up = phone_up(q)
    np.testing.assert_allclose(up, r.apply([0, 0, 1.0], inverse=True), atol=1e-9)
    axis = pointing_axis(up)
    mag = r.apply([0.0, 22.0, -40.0], inverse=True)
    grav = r.apply([0.0, 0.0, 9.81], inverse=True)
    d = wrap_deg(mag_bearing_deg(mag, grav, axis) - phone_bearing_deg(q, axis))
    np.testing.assert_allclose(d, 0.0, atol=1e-6)


def test_camera_north_consensus_and_known() -> None:
    up_hand, up_pocket = [0.0, 0.6, 0.8], [0.0, -1.0, 0.0]
    got = camera_north(
        ["a", "b", "c", "d", "e"], [50.0, 58.0, 46.0, 170.0, 52.0], [3.0, 3.0, 3.0, 3.0, 3.0],
        [30.0, 30.0, 30.0, 30.0, 1.0], [up_hand, up_hand, up_hand, up_hand, up_pocket],
    )  # fmt: skip
    assert got.source == "phones" and set(got.phones) == {"a", "b", "c"}  # e: too little walking
    assert abs(got.north_deg - 51.3) < 1.0 and 5.0 < got.std_deg < 8.0
    # pocket phones agree with each other (at north or north + 180) but never vote
    pockets = camera_north(["a", "b"], [10.0, 12.0], [3.0, 3.0], [30.0, 30.0], [up_pocket] * 2)
    assert pockets.north_deg is None and pockets.source is None
    split = camera_north(["a", "b"], [10.0, 100.0], [3.0, 3.0], [30.0, 30.0], [up_hand] * 2)
    assert split.north_deg is None  # two hand-held phones that disagree: unknown
    rolled = camera_north(["a"], [10.0], [3.0], [30.0], [[0.8, 0.1, 0.6]])
    assert rolled.north_deg is None  # screen up but on its side: not held for reading
    known = camera_north(["a"], [10.0], [3.0], [30.0], [up_hand], known_deg=370.0)
    assert (known.north_deg, known.source) == (10.0, "camera.json")


def test_image_direction_and_ground_direction() -> None:
    cam = CameraModel(1000.0, 1000.0, 640.0, 360.0, height_m=3.0, pitch_deg=10.0)
    d = image_direction(cam, np.array([[0.0, 10.0], [0.0, 10.0]]), np.array([0.0, 90.0]))
    assert d[0, 1] < -0.99  # walking away: up the image
    assert d[1, 0] > 0.9  # walking right: right in the image


@pytest.fixture(scope="module")
def short_scene(tmp_path_factory):  # noqa: ANN201
    """One short simulated scene (campus, 20 s), in memory and as a sequence folder."""
    from trackfuse.sim.scene import simulate_scene, write_scene

    scene = simulate_scene("campus", 3, 200, render=False)
    folder = tmp_path_factory.mktemp("heading") / "seq"
    write_scene(scene, folder, video=False)
    return scene, folder


def test_heading_json_written_for_a_short_simulated_scene(short_scene, tmp_path) -> None:
    from trackfuse.experiments.heading import gt_match_tracks, holding_pose, holding_yaw_deg
    from trackfuse.io.datasets import Sequence
    from trackfuse.run import write_heading

    scene, folder = short_scene
    seq = Sequence.open(folder)
    try:
        tracks = gt_match_tracks(seq, dict(seq.owners))
        path = write_heading(tmp_path / "out", tracks, seq)
    finally:
        seq.close()
    doc = json.loads(path.read_text())
    assert path.name == "heading.json" and not list((tmp_path / "out").glob(".*tmp*"))
    assert doc["camera"]["source"] in ("phones", None)
    assert set(doc["phones"]) == set(scene.phones)
    # camera looks along world +y with the phones' north there: north_deg 0; the offsets of
    # the phones that walked enough are north + their true holding yaw
    checked = 0
    for pid, ph in doc["phones"].items():
        if ph["walking_s"] >= 10:
            want = holding_yaw_deg(holding_pose(scene, int(pid.split("_")[1]) - 1))
            assert abs(wrap_deg(ph["offset_deg"] - want)) < 15.0, pid
            checked += 1
        assert set(ph) >= {"offset_deg", "std_deg", "walking_s", "segments", "jumps_s"}
    assert checked >= 2


def test_moving_camera_odometry_restores_the_walking_direction() -> None:
    from trackfuse.heading import calibrate_tracks
    from trackfuse.types import Track

    cam = CameraModel(800.0, 800.0, 640.0, 360.0, height_m=3.0, pitch_deg=10.0)
    rng = np.random.default_rng(9)
    k = 400
    times = np.arange(k) * DT
    tau = walk(k * DT, 10)
    step = 1.2 * DT * np.stack([np.sin(np.radians(tau)), np.cos(np.radians(tau))], -1)
    person = np.array([0.0, 12.0]) + np.cumsum(step, 0)  # over the ground
    cam_xz = np.stack([np.zeros(k), 1.5 * times], -1)  # the camera drives forward at 1.5 m/s
    rel = person - cam_xz
    from trackfuse.geometry import ground_to_image

    u, v, _ = ground_to_image(rel[:, 0], rel[:, 1], np.zeros(k), cam)
    _, v_head, _ = ground_to_image(rel[:, 0], rel[:, 1], np.full(k, 1.7), cam)
    h = v - v_head
    lay = np.stack([u, v - h / 2, h / 3, h, np.full(k, np.nan)], -1)
    imu = np.full((k, 1, 19), np.nan)
    imu[:, 0, 15:19] = quats(tau, 30.0, hand_pose(0.0), rng)
    track = Track(1, np.arange(1, k + 1), lay, np.ones(k), np.zeros(k), np.zeros(k), "p")
    still = calibrate_tracks([track], times, ["p"], imu, cam)
    moving = calibrate_tracks([track], times, ["p"], imu, cam, camera_xz=cam_xz)
    assert abs(wrap_deg(moving.offset_deg[0] - 30.0)) < 3.0
    assert abs(wrap_deg(still.offset_deg[0] - 30.0)) > 5.0  # the car's motion read as walking
    with pytest.raises(ValueError, match="camera_xz"):
        calibrate_tracks([track], times, ["p"], imu, cam, camera_xz=np.zeros((3, 2)))


def test_pdr_walks_from_a_single_box_along_the_calibrated_heading() -> None:
    from trackfuse.fill.base import InfillBatch
    from trackfuse.fill.pdr import HEADING, PhoneBridgeInfiller
    from trackfuse.geometry import foot_to_ground, ground_to_image

    cam = CameraModel(800.0, 800.0, 640.0, 360.0, height_m=3.5, pitch_deg=17.0)
    t = np.arange(50) * DT
    bearing = np.full((2, 50), 60.0)  # walking away and to the right
    truth = np.array([-2.0, 10.0]) + 1.3 * t[:, None] * np.array(
        [np.sin(np.radians(60)), np.cos(np.radians(60))]
    )
    u, v, _ = ground_to_image(truth[:, 0], truth[:, 1], np.zeros(50), cam)
    _, v_head, _ = ground_to_image(truth[:, 0], truth[:, 1], np.full(50, 1.7), cam)
    h = v - v_head
    lay = np.stack([u, v - h / 2, h / 3, h, np.full(50, np.nan)], -1)
    mask = np.zeros((2, 50), bool)
    mask[0, 0] = True  # row 0: only the first box seen; row 1: only the last
    mask[1, -1] = True
    batch = InfillBatch(np.stack([lay, lay]), mask, np.stack([t, t]), np.ones((2, 50), bool))
    pdr = PhoneBridgeInfiller(camera=cam)
    out, spread, method = pdr.fill_with_heading(batch, bearing)
    assert (method[0, 1:] == HEADING).all() and (method[1, :-1] == HEADING).all()
    for row in (0, 1):
        fx, fz, _ = foot_to_ground(out[row, :, 0], out[row, :, 1] + out[row, :, 3] / 2, cam)
        err = np.hypot(fx - truth[:, 0], fz - truth[:, 1])
        assert err.max() < 0.05, row
    assert spread[0, -1, 0] > spread[0, 5, 0] > 0  # grows away from the seen box
    held, _, m_nan = pdr.fill_with_heading(batch, np.full((2, 50), np.nan))
    assert not (m_nan == HEADING).any()  # unknown heading: the plain fill
    with pytest.raises(ValueError, match="bearing_deg"):
        pdr.fill_with_heading(batch, np.zeros((2, 49)))


def test_track_sequence_writes_heading_json(short_scene, tmp_path) -> None:
    from trackfuse.run import track_sequence

    track_sequence(
        short_scene[1], tmp_path / "out", detector="file", infill="linear", stitch=False,
        progress=False,
    )  # fmt: skip
    doc = json.loads((tmp_path / "out" / "heading.json").read_text())
    assert set(doc) == {"convention", "camera", "phones"} and doc["phones"]
    assert doc["camera"]["source"] in ("phones", None)


def test_experiment_writes_its_report(tmp_path) -> None:
    from trackfuse.experiments.heading import main

    out = tmp_path / "run"
    args = ["--out", str(out), "--seeds", "7", "--presets", "crowd", "--frames", "100", "--no-e2e"]
    assert main(args) == 0
    doc = json.loads((out / "heading.json").read_text())
    assert {"gt-match", "jump", "pdr_single_box"} <= set(doc["summary"])
    assert doc["scenes"][0]["north_true"] is not None
    assert (out / "heading.png").stat().st_size > 0
    assert "## gt-match" in (out / "heading.md").read_text()
    with pytest.raises(SystemExit):
        main(["--out", str(out), "--presets", "nowhere"])

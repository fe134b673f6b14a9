"""Phone sensor models: statistics of FTM and RSSI, physical consistency of the IMU19 channels."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trackfuse.channels import ACC, GRAV, GYR, LIN, MAG, QUAT
from trackfuse.sim.ftm_error import FTM_MODELS, FtmErrorConfig
from trackfuse.sim.scene import SimConfig, simulate_scene
from trackfuse.sim.sensors import (
    FTM_MODEL_NAMES,
    SensorConfig,
    synthesize_phone,
    trajectory_kinematics,
)

LEGACY = SensorConfig(ftm_model="legacy")


def circle_walk(
    duration_s: float,
    radius: float = 6.0,
    speed: float = 1.2,
    centre=(0.0, 15.0),
    rate: float = 10.0,
):
    t = np.arange(0, duration_s, 1 / rate)
    ang = speed / radius * t
    xy = np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], -1)
    return t, xy


def walk_pause_walk(rate: float = 50.0):
    """Walk 20 s east at 1.3 m/s, stand 20 s, walk 20 s north."""
    t = np.arange(0, 60, 1 / rate)
    x = np.clip(t, 0, 20) * 1.3
    y = np.clip(t - 40, 0, 20) * 1.3
    return t, np.stack([x, 10 + y], -1)


def world_rotations(imu):
    q = imu[:, QUAT]  # w, x, y, z
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.0])
def test_legacy_ftm_error_spread_matches_config(sigma):
    # 12 minutes at 3 Hz: about 2000 readings (std estimated to about 2 %).
    t, xy = circle_walk(720.0)
    cfg = SensorConfig(ftm_model="legacy", ftm_sigma_m=sigma)
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(0), cfg)
    err = sig.ftm_range - sig.true_range
    los = ~sig.nlos
    assert err[los].std() == pytest.approx(sigma, rel=0.15)
    assert abs(err[los].mean()) < 0.1 * sigma
    robust = 1.4826 * np.median(np.abs(err - np.median(err)))  # MAD, NLOS included
    assert robust == pytest.approx(sigma, rel=0.15)
    assert sig.ftm_std[los].mean() == pytest.approx(sigma, rel=0.15)  # reported 1-sigma
    # NLOS readings are biased long and report a larger std.
    assert 0.03 < sig.nlos.mean() < 0.08
    assert err[sig.nlos].mean() > 1.5
    assert sig.ftm_std[sig.nlos].mean() > 1.4 * sig.ftm_std[los].mean()
    # About 3 Hz after dropouts (5 % independent plus outages).
    rate = len(sig.wifi_t) / 720.0
    assert 2.4 < rate < 2.95


def test_legacy_ftm_spread_over_a_long_simulated_scene():
    scene = simulate_scene(
        "campus", seed=11, frames=1500, render=False, config=SimConfig(sensors=LEGACY)
    )
    err = np.concatenate([s.ftm_range - s.true_range for s in scene.phones.values()])
    nlos = np.concatenate([s.nlos for s in scene.phones.values()])
    sigma = scene.config.sensors.ftm_sigma_m
    assert len(err) > 1000
    assert err[~nlos].std() == pytest.approx(sigma, rel=0.15)
    # Behind walls the NLOS rate rises above the open-field 5 %.
    assert nlos.mean() > 0.05


def test_rssi_follows_path_loss():
    t, _ = circle_walk(600.0)
    # Walk away from the receiver and back: ranges 2..40 m.
    d = 2 + 19 * (1 - np.cos(2 * np.pi * t / 120.0))
    xy = np.stack([d, np.zeros_like(d)], -1)
    cfg = SensorConfig(rssi_path_loss_exp=2.5, rssi_shadowing_db=3.0)
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(3), cfg)
    x = -10 * np.log10(sig.true_range)
    slope, icpt = np.polyfit(x, sig.rssi, 1)
    assert slope == pytest.approx(2.5, rel=0.15)
    assert icpt == pytest.approx(cfg.rssi_at_1m_dbm, abs=3.0)
    assert np.array_equal(sig.rssi, np.round(sig.rssi))  # integer dBm


def test_imu_channels_are_physically_consistent():
    t, xy = circle_walk(120.0)
    cfg = SensorConfig()
    for seed in range(6):  # several holding poses
        sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(seed), cfg)
        imu = sig.imu
        assert imu.shape == (len(sig.imu_t), 19) and np.isfinite(imu).all()
        np.testing.assert_allclose(np.linalg.norm(imu[:, QUAT], axis=1), 1.0, atol=1e-4)
        assert (np.sum(imu[1:, QUAT] * imu[:-1, QUAT], axis=1) > 0).all()  # sign-continuous
        np.testing.assert_allclose(np.linalg.norm(imu[:, GRAV], axis=1), 9.81, atol=0.1)
        # Accelerometer = gravity + linear (+ bias and noise).
        resid = imu[:, ACC] - imu[:, GRAV] - imu[:, LIN]
        assert np.abs(resid.mean(0)).max() < 0.25 and resid.std(0).max() < 0.15
        # The orientation maps the gravity sensor onto world up (the heading error is about z).
        up = world_rotations(imu).apply(imu[:, GRAV])
        np.testing.assert_allclose(up.mean(0), [0, 0, 9.81], atol=0.15)
        # ... and the magnetometer onto the earth field (up to bias and heading error).
        field = world_rotations(imu).apply(imu[:, MAG])
        assert np.linalg.norm(field.mean(0)) == pytest.approx(
            np.linalg.norm(cfg.earth_field_ut), rel=0.25
        )
        assert field.mean(0)[2] == pytest.approx(cfg.earth_field_ut[2], abs=12.0)


def test_turning_shows_as_yaw_rate():
    radius, speed = 5.0, 1.0
    t, xy = circle_walk(120.0, radius=radius, speed=speed)
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(4))
    w = world_rotations(sig.imu).apply(sig.imu[:, GYR])  # angular rate in the world frame
    assert w[:, 2].mean() == pytest.approx(speed / radius, rel=0.1)  # counter-clockwise
    # A straight walk has no mean yaw rate.
    t2 = np.arange(0, 60, 0.1)
    sig2 = synthesize_phone(
        t2, np.stack([1.2 * t2, np.zeros_like(t2)], -1), np.zeros(2), np.random.default_rng(4)
    )
    w2 = world_rotations(sig2.imu).apply(sig2.imu[:, GYR])
    assert abs(w2[:, 2].mean()) < 0.02


def test_gait_at_step_frequency_only_while_walking():
    t, xy = walk_pause_walk()
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(5))
    lo, hi = SensorConfig().step_freq_hz
    assert lo <= sig.step_freq_hz <= hi
    ti = sig.imu_t + sig.clock_offset_s  # back on the camera clock
    lin = np.linalg.norm(sig.imu[:, LIN], axis=1)
    walking = (ti > 2) & (ti < 18)
    standing = (ti > 23) & (ti < 37)
    assert lin[walking].mean() > 0.8  # gait oscillation of about 1-2 m/s^2
    assert lin[standing].mean() < 0.25  # noise only
    assert not sig.walking[(t > 23) & (t < 37)].any()
    # Dominant frequency of the vertical (world) acceleration while walking.
    up = world_rotations(sig.imu).apply(sig.imu[:, ACC])[walking, 2]
    up = up - up.mean()
    f = np.fft.rfftfreq(len(up), 1 / 50.0)
    peak = f[np.argmax(np.abs(np.fft.rfft(up)) * (f > 0.5))]
    assert peak == pytest.approx(sig.step_freq_hz, abs=0.25)


def test_clock_offset_and_timestamps():
    t, xy = circle_walk(60.0)
    cfg = SensorConfig(clock_offset_max_s=0.3)
    offsets = []
    for seed in range(8):
        sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(seed), cfg)
        kin = trajectory_kinematics(t, xy, cfg)
        assert (np.diff(sig.imu_t) > 0).all()
        shift = sig.imu_t - kin.times
        assert shift.mean() == pytest.approx(
            -sig.clock_offset_s, abs=1e-3
        )  # file t + offset = camera t
        assert shift.std() < 0.005
        assert abs(sig.clock_offset_s) <= 0.3
        offsets.append(sig.clock_offset_s)
    assert np.std(offsets) > 0.05  # phones differ
    # Unpacks as the 6-tuple of the issue.
    imu_t, imu, wifi_t, ftm_range, ftm_std, rssi = sig
    assert len(wifi_t) == len(ftm_range) == len(ftm_std) == len(rssi)


def test_moving_receiver_and_line_of_sight():
    t, xy = circle_walk(300.0)
    recv = np.stack([0.5 * t, np.zeros_like(t)], -1)  # a receiver driving along x
    blocked = np.ones(len(t), bool)
    sig = synthesize_phone(
        t, xy, recv, np.random.default_rng(6), LEGACY, los_blocked=blocked, receiver_height_m=1.5
    )
    rx = np.interp(sig.wifi_t + sig.clock_offset_s, t, recv[:, 0])
    px = np.interp(sig.wifi_t + sig.clock_offset_s, t, xy[:, 0])
    py = np.interp(sig.wifi_t + sig.clock_offset_s, t, xy[:, 1])
    expect = np.sqrt((px - rx) ** 2 + py**2 + (1.5 - 1.1) ** 2)
    np.testing.assert_allclose(sig.true_range, expect, atol=0.05)
    assert sig.nlos.mean() == pytest.approx(SensorConfig().ftm_nlos_prob_blocked, abs=0.08)


def test_noisy_irregular_real_like_trajectory():
    # A 30 Hz track with jittered timestamps and 0.3 m position noise (boxes lifted to the ground).
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.02, 0.045, 1500))
    xy = np.stack([1.1 * t, 5 + 0.2 * t], -1) + rng.normal(0, 0.3, (1500, 2))
    sig = synthesize_phone(
        t, xy, np.array([0.0, 0.0]), np.random.default_rng(8), SensorConfig(smooth_s=0.6)
    )
    assert np.isfinite(sig.imu).all() and np.isfinite(sig.ftm_range).all()
    assert sig.imu_t[0] >= t[0] - 0.2 and sig.imu_t[-1] <= t[-1] + 0.2


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.arange(5.0), np.zeros((4, 2))), "shape"),
        ((np.array([0.0, 1.0, 1.0]), np.zeros((3, 2))), "increasing"),
        ((np.arange(3.0), np.array([[0, 0], [np.nan, 0], [1, 1]])), "finite"),
        ((np.arange(1.0), np.zeros((1, 2))), "at least 2"),
    ],
)
def test_synthesize_phone_rejects_bad_trajectories(args, match):
    with pytest.raises(ValueError, match=match):
        synthesize_phone(*args, np.zeros(2), np.random.default_rng(0))


def test_bad_receiver_and_config():
    t, xy = circle_walk(5.0)
    with pytest.raises(ValueError, match="receiver_xy"):
        synthesize_phone(t, xy, np.zeros(3), np.random.default_rng(0))
    with pytest.raises(ValueError, match="los_blocked"):
        synthesize_phone(
            t, xy, np.zeros(2), np.random.default_rng(0), los_blocked=np.zeros(3, bool)
        )
    with pytest.raises(ValueError, match="ftm_sigma_m"):
        SensorConfig(ftm_sigma_m=-1.0)
    with pytest.raises(ValueError, match="step_freq_hz"):
        SensorConfig(step_freq_hz=(2.5, 1.5))
    with pytest.raises(ValueError, match="holding_probs"):
        SensorConfig(holding_probs=(0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="ftm_model='bogus'.*choose from"):
        SensorConfig(ftm_model="bogus")
    # a legacy parameter under a fitted model would be silently ignored: refused
    with pytest.raises(
        ValueError, match="fields ftm_sigma_m, ftm_dropout_prob apply to ftm_model='legacy' only"
    ):
        SensorConfig(ftm_sigma_m=0.5, ftm_dropout_prob=0.0)
    with pytest.raises(ValueError, match="ftm_error applies"):
        SensorConfig(ftm_model="legacy", ftm_error=FtmErrorConfig())
    with pytest.raises(ValueError, match="FtmErrorConfig or None"):
        SensorConfig(ftm_error={"white_std_m": 0.1})


@pytest.mark.parametrize("offset", [90.0, -37.0])
def test_north_offset_turns_only_the_compass_channels(offset):
    """`north_offset_deg` turns the phones' north: the quaternion's yaw moves by -offset and
    the magnetometer changes; accelerometer, gyroscope, gravity, linear acceleration, FTM
    and RSSI stay bit-identical (the offset draws no random numbers)."""
    t, xy = circle_walk(30.0)
    ref = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(5), SensorConfig())
    off = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(5),
                           SensorConfig(north_offset_deg=offset))  # fmt: skip
    for ch in (ACC, GYR, GRAV, LIN):
        np.testing.assert_array_equal(off.imu[:, ch], ref.imu[:, ch])
    np.testing.assert_array_equal(off.ftm_range, ref.ftm_range)
    np.testing.assert_array_equal(off.rssi, ref.rssi)
    assert not np.allclose(off.imu[:, MAG], ref.imu[:, MAG], atol=1.0)
    # the same orientation seen from a north turned by `offset`: R' = Rz(-offset) R
    turned = Rotation.from_euler("z", -offset, degrees=True) * world_rotations(ref.imu)
    np.testing.assert_allclose(
        np.abs((world_rotations(off.imu).inv() * turned).magnitude()), 0.0, atol=1e-6
    )


# -- the FTM error models (issue 14) -----------------------------------------------------------
def _golden_walk():
    t = np.arange(0, 30, 0.1)
    xy = np.stack([np.cos(t / 5) * 8 + 2, 6 + 0.5 * t], -1)
    return t, xy, (t > 10) & (t < 18)


def _digest(sig) -> str:
    import hashlib

    h = hashlib.sha256()
    for a in (sig.imu_t, sig.imu, sig.wifi_t, sig.ftm_range, sig.ftm_std, sig.rssi,
              sig.true_range, sig.nlos, sig.walking):  # fmt: skip
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(repr((sig.clock_offset_s, sig.step_freq_hz, sig.holding)).encode())
    return h.hexdigest()[:16]


def test_legacy_model_reproduces_the_old_simulator_bit_for_bit():
    # The digest of this phone as the simulator made it before the FTM model was a choice.
    t, xy, blk = _golden_walk()
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(11), LEGACY, los_blocked=blk)
    assert _digest(sig) == "23a51fef88c28562"


def test_default_ftm_model_is_the_correlated_fitted_one():
    assert SensorConfig().ftm_model == "correlated"
    assert SensorConfig().ftm_error_config() == FTM_MODELS["correlated"]
    assert LEGACY.ftm_error_config() is None
    assert set(FTM_MODEL_NAMES) == {"legacy", *FTM_MODELS}
    t, xy = circle_walk(720.0)
    out = {}
    for name, cfg in (("legacy", LEGACY), ("correlated", SensorConfig())):
        sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(3), cfg)
        err = sig.ftm_range - sig.true_range
        ok = ~sig.nlos & (np.abs(err) < 2.5)  # no NLOS episode, no outlier
        e = err[ok] - err[ok].mean()
        out[name] = (float(np.corrcoef(e[:-1], e[1:])[0, 1]), float(e.std()), sig)
    lag1, spread, sig = out["correlated"]
    # Multipath (0.5 m, 1.4 s) + white (0.25 m) at about 3 Hz: lag-1 autocorrelation
    # 0.79 x 0.25 / 0.3125 = 0.63; the legacy model's readings are independent.
    assert 0.45 < lag1 < 0.8
    assert abs(out["legacy"][0]) < 0.15
    assert spread == pytest.approx(np.hypot(0.5, 0.25), rel=0.2)
    # The reported std is about 2.5 x the white noise, whatever the actual error.
    assert np.median(sig.ftm_std) == pytest.approx(2.5 * 0.25, rel=0.15)
    assert 0.002 < np.mean(np.abs(sig.ftm_range - sig.true_range) > 4.0) < 0.03  # outliers
    assert 2.5 < len(sig.wifi_t) / 720.0 < 3.0  # 3 % dropouts plus outages


def test_ftm_models_share_the_imu_rssi_and_clock_of_a_seed():
    t, xy, blk = _golden_walk()
    rngs = [np.random.default_rng(4), np.random.default_rng(4)]
    a = synthesize_phone(t, xy, np.zeros(2), rngs[0], LEGACY, los_blocked=blk)
    b = synthesize_phone(t, xy, np.zeros(2), rngs[1], SensorConfig(), los_blocked=blk)
    np.testing.assert_array_equal(a.imu, b.imu)
    np.testing.assert_array_equal(a.imu_t, b.imu_t)
    assert a.clock_offset_s == b.clock_offset_s
    common, ia, ib = np.intersect1d(a.wifi_t, b.wifi_t, return_indices=True)
    assert len(common) > 0.85 * len(a.wifi_t)
    np.testing.assert_array_equal(a.rssi[ia], b.rssi[ib])
    np.testing.assert_array_equal(a.true_range[ia], b.true_range[ib])
    assert not np.array_equal(a.ftm_range[ia], b.ftm_range[ib])
    # The caller's generator continues the same way under both models.
    assert rngs[0].random() == rngs[1].random()


def test_blocked_line_of_sight_starts_nlos_episodes():
    t, xy = circle_walk(600.0)
    frac = []
    for blocked in (False, True):
        sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(9), SensorConfig(),
                               los_blocked=np.full(len(t), blocked))  # fmt: skip
        frac.append(sig.nlos.mean())
        if blocked:  # episodes lengthen the range
            err = sig.ftm_range - sig.true_range
            assert np.median(err[sig.nlos]) > np.median(err[~sig.nlos]) + 0.5
    # 0.02 episodes/s of 3 s mean: about 6 % of the time; 0.2/s: most of it.
    assert frac[0] < 0.15
    assert frac[1] > 0.3 > frac[0] + 0.1


def test_uncalibrated_and_custom_ftm_models():
    t, xy = circle_walk(120.0)
    cfg = SensorConfig(ftm_model="uncalibrated-correlated")
    meds = []
    for seed in range(4):
        sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(seed), cfg)
        meds.append(np.median(sig.ftm_range - sig.true_range))
    assert all(1.2 < m < 2.9 for m in meds)  # a constant offset of 1.5-2.5 m per phone
    assert np.ptp(meds) > 0.1  # phones differ
    quiet = FtmErrorConfig(multipath_std_m=0.0, nlos_rate_hz=0.0, nlos_rate_blocked_hz=0.0,
                           outlier_prob=0.0, white_std_m=0.1, dropout_prob=0.0,
                           outage_prob=0.0)  # fmt: skip
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(0),
                           SensorConfig(ftm_error=quiet))  # fmt: skip
    err = sig.ftm_range - sig.true_range
    assert err.std() == pytest.approx(0.1, rel=0.2)
    assert len(sig.wifi_t) == len(sig.true_range) > 3.0 * 120 - 3

"""IMU features: orientation invariance, step frequency, turns from gyroscope and quaternion."""

from __future__ import annotations

import numpy as np
import pytest
from test_association_matcher import _quat_from_matrix, _rot_z, random_rotation

from trackfuse.association import imu_features as imf

G = 9.80665
FPS = 10.0


def _imu(seconds: float, walking: np.ndarray | None, yaw_rate: float, r0: np.ndarray, seed=0):
    """IMU19 (T, 19) of a walker turning at `yaw_rate` rad/s, phone at fixed rotation r0."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FPS)) / FPS
    w = np.ones_like(t) if walking is None else walking
    psi = yaw_rate * t
    r_pw = _rot_z(psi) @ r0
    lin_w = np.zeros((len(t), 3))
    lin_w[:, 2] = w * 2.0 * np.sin(2 * np.pi * 1.8 * t + 0.3) + rng.normal(0, 0.05, len(t))
    gyr_w = np.zeros((len(t), 3))
    gyr_w[:, 2] = yaw_rate
    to_phone = np.transpose(r_pw, (0, 2, 1))
    grav = np.einsum("tij,j->ti", to_phone, [0.0, 0.0, G])
    lin = np.einsum("tij,tj->ti", to_phone, lin_w)
    imu = np.full((len(t), 19), np.nan)
    imu[:, 0:3] = lin + grav
    imu[:, 3:6] = np.einsum("tij,tj->ti", to_phone, gyr_w)
    imu[:, 9:12] = grav
    imu[:, 12:15] = lin
    imu[:, 15:19] = _quat_from_matrix(r_pw)
    return t, imu


def test_rolling_nanmean_matches_a_loop():
    x = np.random.default_rng(0).normal(size=(3, 20))
    x[0, 3:6] = np.nan
    x[1, :] = np.nan
    got = imf.rolling_nanmean(x, 4)
    for i in range(3):
        for k in range(20):
            seg = x[i, max(0, k - 3) : k + 1]
            want = np.nan if np.isnan(seg).all() else np.nanmean(seg)
            np.testing.assert_allclose(got[i, k], want, equal_nan=True)
    with pytest.raises(ValueError):
        imf.rolling_nanmean(x, 0)


def test_features_do_not_depend_on_how_the_phone_is_held():
    rng = np.random.default_rng(1)
    t, a = _imu(8, None, 0.4, random_rotation(rng))
    _, b = _imu(8, None, 0.4, random_rotation(rng))
    stacked = np.stack([a, b])  # (P=2, T, 19)
    for feat in (
        imf.gait_energy(stacked, 10),
        imf.yaw_rate(stacked),
        imf.vertical_acceleration(stacked),
        imf.heading_change(stacked, 10),
    ):
        np.testing.assert_allclose(feat[0], feat[1], atol=1e-9, equal_nan=True)


def test_gait_energy_separates_walking_from_standing():
    walking = (np.arange(200) < 100).astype(float)
    t, imu = _imu(20, walking, 0.0, random_rotation(np.random.default_rng(2)))
    g = imf.gait_energy(imu, 10)
    assert np.all(g[20:95] > 1.0)  # ~2/sqrt(2) m/s^2 while walking
    assert np.all(g[115:] < 0.2)  # noise while standing


def test_step_frequency_and_yaw_rate():
    t, imu = _imu(20, None, -0.5, random_rotation(np.random.default_rng(3)))
    f = imf.step_frequency(imu, t, 30)
    assert np.nanmedian(f[30:]) == pytest.approx(1.8, abs=0.2)
    np.testing.assert_allclose(imf.yaw_rate(imu), -0.5, atol=1e-9)
    with pytest.raises(ValueError):
        imf.step_frequency(imu, t, 2)


def test_heading_change_from_quaternion_and_gyroscope_agree():
    t, imu = _imu(10, None, 0.3, random_rotation(np.random.default_rng(4)))
    hq = imf.heading_change(imu, 10)
    hg = imf.integrated_yaw(imu, t, 10)
    assert np.isnan(hq[:10]).all()
    np.testing.assert_allclose(hq[10:], 0.3, atol=1e-9)  # 0.3 rad/s over 1 s
    np.testing.assert_allclose(hg[10:], 0.3, atol=1e-9)
    # without quaternions the gyroscope stands in; a NaN rate poisons only its windows
    imu2 = imu.copy()
    imu2[:, 15:19] = np.nan
    imu2[40, 3:6] = np.nan
    h2 = imf.phone_heading_change(imu2, t, 10)
    assert np.isnan(h2[40:51]).all() and np.isfinite(h2[51:]).all()
    np.testing.assert_allclose(h2[51:], 0.3, atol=1e-9)


def test_fallbacks_for_missing_channels():
    t, imu = _imu(5, None, 0.0, random_rotation(np.random.default_rng(5)))
    no_lin = imu.copy()
    no_lin[:, 12:15] = np.nan
    np.testing.assert_allclose(imf.linear_acceleration(no_lin), imu[:, 12:15], atol=1e-9)
    no_grav = imu.copy()
    no_grav[:, 9:12] = np.nan
    up = imf.up_vector(no_grav)
    assert np.all(np.sum(up * imf.up_vector(imu), axis=-1) > 0.9)  # accelerometer ~ gravity
    nothing = np.full((4, 19), np.nan)
    assert np.isnan(imf.gait_energy(nothing, 3)).all()
    with pytest.raises(ValueError, match="imu"):
        imf.gait_energy(np.zeros((4, 18)), 3)

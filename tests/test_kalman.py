"""The batched Kalman filter against filterpy (the reference, DESIGN.md) to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import rts_smoother

from trackfuse import kalman as kf

NOISE = kf.KalmanNoise()


def _random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack(
        [
            rng.uniform(0, 640, n),
            rng.uniform(0, 480, n),
            rng.uniform(5, 80, n),
            rng.uniform(10, 200, n),
        ]
    )


def test_batched_filter_equals_filterpy_with_irregular_dt() -> None:
    rng = np.random.default_rng(0)
    n, steps = 6, 25
    boxes = _random_boxes(rng, n)
    mean, cov = kf.initiate(boxes, NOISE)
    refs = [kf.ReferenceFilter(b, NOISE) for b in boxes]
    for _ in range(steps):
        dt = rng.uniform(0.01, 0.5, n)  # irregular, different per track
        mean, cov = kf.predict(mean, cov, dt, NOISE)
        for r, d in zip(refs, dt):
            r.predict(float(d))
        observed = rng.random(n) < 0.7  # some tracks miss a frame (predict only)
        z = boxes[observed] + rng.normal(0, 3, (observed.sum(), 4))
        mean[observed], cov[observed] = kf.update(mean[observed], cov[observed], z, NOISE)
        for r, zz in zip([r for r, o in zip(refs, observed) if o], z):
            r.update(zz)
        np.testing.assert_allclose(mean, [r.mean for r in refs], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, [r.cov for r in refs], rtol=0, atol=1e-9)


def test_predict_moves_by_velocity_times_dt_and_noise_grows_with_dt() -> None:
    mean = np.array([[100.0, 50.0, 20.0, 40.0, 10.0, -5.0, 0.0, 0.0]])
    cov = np.broadcast_to(np.eye(8), (1, 8, 8)).copy()
    m1, c1 = kf.predict(mean, cov, 0.5, NOISE)
    np.testing.assert_allclose(m1[0, :4], [105.0, 47.5, 20.0, 40.0])
    # Two half-second steps give the same process noise on the velocity as one second step.
    m2, c2 = kf.predict(*kf.predict(mean, cov, 0.5, NOISE), 0.5, NOISE)
    m3, c3 = kf.predict(mean, cov, 1.0, NOISE)
    np.testing.assert_allclose(m2, m3)
    np.testing.assert_allclose(np.diagonal(c2[0])[4:], np.diagonal(c3[0])[4:])
    assert (np.diagonal(c3[0]) > np.diagonal(c1[0])).all()


def test_zero_dt_and_bad_dt() -> None:
    mean, cov = kf.initiate(np.array([[10.0, 10.0, 4.0, 8.0]]), NOISE)
    m, c = kf.predict(mean, cov, 0.0, NOISE)
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(c, cov)
    with pytest.raises(ValueError, match="dt"):
        kf.predict(mean, cov, -0.1, NOISE)
    with pytest.raises(ValueError, match="dt"):
        kf.predict(mean, cov, np.nan, NOISE)


def test_zero_size_box_keeps_positive_definite_covariance() -> None:
    mean, cov = kf.initiate(np.array([[10.0, 10.0, 0.0, 0.0]]), NOISE)
    mean, cov = kf.predict(mean, cov, 0.1, NOISE)
    mean, cov = kf.update(mean, cov, np.array([[10.0, 10.0, 0.0, 0.0]]), NOISE)
    assert np.isfinite(mean).all()
    assert (np.linalg.eigvalsh(cov[0]) > 0).all()


def test_update_count_mismatch_is_an_error() -> None:
    mean, cov = kf.initiate(_random_boxes(np.random.default_rng(1), 2), NOISE)
    with pytest.raises(ValueError, match="2 tracks but 1 boxes"):
        kf.update(mean, cov, np.zeros((1, 4)), NOISE)


def test_noise_bounds_are_checked() -> None:
    with pytest.raises(ValueError, match="meas_pos"):
        kf.KalmanNoise(meas_pos=0.0)
    with pytest.raises(ValueError, match="proc_vel"):
        kf.KalmanNoise(proc_vel=float("nan"))


def test_mahalanobis_matches_direct_formula() -> None:
    rng = np.random.default_rng(2)
    mean, cov = kf.initiate(_random_boxes(rng, 3), NOISE)
    mean, cov = kf.predict(mean, cov, 0.2, NOISE)
    z = _random_boxes(rng, 4)
    d2 = kf.mahalanobis_sq(mean, cov, z, NOISE)
    proj, s = kf.project(mean, cov, NOISE)
    for i in range(3):
        for j in range(4):
            diff = z[j] - proj[i]
            assert d2[i, j] == pytest.approx(diff @ np.linalg.solve(s[i], diff), rel=1e-9)


def test_batched_rts_smoother_equals_filterpy() -> None:
    rng = np.random.default_rng(3)
    b, t = 3, 30
    times = np.cumsum(rng.uniform(0.03, 0.3, (b, t)), axis=1)
    truth = _random_boxes(rng, b)[:, None, :] + np.cumsum(rng.normal(0, 2, (b, t, 4)), axis=1)
    truth[..., 2:] = np.abs(truth[..., 2:]) + 5
    observed = rng.random((b, t)) < 0.6
    observed[:, 0] = [True, False, True]  # sequence 1 starts late: NaN before its first box
    observed[1, :4] = False
    observed[1, 4] = True
    z = np.where(observed[..., None], truth + rng.normal(0, 1, truth.shape), np.nan)
    means, covs, fs, qs = kf.filter_sequences(z, observed, times, NOISE)
    xs, ps = kf.rts_smooth(means, covs, fs, qs)
    for i in range(b):
        start = int(np.flatnonzero(observed[i])[0])
        assert np.isnan(means[i, :start]).all()
        # The forward pass against filterpy's KalmanFilter.
        ref = kf.ReferenceFilter(z[i, start], NOISE)
        ref_means, ref_covs = [ref.mean], [ref.cov]
        for k in range(start + 1, t):
            ref.predict(float(times[i, k] - times[i, k - 1]))
            if observed[i, k]:
                ref.update(z[i, k])
            ref_means.append(ref.mean)
            ref_covs.append(ref.cov)
        np.testing.assert_allclose(means[i, start:], ref_means, atol=1e-9, rtol=0)
        np.testing.assert_allclose(covs[i, start:], ref_covs, atol=1e-9, rtol=0)
        # The backward pass against filterpy's rts_smoother, whose Fs[k] / Qs[k] lead from
        # frame k to k + 1 (ours lead into frame k: shift by one).
        eye, zero = np.eye(8)[None], np.zeros((1, 8, 8))
        rx, rp, _, _ = rts_smoother(
            means[i, start:].copy(),
            covs[i, start:].copy(),
            np.concatenate([fs[i, start + 1 :], eye]),
            np.concatenate([qs[i, start + 1 :], zero]),
        )
        np.testing.assert_allclose(xs[i, start:], rx, atol=1e-9, rtol=0)
        np.testing.assert_allclose(ps[i, start:], rp, atol=1e-9, rtol=0)


def test_factored_filter_equals_filterpy_and_full_form() -> None:
    rng = np.random.default_rng(4)
    n = 5
    boxes = _random_boxes(rng, n)
    mean, cov = kf.initiate_factored(boxes, NOISE)
    fmean, fcov = kf.initiate(boxes, NOISE)
    refs = [kf.ReferenceFilter(b, NOISE) for b in boxes]
    for _ in range(30):
        dt = float(rng.uniform(0.0, 0.4))  # irregular frame times, one dt per frame
        mean, cov = kf.predict_factored(mean, cov, dt, NOISE)
        fmean, fcov = kf.predict(fmean, fcov, dt, NOISE)
        for r in refs:
            r.predict(dt)
        hit = rng.random(n) < 0.6
        z = boxes[hit] + rng.normal(0, 4, (hit.sum(), 4))
        mean[hit], cov[hit] = kf.update_factored(mean[hit], cov[hit], z, NOISE)
        fmean[hit], fcov[hit] = kf.update(fmean[hit], fcov[hit], z, NOISE)
        for r, zz in zip([r for r, h in zip(refs, hit) if h], z):
            r.update(zz)
        np.testing.assert_allclose(mean, [r.mean for r in refs], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            kf.full_covariance(cov), [r.cov for r in refs], rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(fmean, mean, rtol=0, atol=1e-9)
    assert (kf.position_std(cov) > 0).all()
    with pytest.raises(ValueError, match="dt"):
        kf.predict_factored(mean, cov, -1.0, NOISE)


def test_unchecked_steps_equal_the_checked_ones() -> None:
    # The tracker's hot path skips the checks, not the arithmetic: bit-identical results.
    rng = np.random.default_rng(9)
    boxes = _random_boxes(rng, 6)
    mean, cov = kf.initiate_factored(boxes, NOISE)
    for dt in (0.0, 1 / 30, 0.25):
        a = kf.predict_factored(mean, cov, dt, NOISE)
        b = kf.predict_factored_unchecked(mean, cov, dt, NOISE)
        assert all(np.array_equal(x, y) for x, y in zip(a, b))
        mean, cov = a
        z = boxes + rng.normal(0, 3, boxes.shape)
        a = kf.update_factored(mean, cov, z, NOISE)
        b = kf.update_factored_unchecked(mean, cov, z, NOISE)
        assert all(np.array_equal(x, y) for x, y in zip(a, b))
        # a column slice of a wider table (how the tracker passes its detections)
        table = np.zeros((6, 7))
        table[:, 3:] = z
        c = kf.update_factored_unchecked(mean, cov, table[:, 3:], NOISE)
        assert all(np.array_equal(x, y) for x, y in zip(a, c))
        mean, cov = a

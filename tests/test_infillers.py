"""Gap fillers on known gaps: linear interpolation / extrapolation and Kalman + RTS."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import rts_smoother

from trackfuse import kalman as kf
from trackfuse.fill.base import InfillBatch
from trackfuse.fill.classic import KalmanInfiller, LinearInfiller
from trackfuse.fill.registry import make_infiller


def _batch(layouts: np.ndarray, mask: np.ndarray, times: np.ndarray, valid=None) -> InfillBatch:
    valid = np.ones(mask.shape, bool) if valid is None else valid
    hidden_nan = np.where(mask[..., None], layouts, np.nan)  # hidden values must not be read
    return InfillBatch(hidden_nan, mask, times, valid)


def _line(t: np.ndarray, depth: bool = True) -> np.ndarray:
    """(T, 5) a box moving at (30, -10) px/s, growing 2 px/s, depth 4 m + 0.5 m/s."""
    lay = np.column_stack([100 + 30 * t, 200 - 10 * t, 40 + 2 * t, 90 + 2 * t, 4 + 0.5 * t])
    if not depth:
        lay[:, 4] = np.nan
    return lay


def test_linear_fills_a_gap_exactly_on_a_straight_path_with_irregular_times() -> None:
    t = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.05, 0.2, 19)])
    truth = _line(t)
    mask = np.ones(20, bool)
    mask[5:12] = False  # the gap
    out = LinearInfiller(max_gap_s=10.0).fill(_batch(truth[None], mask[None], t[None])).layouts[0]
    np.testing.assert_allclose(out, truth, atol=1e-9)


def test_linear_leaves_gaps_longer_than_max_gap_and_ends_unfilled() -> None:
    t = np.arange(30) / 10.0
    truth = _line(t)
    mask = np.zeros(30, bool)
    mask[[2, 3, 8, 25, 26]] = True  # gaps: 4-7 (0.5 s between obs) and 9-24 (1.7 s)
    out = LinearInfiller(max_gap_s=1.0).fill(_batch(truth[None], mask[None], t[None])).layouts[0]
    np.testing.assert_allclose(out[4:8], truth[4:8], atol=1e-9)  # short gap filled
    assert np.isnan(out[9:25]).all()  # too long: left NaN
    assert np.isnan(out[:2]).all() and np.isnan(out[27:]).all()  # no extrapolation by default
    np.testing.assert_array_equal(out[mask], truth[mask])  # observed frames kept


def test_linear_extrapolation_continues_the_end_velocity_within_reach() -> None:
    t = np.arange(20) / 10.0
    truth = _line(t)
    mask = np.zeros(20, bool)
    mask[5:10] = True
    inf = LinearInfiller(max_gap_s=1.0, extrapolate=True, max_extrapolate_s=0.5)
    out = inf.fill(_batch(truth[None], mask[None], t[None])).layouts[0]
    # Centres continue the straight line; sizes are held at the end value.
    np.testing.assert_allclose(out[10:15, :2], truth[10:15, :2], atol=1e-9)
    np.testing.assert_allclose(out[10:15, 2:4], np.broadcast_to(truth[9, 2:4], (5, 2)))
    np.testing.assert_allclose(out[0:5, :2], truth[0:5, :2], atol=1e-9)
    assert np.isnan(out[15:, :4]).all()  # past max_extrapolate_s


def test_depth_interpolates_from_neighbours_that_have_one() -> None:
    t = np.arange(10) / 10.0
    truth = _line(t)
    truth[0, 4] = np.nan  # the first observation has no depth
    mask = np.zeros(10, bool)
    mask[[0, 2, 8]] = True
    out = LinearInfiller(max_gap_s=5.0).fill(_batch(truth[None], mask[None], t[None])).layouts[0]
    assert out[1, 4] == pytest.approx(truth[2, 4])  # only the later neighbour has a depth
    np.testing.assert_allclose(out[3:8, 4], truth[3:8, 4], atol=1e-9)
    nodepth = _line(t, depth=False)
    out = LinearInfiller(max_gap_s=5.0).fill(_batch(nodepth[None], mask[None], t[None])).layouts[0]
    assert np.isnan(out[:, 4]).all() and np.isfinite(out[1, :4]).all()


def test_batch_of_windows_with_padding_and_an_empty_window() -> None:
    t = np.arange(12) / 10.0
    lay = np.stack([_line(t), _line(t) + 50, _line(t)])
    mask = np.zeros((3, 12), bool)
    mask[0, [0, 11]] = True
    mask[1, [0, 6]] = True
    valid = np.ones((3, 12), bool)
    valid[1, 7:] = False  # window 1 is 7 frames long
    times = np.broadcast_to(t, (3, 12)).copy()
    times[1, 7:] = t[6]
    # window 2 has no observation at all: nothing to anchor it, stays NaN
    for inf in (LinearInfiller(max_gap_s=5.0), KalmanInfiller(max_gap_s=5.0)):
        out = inf.fill(_batch(lay, mask, times, valid)).layouts
        np.testing.assert_allclose(
            out[0, :, :2], lay[0, :, :2], atol=1e-6 if inf.name == "linear" else 2.0
        )
        np.testing.assert_allclose(
            out[1, :7, :2], lay[1, :7, :2], atol=1e-6 if inf.name == "linear" else 2.0
        )
        assert np.isnan(out[1, 7:]).all() and np.isnan(out[2]).all()


def test_kalman_infiller_equals_filterpy_rts_on_a_window() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.05, 0.15, 25))
    truth = _line(t)
    noisy = truth + np.r_[rng.normal(0, 1.0, 4), 0.0]
    mask = np.ones(25, bool)
    mask[8:15] = False
    noise = kf.KalmanNoise()
    res = KalmanInfiller(max_gap_s=5.0, noise=noise).fill(_batch(noisy[None], mask[None], t[None]))
    out, spread = res.layouts[0], res.spread[0]
    # Reference: filterpy KalmanFilter forward (ReferenceFilter), filterpy rts_smoother back.
    ref = kf.ReferenceFilter(noisy[0, :4], noise)
    xs, ps, fs, qs = [ref.mean], [ref.cov], [], []
    for k in range(1, 25):
        dt = float(t[k] - t[k - 1])
        fs.append(kf.transition_matrix([dt])[0])
        qs.append(kf.process_noise(ref.mean[None], [dt], noise)[0])
        ref.predict(dt)
        if mask[k]:
            ref.update(noisy[k, :4])
        xs.append(ref.mean)
        ps.append(ref.cov)
    fs.append(np.eye(8))
    qs.append(np.zeros((8, 8)))
    sx, sp, _, _ = rts_smoother(np.array(xs), np.array(ps), np.array(fs), np.array(qs))
    np.testing.assert_allclose(out[8:15, :4], sx[8:15, :4], atol=1e-9)
    np.testing.assert_allclose(
        spread[8:15, :4], np.sqrt(np.diagonal(sp, axis1=1, axis2=2)[8:15, :4]), atol=1e-9
    )
    np.testing.assert_array_equal(out[mask], noisy[mask])  # observed frames kept
    assert (spread[mask] == 0).all()
    # The spread is largest in the middle of the gap.
    assert spread[11, 0] > spread[8, 0] and spread[11, 0] > spread[14, 0]
    # And the smoothed path is close to the truth.
    np.testing.assert_allclose(out[8:15, :2], truth[8:15, :2], atol=3.0)


def test_bounds_and_factory() -> None:
    with pytest.raises(ValueError, match="max_gap_s"):
        LinearInfiller(max_gap_s=-1.0)
    with pytest.raises(ValueError, match="max_gap_s"):
        KalmanInfiller(max_gap_s=float("nan"))
    assert make_infiller("none") is None
    assert isinstance(make_infiller("linear", max_gap_s=2.0), LinearInfiller)
    assert make_infiller("kalman").name == "kalman"
    with pytest.raises(ValueError, match="unknown infiller"):
        make_infiller("cubic")

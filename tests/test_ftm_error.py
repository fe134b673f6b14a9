"""The FTM error model fitted to real Android readings (trackfuse.sim.ftm_error)."""

from pathlib import Path

import numpy as np
import pytest

from trackfuse.sim.ftm_error import (
    FTM_MODELS,
    DepthErrorConfig,
    FtmErrorConfig,
    fit_real_ftm,
    ftm_error,
    ftm_model,
    noisy_depth,
    with_ftm_error,
)

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-ftm"


def test_models_named_and_unknown_refused():
    assert {"calibrated-iid", "correlated", "uncalibrated-correlated"} <= set(FTM_MODELS)
    with pytest.raises(KeyError, match="known"):
        ftm_model("nope")
    with pytest.raises(ValueError, match="offset_m"):
        FtmErrorConfig(offset_m=(3.0, 1.0))


def test_uncalibrated_offset_and_correlation():
    rng = np.random.default_rng(0)
    t = np.arange(0, 600, 0.1)
    e = ftm_error(t, np.full(len(t), 10.0), rng, ftm_model("uncalibrated-correlated"))
    assert 1.5 <= e.offset_m <= 2.5
    m = e.multipath
    lag1 = np.corrcoef(m[:-1], m[1:])[0, 1]
    assert 0.88 < lag1 < 0.97  # exp(-0.1 / 1.4) = 0.93
    assert abs(np.std(m) - 0.5) < 0.15
    assert abs(np.median(e.range_m) - (10 + e.offset_m)) < 0.5
    # reported std is about 2.5 x the white noise, not the real error
    assert 0.45 < np.median(e.std_m) < 0.75
    assert 0.8 < e.keep.mean() < 1.0
    assert (e.range_m >= 0).all()


def test_iid_model_white_only():
    rng = np.random.default_rng(1)
    t = np.arange(0, 300, 0.2)
    e = ftm_error(t, np.full(len(t), 5.0), rng, ftm_model("calibrated-iid"))
    r = e.range_m - 5.0
    mad = 1.4826 * np.median(np.abs(r - np.median(r)))
    assert abs(mad - 0.25) < 0.05
    assert e.offset_m == 0.0 and not e.nlos.any()
    assert 0.0 < (np.abs(e.outlier) > 0).mean() < 0.03


def test_blocked_raises_nlos():
    t = np.arange(0, 600, 0.3)
    cfg = ftm_model("correlated")
    a = ftm_error(t, np.full(len(t), 8.0), np.random.default_rng(2), cfg)
    b = ftm_error(
        t, np.full(len(t), 8.0), np.random.default_rng(2), cfg, blocked=np.ones(len(t), bool)
    )
    assert (b.nlos > 0).mean() > (a.nlos > 0).mean()


def test_with_ftm_error_replaces_readings():
    from trackfuse.sim.sensors import SensorConfig, synthesize_phone

    t = np.arange(0, 30, 0.1)
    xy = np.stack([np.linspace(-3, 3, len(t)), np.full(len(t), 10.0)], -1)
    cfg = SensorConfig(
        ftm_model="legacy",  # with zero noise: exact ranges for with_ftm_error to replace
        ftm_sigma_m=0.0,
        ftm_nlos_prob=0.0,
        ftm_dropout_prob=0.0,
        ftm_outage_prob=0.0,
    )
    sig = synthesize_phone(t, xy, np.zeros(2), np.random.default_rng(3), cfg)
    out = with_ftm_error(sig, np.random.default_rng(4), ftm_model("uncalibrated-correlated"))
    assert len(out.wifi_t) == len(out.ftm_range) == len(out.true_range) == len(out.rssi)
    assert len(out.wifi_t) <= len(sig.wifi_t)
    assert 1.0 < np.median(out.ftm_range - out.true_range) < 3.0


def test_noisy_depth_grows_with_distance():
    rng = np.random.default_rng(5)
    near = noisy_depth(np.full(4000, 5.0), rng, DepthErrorConfig())
    far = noisy_depth(np.full(4000, 40.0), rng, DepthErrorConfig())
    assert np.std(np.log(far)) > 2 * np.std(np.log(near))
    assert np.isnan(noisy_depth(np.array([np.nan]), rng)).all()


@pytest.mark.skipif(not REAL.is_dir(), reason="shared/data/real-ftm absent")
def test_fitted_numbers_match_docstring():
    f = fit_real_ftm(REAL)
    assert 0.18 < f["white_std_m"] < 0.3
    assert 0.005 < f["outlier_prob"] < 0.02
    assert 2.0 < f["reported_std_ratio"] < 3.2
    offs = [v for k, v in f.items() if k.startswith("offset_")]
    assert len(offs) == 2 and all(1.7 < o < 2.5 for o in offs)

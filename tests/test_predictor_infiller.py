"""Trained predictors and baselines behind the Infiller interface."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trackfuse.fill.base import InfillBatch, Infiller
from trackfuse.predictor.checkpoint import load_checkpoint
from trackfuse.predictor.infiller import LTrajDiffInfiller, PredictorInfiller
from trackfuse.predictor.train import TrainConfig, train
from trackfuse.predictor.windows import synthetic_windows

TINY = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_enc_layers": 1, "n_dec_layers": 1,
        "diffusion_steps": 50}  # fmt: skip
TINY_BASE = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_layers": 1}
MODELS = ("ltrajdiff", "mid", "lstm", "transformer", "unet", "xtranslator", "hivt")


@pytest.fixture(scope="module")
def windows():
    return synthetic_windows(4, seed=5, frames=80)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, windows):
    torch.set_num_threads(1)
    tr, va = synthetic_windows(4, seed=1, frames=70), synthetic_windows(2, seed=2, frames=60)
    d = tmp_path_factory.mktemp("ck")
    out = {}
    for name in MODELS:
        ov = TINY if name in ("ltrajdiff", "mid") else TINY_BASE
        out[name] = d / f"{name}.pt"
        train(
            name,
            tr,
            va,
            model_overrides=ov,
            cfg=TrainConfig(epochs=1, batch_size=16),
            out=out[name],
            progress=False,
        )
    out["novisual"] = d / "novisual.pt"
    train("ltrajdiff", tr, va, model_overrides={**TINY, "use_visual": False}, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out["novisual"], progress=False)  # fmt: skip
    return out


def _batch(w, mask, phone=True) -> InfillBatch:  # noqa: ANN001
    return InfillBatch(w.layouts, mask, w.times, np.ones_like(mask), w.phone if phone else None)


def _gap_mask(n: int, t: int = 50) -> np.ndarray:
    m = np.ones((n, t), bool)
    m[:, 15:35] = False
    return m


@pytest.mark.parametrize("name", MODELS)
def test_every_model_fills_through_the_infiller_interface(name, checkpoints, windows) -> None:
    filler = PredictorInfiller(checkpoints[name], steps=5)
    assert isinstance(filler, Infiller)
    m = _gap_mask(len(windows))
    res = filler.fill(_batch(windows, m))
    assert res.layouts.shape == windows.layouts.shape
    assert np.isfinite(res.layouts).all()
    np.testing.assert_array_equal(res.layouts[m], windows.layouts[m])  # seen frames as given
    assert (res.layouts[..., 2:] > 0).all()
    again = filler.fill(_batch(windows, m))
    np.testing.assert_array_equal(again.layouts, res.layouts)  # seeded: the same every call


def test_samples_give_mean_and_spread(checkpoints, windows) -> None:
    m = _gap_mask(len(windows))
    res = PredictorInfiller(checkpoints["ltrajdiff"], steps=5, samples=4, eta=1.0).fill(
        _batch(windows, m)
    )
    assert res.spread is not None and res.spread.shape == windows.layouts.shape
    assert np.all(res.spread[m] == 0)
    assert (res.spread[~m] > 0).mean() > 0.8  # (an untrained model clips some samples alike)
    one = PredictorInfiller(checkpoints["ltrajdiff"], steps=5).fill(_batch(windows, m))
    assert one.spread is None
    assert PredictorInfiller(checkpoints["unet"], samples=3).fill(_batch(windows, m)).spread is None


def test_edge_cases(checkpoints, windows) -> None:
    filler = LTrajDiffInfiller(checkpoints["ltrajdiff"], steps=5)
    n = len(windows)
    m = _gap_mask(n)
    m[0] = False  # a window with no seen frame: NaN (documented)
    phone = windows.phone.copy()
    phone[1] = np.nan  # a phone that reported nothing
    res = filler.fill(InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), phone))
    assert np.isnan(res.layouts[0]).all()
    assert np.isfinite(res.layouts[1:]).all()
    assert np.isfinite(filler.fill(_batch(windows, _gap_mask(n), phone=False)).layouts).all()
    # the w/o-visual model needs no seen frame
    blind = PredictorInfiller(checkpoints["novisual"], steps=5).fill(_batch(windows, m))
    assert np.isfinite(blind.layouts).all()
    # a seen box with unknown depth keeps its box, gets a predicted depth
    lay = windows.layouts.copy()
    lay[:, 3, 4] = np.nan
    res = filler.fill(
        InfillBatch(lay, _gap_mask(n), windows.times, np.ones((n, 50), bool), windows.phone)
    )
    np.testing.assert_array_equal(res.layouts[:, 3, :4], windows.layouts[:, 3, :4])
    assert np.isfinite(res.layouts[:, 3, 4]).all()
    with pytest.raises(ValueError, match="not an LTrajDiff checkpoint"):
        LTrajDiffInfiller(checkpoints["unet"])


def test_short_long_padded_and_wrong_inputs(checkpoints, windows) -> None:
    filler = PredictorInfiller(checkpoints["ltrajdiff"], steps=5)
    w = windows
    m = _gap_mask(len(w))[:, :30]
    short = filler.fill(
        InfillBatch(w.layouts[:, :30], m, w.times[:, :30], np.ones_like(m), w.phone[:, :30])
    )
    assert short.layouts.shape == (len(w), 30, 5) and np.isfinite(short.layouts).all()
    valid = np.ones((len(w), 50), bool)
    valid[:, 45:] = False  # padding frames come back NaN
    res = filler.fill(InfillBatch(w.layouts, _gap_mask(len(w)), w.times, valid, w.phone))
    assert np.isnan(res.layouts[:, 45:]).all() and np.isfinite(res.layouts[:, :45]).all()
    long = np.concatenate([w.layouts, w.layouts], axis=1)
    t_long = np.concatenate([w.times, w.times + 5], axis=1)
    with pytest.raises(ValueError, match="longer than the model's 50"):
        filler.fill(
            InfillBatch(long, np.ones(long.shape[:2], bool), t_long, np.ones(long.shape[:2], bool))
        )
    # 30 Hz windows are resampled onto the model's 10 Hz grid and back
    m30 = _gap_mask(len(w))
    ones = np.ones((len(w), 50), bool)
    r30 = filler.fill(InfillBatch(w.layouts, m30, w.times / 3, ones, w.phone))
    assert np.isfinite(r30.layouts).all()
    np.testing.assert_array_equal(r30.layouts[m30], w.layouts[m30])
    # a 3.3 Hz window spans 148 model frames: refused
    with pytest.raises(ValueError, match="span 148 frames at the model's 10 Hz"):
        filler.fill(InfillBatch(w.layouts, m30, w.times * 3, ones))
    with pytest.raises(ValueError, match="trained on 22"):
        filler.fill(InfillBatch(w.layouts, _gap_mask(len(w)), w.times, valid, w.phone[:, :, :7]))


def test_checkpoint_of_another_channel_set(tmp_path) -> None:
    from trackfuse.channels import IMU_CHANNELS

    tr = synthetic_windows(3, seed=1, frames=60, channels=IMU_CHANNELS)
    va = synthetic_windows(2, seed=2, frames=60, channels=IMU_CHANNELS)
    out = tmp_path / "imu.pt"
    train(
        "ltrajdiff",
        tr,
        va,
        model_overrides=TINY,
        cfg=TrainConfig(epochs=1, batch_size=16),
        out=out,
        progress=False,
    )
    filler = PredictorInfiller(out, steps=3)
    full = synthetic_windows(2, seed=4, frames=60)  # all 22 channels: narrowed to the 19 IMU ones
    m = _gap_mask(len(full))
    res = filler.fill(_batch(full, m))
    narrowed = filler.fill(
        InfillBatch(full.layouts, m, full.times, np.ones_like(m), full.phone[:, :, :19])
    )
    np.testing.assert_allclose(res.layouts, narrowed.layouts)
    assert load_checkpoint(out).normalizer.channels == IMU_CHANNELS


def test_shipped_default_checkpoint_loads_and_fills(windows) -> None:
    from trackfuse.predictor.checkpoint import DEFAULT_WEIGHTS
    from trackfuse.predictor.infiller import PredictorInfiller

    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip(
            f"no shipped checkpoint at {DEFAULT_WEIGHTS} (python -m trackfuse.experiments.make_default)"
        )
    from trackfuse.geometry import CameraModel

    # the camera of the synthetic people (the shipped model's residual base is the PDR fill)
    cam = CameraModel(900.0, 900.0, 640.0, 324.0, height_m=1.45, pitch_deg=0.0)
    filler = PredictorInfiller(None, camera=cam)
    assert filler.name == "ltrajdiff" and filler.ckpt.window.length == 50
    assert DEFAULT_WEIGHTS.stat().st_size < 8 * 2**20  # a few MB
    m = _gap_mask(len(windows))
    res = filler.fill(_batch(windows, m))
    assert np.isfinite(res.layouts).all()
    np.testing.assert_array_equal(res.layouts[m], windows.layouts[m])


@pytest.mark.parametrize("extrapolation", ["constant", "velocity"])
def test_residual_zero_model_fills_like_linear_interpolation(windows, extrapolation) -> None:
    """With the residual on, an untrained model whose denoiser outputs 0 samples r = 0: the
    filler returns the base, i.e. linear interpolation between seen frames (in pixels and
    metres; the normalisation is affine) and, with "velocity", the centre extrapolated as
    LinearInfiller does (the base also extrapolates w, h and depth; LinearInfiller holds them)."""
    from trackfuse.fill.classic import LinearInfiller
    from trackfuse.predictor.checkpoint import Checkpoint
    from trackfuse.predictor.model import LTrajDiff, LTrajDiffConfig
    from trackfuse.predictor.normalize import Normalizer
    from trackfuse.predictor.windows import WindowConfig

    torch.manual_seed(0)
    cfg = LTrajDiffConfig(**TINY, base_extrapolation=extrapolation, base_max_offset=100.0,
                          base_kind="internal")  # fmt: skip
    model = LTrajDiff(cfg)
    torch.nn.init.zeros_(model.denoiser.fc_out.weight)
    torch.nn.init.zeros_(model.denoiser.fc_out.bias)
    ckpt = Checkpoint("ltrajdiff", model.eval(), cfg, Normalizer.fit(windows), WindowConfig(),
                      {}, None)  # fmt: skip
    m = _gap_mask(len(windows))
    m[:, 42:] = False  # and a hidden tail
    batch = _batch(windows, m)
    got = PredictorInfiller(ckpt, steps=5).fill(batch).layouts
    lin = LinearInfiller(max_gap_s=1e6, extrapolate=True, max_extrapolate_s=1e6).fill(batch).layouts
    inner = ~m[0] & (np.arange(50) < 42)
    np.testing.assert_allclose(got[:, inner], lin[:, inner], rtol=0, atol=1e-3)
    tail = ~m[0] & ~inner
    if extrapolation == "velocity":  # linear continues the centre's velocity (holds w, h, d)
        np.testing.assert_allclose(got[:, tail, :2], lin[:, tail, :2], rtol=0, atol=1e-3)
    else:  # constant beyond the last seen frame
        np.testing.assert_allclose(got[:, tail], np.repeat(got[:, 41:42], tail.sum(), axis=1))

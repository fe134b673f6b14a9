"""LTrajDiff with the phone-dead-reckoning residual base (config base_kind="pdr")."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from trackfuse.fill.base import InfillBatch
from trackfuse.geometry import CameraModel
from trackfuse.predictor.checkpoint import (
    Checkpoint,
    load_checkpoint,
    make_config,
    read_payload,
    save_checkpoint,
)
from trackfuse.predictor.infiller import PredictorInfiller
from trackfuse.predictor.model import LTrajDiff, mid_config
from trackfuse.predictor.normalize import Normalizer
from trackfuse.predictor.pdr_base import PDR_COMPONENTS, full_phone, pdr_base_raw
from trackfuse.predictor.train import TrainConfig, train
from trackfuse.predictor.windows import WindowConfig, Windows, synthetic_windows

TINY = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_enc_layers": 1, "n_dec_layers": 1,
        "diffusion_steps": 50}  # fmt: skip
# the pinhole camera of the synthetic people (windows._synthetic_people): fx 900, the foot
# point 1.45 m below the camera, horizon at 0.45 of the image height
SYN_CAM = CameraModel(900.0, 900.0, 640.0, 324.0, height_m=1.45, pitch_deg=0.0)


def _with_camera(w: Windows, cam: CameraModel | None = SYN_CAM) -> Windows:
    return Windows(w.layouts, w.camera, w.phone, w.times, w.scene, w.person, w.start, w.scenes,
                   w.channels, w.image_size, (cam,) * len(w.scenes))  # fmt: skip


def _gap_mask(n: int, t: int = 50) -> np.ndarray:
    m = np.ones((n, t), bool)
    m[:, 12:30] = False
    m[:, 42:] = False
    return m


def _checkpoint(windows: Windows, **overrides) -> Checkpoint:  # noqa: ANN003
    torch.manual_seed(0)
    cfg = make_config("ltrajdiff", **{**TINY, "length": windows.length,
                                      "phone_dim": len(windows.channels), **overrides})  # fmt: skip
    model = LTrajDiff(cfg).eval()
    norm = Normalizer.fit(windows)
    return Checkpoint("ltrajdiff", model, cfg, norm, WindowConfig(), {}, None)


def _zero_network(ckpt: Checkpoint) -> None:
    """The denoiser predicts y_0 = 0: the sample is the base itself."""
    ckpt.model.denoiser.bind = lambda memory: lambda y, k: torch.zeros_like(y)


def _internal(ck: Checkpoint, windows: Windows, m: np.ndarray) -> np.ndarray:
    """The internal base (the model's residual_base) in pixels / metres."""
    norm = ck.normalizer
    lay = torch.as_tensor(np.where(m[..., None], windows.layouts, 0.0), dtype=torch.float32)
    mask = torch.as_tensor(m)
    prep = norm.prepare(lay, mask, torch.zeros(*m.shape, len(norm.channels)))
    return norm.output(ck.model.base(torch.nan_to_num(prep.x), mask), prep).numpy()


@pytest.fixture(scope="module")
def windows() -> Windows:
    return _with_camera(synthetic_windows(3, seed=5, frames=80))


def test_pdr_base_is_the_pdr_fill_when_the_network_outputs_zero(windows):
    torch.set_num_threads(1)
    ck = _checkpoint(windows, base_kind="pdr")
    _zero_network(ck)
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    out = PredictorInfiller(ck, camera=SYN_CAM).fill(batch).layouts
    pdr = pdr_base_raw(windows.layouts, m, windows.times, full_phone(windows.phone, windows.channels),
                       [SYN_CAM] * len(windows))  # fmt: skip
    hidden = ~m
    pos = list(PDR_COMPONENTS)  # cx, cy, h from the PDR fill; w and depth internal
    assert np.isfinite(pdr[hidden][:, pos]).all()
    assert np.isnan(pdr[..., [2, 4]]).all()
    np.testing.assert_allclose(out[hidden][:, pos], pdr[hidden][:, pos], rtol=1e-4, atol=1e-2)
    full = pdr_base_raw(windows.layouts, m, windows.times, full_phone(windows.phone, windows.channels),
                        [SYN_CAM] * len(windows), components=None)  # fmt: skip
    np.testing.assert_array_equal(full[..., pos], pdr[..., pos])
    internal = _internal(ck, windows, m)
    np.testing.assert_allclose(
        out[hidden][:, [2, 4]], internal[hidden][:, [2, 4]], rtol=1e-5, atol=1e-3
    )
    np.testing.assert_array_equal(out[m], windows.layouts[m])  # seen frames as given
    # and the per-window camera path gives the same
    out2 = PredictorInfiller(ck).fill_with_cameras(batch, windows.row_cameras()).layouts
    np.testing.assert_allclose(out2, out, rtol=1e-6, atol=1e-4)


def test_missing_camera_falls_back_to_internal_base_with_one_warning(windows):
    torch.set_num_threads(1)
    ck = _checkpoint(windows, base_kind="pdr")
    _zero_network(ck)
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    filler = PredictorInfiller(ck)  # no camera
    with pytest.warns(UserWarning, match="camera"):
        out = filler.fill(batch).layouts
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = filler.fill(batch).layouts  # warns once per filler
    np.testing.assert_array_equal(again, out)
    internal = _internal(ck, windows, m)
    np.testing.assert_allclose(out[~m], internal[~m], rtol=1e-5, atol=1e-3)
    # a window without camera in a per-window call also uses the internal base (no warning)
    cams = [SYN_CAM, None, SYN_CAM][: len(windows)] + [SYN_CAM] * (len(windows) - 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mixed = PredictorInfiller(ck).fill_with_cameras(batch, cams).layouts
    np.testing.assert_allclose(mixed[1][~m[1]], internal[1][~m[1]], rtol=1e-5, atol=1e-3)


def test_internal_base_checkpoint_round_trips_and_needs_no_camera(tmp_path, windows):
    torch.set_num_threads(1)
    ck = _checkpoint(windows, base_kind="internal", size_scale_px=0.0)  # the old formulation
    path = save_checkpoint(tmp_path / "old.pt", name="ltrajdiff", model=ck.model,
                           normalizer=ck.normalizer, window=ck.window)  # fmt: skip
    loaded = load_checkpoint(path)
    assert loaded.config.base_kind == "internal" and not loaded.model.pdr_base
    assert make_config("ltrajdiff").base_kind == "pdr"  # the default of new models
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no camera warning for an internal-base checkpoint
        a = PredictorInfiller(loaded, camera=SYN_CAM).fill(batch).layouts
        b = PredictorInfiller(loaded).fill(batch).layouts
        c = PredictorInfiller(ck).fill(batch).layouts
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_pdr_checkpoint_round_trips(tmp_path, windows):
    torch.set_num_threads(1)
    tr = _with_camera(synthetic_windows(4, seed=1, frames=70))
    va = _with_camera(synthetic_windows(2, seed=2, frames=60))
    out = tmp_path / "pdr.pt"
    res = train("ltrajdiff", tr, va, model_overrides={**TINY, "base_kind": "pdr"},
                cfg=TrainConfig(epochs=1, batch_size=16), out=out, progress=False)  # fmt: skip
    assert "pdr_base_seconds" in res.history[0]
    ck = load_checkpoint(out)
    assert ck.config.base_kind == "pdr" and ck.model.pdr_base
    assert read_payload(out)["config"]["base_kind"] == "pdr"
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    a = PredictorInfiller(ck, camera=SYN_CAM, seed=3).fill(batch).layouts
    b = PredictorInfiller(load_checkpoint(out), camera=SYN_CAM, seed=3).fill(batch).layouts
    np.testing.assert_array_equal(a, b)
    assert np.isfinite(a).all()
    # the trained weights are the ones in the returned model
    sd = res.model.state_dict()
    assert all(torch.equal(sd[k], v) for k, v in ck.model.state_dict().items())


def test_ablations_without_boxes_or_phone_use_the_internal_base(windows):
    for ov in ({"use_mobile": False}, {"use_visual": False}, {"residual": False}):
        ck = _checkpoint(windows, base_kind="pdr", **ov)
        assert not ck.model.pdr_base
    assert LTrajDiff(mid_config(**TINY, base_kind="pdr")).pdr_base
    with pytest.raises(ValueError, match="base_kind"):
        make_config("ltrajdiff", base_kind="phone")


def test_zero_start_is_deterministic(windows):
    torch.set_num_threads(1)
    # a randomly started output layer, so that noise samples differ (a zero-started
    # untrained network returns its base whatever the noise)
    ck = _checkpoint(windows, base_kind="pdr", zero_init_out=False)
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    a = PredictorInfiller(ck, camera=SYN_CAM, x_T="zero", seed=1).fill(batch).layouts
    b = PredictorInfiller(ck, camera=SYN_CAM, x_T="zero", seed=2).fill(batch).layouts
    c = PredictorInfiller(ck, camera=SYN_CAM, x_T="noise", seed=1).fill(batch).layouts
    d = PredictorInfiller(ck, camera=SYN_CAM, x_T="noise", seed=2).fill(batch).layouts
    e = PredictorInfiller(ck, camera=SYN_CAM, seed=1).fill(batch).layouts  # auto: zero
    np.testing.assert_array_equal(e, a)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(c, d)
    with pytest.raises(ValueError, match="x_T"):
        PredictorInfiller(ck, x_T="mean")


def test_windows_keep_their_cameras(windows):
    other = _with_camera(synthetic_windows(2, seed=9, frames=60), None)
    both = Windows.concatenate([windows, other])
    assert both.cameras == (SYN_CAM, None)
    cams = both.row_cameras()
    assert cams[0] is SYN_CAM and cams[-1] is None
    sub = both[np.array([0, len(both) - 1])]
    assert sub.row_cameras() == [SYN_CAM, None]
    assert both.select_channels(both.channels[:19]).cameras == both.cameras
    assert synthetic_windows(2, seed=1, frames=60).cameras == (None,)
    with pytest.raises(ValueError, match="cameras"):
        Windows(windows.layouts, windows.camera, windows.phone, windows.times, windows.scene,
                windows.person, windows.start, windows.scenes, windows.channels,
                windows.image_size, (SYN_CAM, SYN_CAM))  # fmt: skip


def test_pdr_base_unavailable_without_phone_or_imu(windows):
    m = _gap_mask(len(windows))
    cams = [SYN_CAM] * len(windows)
    assert np.isnan(pdr_base_raw(windows.layouts, m, windows.times, None, cams)).all()
    assert full_phone(windows.phone[..., 19:], windows.channels[19:]) is None
    none = pdr_base_raw(windows.layouts, m, windows.times,
                        full_phone(windows.phone, windows.channels), [None] * len(windows))  # fmt: skip
    assert np.isnan(none).all()


def test_pdr_reference_and_evaluate_use_each_windows_camera(windows):
    from trackfuse.experiments.predictor import REFERENCE, evaluate, has_cameras
    from trackfuse.fill.pdr import PhoneBridgeInfiller

    assert has_cameras(windows) and not has_cameras(synthetic_windows(2, seed=1, frames=60))
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    ref = REFERENCE["pdr"]()
    got = ref.fill_with_cameras(batch, windows.row_cameras()).layouts
    want = PhoneBridgeInfiller(camera=SYN_CAM).fill(batch).layouts
    ok = np.isfinite(want)
    np.testing.assert_array_equal(got[ok], want[ok])
    assert np.isfinite(got).all()  # the frames PDR leaves NaN come from linear
    r = evaluate(ref, windows, m)
    assert r["unfilled_frames"] == 0 and np.isfinite(r["mse_t"])


def test_size_scaled_residual(windows):
    ck = _checkpoint(windows, base_kind="pdr", size_scale_px=80.0, gap_scale_frames=0.0)
    model = ck.model
    anchor = torch.tensor([[0, 0, 0, 40.0, 5], [0, 0, 0, 800.0, 5], [0, 0, 0, 1.0, 5],
                           [float("nan")] * 5])  # fmt: skip
    torch.testing.assert_close(model.size_factor(anchor), torch.tensor([0.5, 1.0, 0.05, 1.0]))
    s = model._residual_scale(model.size_factor(anchor), torch.ones(4, 50, dtype=torch.bool))
    assert s.shape == (4, 1, 5)
    torch.testing.assert_close(s[0, 0], torch.tensor([0.05, 0.05, 0.05, 0.05, 0.1]))
    assert _checkpoint(windows, size_scale_px=0.0).model.size_factor(anchor) is None  # off
    # the loss divides the residual by residual_scale * k: a denoiser that returns the
    # clean residual target has loss 0 only with the same k
    torch.manual_seed(0)
    x = torch.randn(4, 50, 5)
    m = torch.as_tensor(_gap_mask(4))
    k = torch.tensor([0.5, 1.0, 0.05, 1.0])
    target = (x - model.base(x, m)) / model._residual_scale(k, m)
    model.denoise = lambda y, kk, memory: target  # noqa: ARG005
    zero = model.loss(x, m, torch.zeros(4, 50, len(ck.normalizer.channels)), size=k)
    other = model.loss(x, m, torch.zeros(4, 50, len(ck.normalizer.channels)))
    assert float(zero) < 1e-10 < float(other)
    # a zero network still samples the base, whatever k
    ck2 = _checkpoint(windows, base_kind="pdr", size_scale_px=80.0)
    _zero_network(ck2)
    mm = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, mm, windows.times, np.ones_like(mm), windows.phone)
    a = PredictorInfiller(ck2, camera=SYN_CAM).fill(batch).layouts
    ck3 = _checkpoint(windows, base_kind="pdr")
    _zero_network(ck3)
    b = PredictorInfiller(ck3, camera=SYN_CAM).fill(batch).layouts
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-4)


def test_checkpoint_without_size_scale_is_refused(tmp_path, windows):
    ck = _checkpoint(windows, base_kind="pdr", size_scale_px=80.0)
    path = save_checkpoint(tmp_path / "ck.pt", name="ltrajdiff", model=ck.model,
                           normalizer=ck.normalizer, window=ck.window)  # fmt: skip
    assert load_checkpoint(path).config.size_scale_px == 80.0
    payload = read_payload(path)
    del payload["config"]["size_scale_px"]  # not read with a default it may not have had
    torch.save(payload, path)
    with pytest.raises(ValueError, match="size_scale_px"):
        load_checkpoint(path)


def test_training_without_cameras_saves_the_internal_base(tmp_path):
    torch.set_num_threads(1)
    tr, va = synthetic_windows(3, seed=1, frames=60), synthetic_windows(2, seed=2, frames=60)
    out = tmp_path / "nocam.pt"
    train("ltrajdiff", tr, va, model_overrides=TINY, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    ck = load_checkpoint(out)
    assert ck.config.base_kind == "internal" and not ck.model.pdr_base


def test_a_given_base_replaces_the_windows_own_pdr_fill(windows):
    """`fill_with_base` (the pipeline hands the dead reckoning of the whole track): cx, cy, h
    of the hidden frames come from the given base where it is finite, the window's own PDR
    fill elsewhere; w and depth stay internal."""
    torch.set_num_threads(1)
    ck = _checkpoint(windows, base_kind="pdr")
    _zero_network(ck)
    m = _gap_mask(len(windows))
    batch = InfillBatch(windows.layouts, m, windows.times, np.ones_like(m), windows.phone)
    filler = PredictorInfiller(ck, camera=SYN_CAM)
    own = filler.fill(batch).layouts
    given = windows.layouts + 3.0  # a different, finite base (true layouts shifted)
    given[:, 42:] = np.nan  # not given there: the window's own fill
    out = filler.fill_with_base(batch, given).layouts
    pos = list(PDR_COMPONENTS)
    gap = np.zeros_like(m)
    gap[:, 12:30] = True
    np.testing.assert_allclose(out[gap][:, pos], given[gap][:, pos], rtol=1e-4, atol=1e-2)
    np.testing.assert_allclose(out[:, 42:], own[:, 42:], rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(out[gap][:, [2, 4]], own[gap][:, [2, 4]], rtol=1e-5, atol=1e-3)
    np.testing.assert_array_equal(out[m], windows.layouts[m])
    with pytest.raises(ValueError, match="base of shape"):
        filler.fill_with_base(batch, given[:, :10])
    # an internal-base checkpoint ignores it
    ck_int = _checkpoint(windows, base_kind="internal")
    _zero_network(ck_int)
    f_int = PredictorInfiller(ck_int, camera=SYN_CAM)
    np.testing.assert_array_equal(
        f_int.fill_with_base(batch, given).layouts, f_int.fill(batch).layouts
    )

"""LTrajDiff network, RMS, interpolation, the scheduler (trackfuse.predictor.model / scheduler)."""

from __future__ import annotations

import pytest
import torch

from trackfuse.predictor.model import (
    LEM,
    LTrajDiff,
    LTrajDiffConfig,
    gap_factor,
    interpolate_masked,
    mid_config,
    random_mask,
    residual_base,
)
from trackfuse.predictor.scheduler import (
    DDIMScheduler,
    DDPMScheduler,
    apply_conditioning,
    beta_schedule,
    sample_loop,
)

SMALL = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_enc_layers": 1, "n_dec_layers": 1,
         "length": 20, "phone_dim": 3, "diffusion_steps": 50, "dropout": 0.0}  # fmt: skip


def test_random_mask_strategy() -> None:
    gen = torch.Generator().manual_seed(0)
    m = random_mask(4000, 50, generator=gen)
    seen = m.sum(dim=1)
    assert seen.min() >= 1 and seen.max() == 50  # never empty
    # r ~ U(0,1): the seen count is close to uniform over 1..50
    assert abs(seen.float().mean().item() - 25.5) < 1.0
    assert (seen == 1).sum() > 40  # single-frame inputs do occur
    # positions shuffled: every frame is hidden about as often
    per_frame = m.float().mean(dim=0)
    assert per_frame.max() - per_frame.min() < 0.1
    fixed = random_mask(100, 40, generator=gen, ratio=0.75)
    assert torch.all(fixed.sum(dim=1) == 10)


def test_interpolate_masked_linear_and_constant_ends() -> None:
    x = torch.tensor([[[0.0], [2.0], [0.0], [0.0], [8.0], [0.0]], [[5.0]] * 6])
    m = torch.tensor([[False, True, False, False, True, False], [False] * 6])
    out = interpolate_masked(x, m)
    torch.testing.assert_close(out[0, :, 0], torch.tensor([2.0, 2.0, 4.0, 6.0, 8.0, 8.0]))
    assert torch.all(out[1] == 0)  # no seen frame


def test_lem_reads_only_seen_frames_and_matches_a_loop() -> None:
    torch.manual_seed(0)
    cfg = LTrajDiffConfig(**SMALL)
    lem = LEM(cfg).eval()
    x = torch.randn(3, 20, 5)
    m = torch.rand(3, 20) > 0.6
    m[:, 0] = True
    o = lem(x, m)
    x2 = torch.where(m[..., None], x, torch.randn_like(x) * 100)  # change the hidden frames
    torch.testing.assert_close(lem(x2, m), o)
    for i in range(3):  # a Python loop over the visible frames gives the same pooled feature
        idx = torch.nonzero(m[i]).flatten()
        h = lem.fc_in(x[i : i + 1, idx]) + lem.pos[:, idx]
        torch.testing.assert_close(lem.encoder(h).mean(dim=1)[0], o[i], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "switches",
    [{}, {"use_mfm": False}, {"use_tam": False}, {"use_lem": False}, {"use_rms": False},
     {"use_mobile": False}, {"use_visual": False}],
)  # fmt: skip
def test_every_ablation_builds_trains_and_ignores_hidden_values(switches: dict) -> None:
    torch.manual_seed(0)
    model = LTrajDiff(LTrajDiffConfig(**SMALL, **switches))
    x, ph = torch.randn(4, 20, 5), torch.randn(4, 20, 3)
    m = model.training_mask(4, torch.Generator().manual_seed(1))
    loss = model.loss(x, m, ph, generator=torch.Generator().manual_seed(2))
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)
    model.eval()
    mem = model.encode(x, m, ph)
    x_changed = torch.where(m[..., None], x, x + 50.0)
    torch.testing.assert_close(model.encode(x_changed, m, ph), mem)  # hidden frames never leak
    if switches.get("use_mobile", True):
        assert not torch.allclose(model.encode(x, m, ph + 1.0), mem)  # the phone is read


def test_switches_change_the_network() -> None:
    n = {k: sum(p.numel() for p in LTrajDiff(LTrajDiffConfig(**SMALL, **{k: False})).parameters())
         for k in ("use_tam", "use_lem", "use_mfm")}  # fmt: skip
    full = sum(p.numel() for p in LTrajDiff(LTrajDiffConfig(**SMALL)).parameters())
    assert all(v < full for v in n.values())
    mid = LTrajDiff(mid_config(**SMALL))
    assert mid.lem is None and mid.mfm is None and mid.tam.encoder is None
    with pytest.raises(ValueError, match="divisible"):
        LTrajDiffConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="at least one"):
        LTrajDiffConfig(use_mobile=False, use_visual=False)


# ----------------------------------------------------------------------------- scheduler
def test_beta_schedules() -> None:
    for name in ("cosine", "linear"):
        b = beta_schedule(1000, name)
        a_bar = torch.cumprod(1 - b, 0)
        assert b.shape == (1000,) and (b > 0).all() and (b <= 0.999).all()
        assert (a_bar[1:] < a_bar[:-1]).all() and a_bar[-1] < 1e-3 and a_bar[0] > 0.99
    with pytest.raises(ValueError, match="unknown beta schedule"):
        beta_schedule(10, "quadratic")


def _oracle(x0: torch.Tensor, sched: DDPMScheduler):
    """The exact noise predictor for a known clean sample x0 (a dummy model)."""

    def eps(y: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        a = sched.alphas_cumprod[k].float().view(-1, 1, 1)
        return (y - a.sqrt() * x0) / (1 - a).sqrt()

    return eps


@pytest.mark.parametrize("steps", [1, 5, 10, 50])
def test_ddim_with_an_oracle_returns_the_clean_sample(steps: int) -> None:
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(3, 20, 5, generator=gen)
    s = DDIMScheduler(200)
    s.set_timesteps(steps)
    assert s.timesteps[0] == 199 and len(s.timesteps) == steps
    assert s.timesteps[-1] == (0 if steps > 1 else 199)
    y = sample_loop(_oracle(x0, s), s, x0.shape, generator=gen)
    torch.testing.assert_close(y, x0, atol=2e-3, rtol=1e-3)  # float32 at a_bar ~ 1e-5


def test_ddpm_with_an_oracle_and_fixed_expected_sum() -> None:
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(2, 20, 5, generator=gen)
    s = DDPMScheduler(100)
    y = sample_loop(_oracle(x0, s), s, x0.shape, generator=gen)
    torch.testing.assert_close(y, x0, atol=1e-4, rtol=1e-4)
    # one step from a fixed sample with a zero "model" (diffusers-style fixed value)
    sample = torch.ones(1, 4, 5)
    out = s.step(torch.zeros_like(sample), 50, sample, generator=torch.Generator().manual_seed(0))
    a = s.alphas_cumprod[50]
    torch.testing.assert_close(
        out.pred_original_sample, torch.full_like(sample, float(1 / a.sqrt()))
    )
    with pytest.raises(ValueError, match="use DDIMScheduler"):
        s.set_timesteps(10)


def test_inpainting_write_back_keeps_seen_frames() -> None:
    gen = torch.Generator().manual_seed(0)
    known = torch.randn(2, 20, 5, generator=gen)
    mask = torch.zeros(2, 20, dtype=torch.bool)
    mask[:, ::4] = True
    s = DDIMScheduler(100)
    s.set_timesteps(10)
    zero = lambda y, k: torch.zeros_like(y)  # noqa: E731
    y = sample_loop(zero, s, known.shape, known=known, mask=mask, generator=gen)
    torch.testing.assert_close(y[mask], known[mask])
    assert not torch.allclose(y[~mask], known[~mask])
    torch.testing.assert_close(
        apply_conditioning(torch.zeros_like(known), known, mask)[mask], known[mask]
    )


def test_ddim_eta_is_stochastic_and_seeded() -> None:
    s = DDIMScheduler(100, eta=1.0)
    s.set_timesteps(10)
    zero = lambda y, k: torch.zeros_like(y)  # noqa: E731
    a = sample_loop(zero, s, (1, 5, 5), generator=torch.Generator().manual_seed(3))
    b = sample_loop(zero, s, (1, 5, 5), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="eta"):
        DDIMScheduler(100, eta=2.0)
    with pytest.raises(ValueError, match="DDIM steps"):
        s.set_timesteps(101)


def test_bound_denoiser_equals_the_module() -> None:
    torch.manual_seed(0)
    model = LTrajDiff(LTrajDiffConfig(**{**SMALL, "n_dec_layers": 2})).eval()
    y, k = torch.randn(3, 20, 5), torch.tensor([0, 17, 49])
    mem = torch.randn(3, 21, 16)
    fast = model.denoiser.bind(mem)
    torch.testing.assert_close(fast(y, k), model.denoise(y, k, mem), atol=1e-5, rtol=1e-5)
    model.train()
    with pytest.raises(RuntimeError, match="inference"):
        model.denoiser.bind(mem)


# ----------------------------------------------------------------------------- residual
def test_residual_base_extrapolates_the_end_velocity_clamped() -> None:
    # seen at frames 2, 3 (value 1 -> 2) and 6 (value 4): linear between, velocity beyond
    x = torch.tensor([[0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 4.0, 0.0, 0.0]])[..., None]
    m = torch.tensor([[False, False, True, True, False, False, True, False, False]])
    const = residual_base(x, m)
    torch.testing.assert_close(const, interpolate_masked(x, m))
    vel = residual_base(x, m, extrapolation="velocity", max_offset=100.0)[0, :, 0]
    # head: velocity of frames 2 -> 3 (+1 per frame) backwards; tail: frames 3 -> 6 (+2/3)
    expected = torch.tensor([-1.0, 0.0, 1.0, 2.0, 8 / 3, 10 / 3, 4.0, 14 / 3, 16 / 3])
    torch.testing.assert_close(vel, expected)
    clamped = residual_base(x, m, extrapolation="velocity", max_offset=1.0)[0, :, 0]
    torch.testing.assert_close(clamped[[0, 7, 8]], torch.tensor([0.0, 14 / 3, 5.0]))
    one = torch.zeros(1, 9, dtype=torch.bool)
    one[0, 4] = True  # one seen frame: no velocity, constant
    assert torch.all(residual_base(x + 3.0, one, extrapolation="velocity") == 3.0)
    x_hidden_changed = torch.where(m[..., None], x, torch.full_like(x, float("nan")))
    torch.testing.assert_close(  # hidden frames are never read
        residual_base(x_hidden_changed, m, extrapolation="velocity"),
        residual_base(x, m, extrapolation="velocity"),
    )
    with pytest.raises(ValueError, match="base_extrapolation"):
        LTrajDiffConfig(base_extrapolation="quadratic")


def _zero_output(model: LTrajDiff) -> LTrajDiff:
    """An untrained model whose denoiser outputs exactly 0 (y0_hat = 0)."""
    nn_out = model.denoiser.fc_out
    torch.nn.init.zeros_(nn_out.weight)
    torch.nn.init.zeros_(nn_out.bias)
    return model.eval()


@pytest.mark.parametrize("extrapolation", ["constant", "velocity"])
def test_residual_sample_of_a_zero_model_is_the_base(extrapolation: str) -> None:
    torch.manual_seed(0)
    cfg = LTrajDiffConfig(**SMALL, base_extrapolation=extrapolation, residual_scale=0.5)
    model = _zero_output(LTrajDiff(cfg))
    gen = torch.Generator().manual_seed(0)
    x, ph = torch.randn(6, 20, 5, generator=gen), torch.randn(6, 20, 3, generator=gen)
    m = random_mask(6, 20, generator=gen)
    s = DDIMScheduler(50, prediction_type="sample")
    s.set_timesteps(5)
    y = model.sample(x, m, ph, s, samples=2, generator=gen)  # (6, 2, 20, 5)
    base = residual_base(x, m, extrapolation=extrapolation, max_offset=cfg.base_max_offset)
    torch.testing.assert_close(y, base[:, None].expand_as(y), atol=1e-6, rtol=0)
    torch.testing.assert_close(y[:, 0][m], x[m])  # seen frames: residual 0, the input back
    # the paper's formulation (residual off) samples x itself: a zero model gives 0
    plain = _zero_output(LTrajDiff(LTrajDiffConfig(**SMALL, residual=False)))
    y0 = plain.sample(x, m, ph, s, generator=gen)[:, 0]
    torch.testing.assert_close(y0[m], x[m])  # written back
    torch.testing.assert_close(y0[~m], torch.zeros_like(y0[~m]), atol=1e-6, rtol=0)


def test_residual_loss_targets_and_switches() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    x, ph = torch.randn(4, 20, 5, generator=gen), torch.randn(4, 20, 3, generator=gen)
    m = random_mask(4, 20, generator=gen)
    model = LTrajDiff(LTrajDiffConfig(**SMALL, base_extrapolation="velocity"))
    assert model.residual
    # the base reads only the seen frames, so the residual target is 0 there
    r0 = x - model.base(x, m)
    assert torch.all(r0[m] == 0) and torch.any(r0[~m] != 0)
    # w/o visual: no seen layouts, the residual is off (base 0) whatever the config says
    blind = LTrajDiff(LTrajDiffConfig(**SMALL, use_visual=False))
    assert blind.cfg.residual and not blind.residual
    assert torch.all(blind.base(x, m) == 0)
    # seen_loss_weight 0: the loss is the mean over the hidden frames only, so it does not
    # change with what the denoiser outputs on the seen frames
    w0 = LTrajDiff(LTrajDiffConfig(**SMALL, seen_loss_weight=0.0)).eval()
    calls = []

    def spy(y: torch.Tensor, k: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        out = torch.zeros_like(y)
        calls.append(out)
        return torch.where(m[..., None], torch.full_like(y, 1e3 * len(calls)), out)

    w0.denoise = spy  # type: ignore[method-assign]
    a = w0.loss(x, m, ph, generator=torch.Generator().manual_seed(1))
    b = w0.loss(x, m, ph, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(a, b)
    r0 = ((x - w0.base(x, m)) / w0._residual_scale(None, m))[~m]  # residual_scale x gap factor
    torch.testing.assert_close(a, r0.pow(2).mean())


def test_gap_factor_grows_with_the_distance_from_the_nearest_seen_frame() -> None:
    m = torch.zeros(2, 12, dtype=torch.bool)
    m[0, [2, 9]] = True  # row 1: nothing seen
    g = gap_factor(m, 4.0)
    want = torch.tensor([2, 1, 1, 1, 2, 3, 3, 2, 1, 1, 1, 2], dtype=torch.float32) / 4
    torch.testing.assert_close(g[0], want)  # seen frames count as distance 1
    assert torch.all(g[1] == 1.0)
    assert torch.all(gap_factor(m, 1.0)[0] == 1.0)  # G = 1: every frame unscaled


def test_untrained_default_model_returns_its_base_and_random_init_does_not() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(3)
    x, ph = torch.randn(5, 20, 5, generator=gen), torch.randn(5, 20, 3, generator=gen)
    m = random_mask(5, 20, generator=gen)
    s = DDIMScheduler(50, prediction_type="sample")
    s.set_timesteps(5)
    fresh = LTrajDiff(LTrajDiffConfig(**SMALL)).eval()  # zero_init_out, gap scale on
    assert fresh.cfg.zero_init_out and fresh.cfg.gap_scale_frames > 0
    y = fresh.sample(x, m, ph, s, samples=2, generator=gen)
    base = fresh.base(x, m)
    torch.testing.assert_close(y, base[:, None].expand_as(y), atol=1e-6, rtol=0)
    rand = LTrajDiff(LTrajDiffConfig(**SMALL, zero_init_out=False)).eval()
    y2 = rand.sample(x, m, ph, s, generator=gen)[:, 0]
    assert (y2 - base)[~m].abs().max() > 1e-3
    torch.testing.assert_close(y2[m], x[m])  # seen frames written back either way


def test_gap_scale_shrinks_the_residual_next_to_seen_frames() -> None:
    """A model whose output is a constant residual moves the frames next to a seen one by
    1/G of what it moves frames G or more away."""
    torch.manual_seed(0)
    model = LTrajDiff(LTrajDiffConfig(**SMALL, gap_scale_frames=5.0)).eval()
    with torch.no_grad():  # the denoiser's output: y_0 = 1 everywhere
        model.denoiser.fc_out.bias.fill_(1.0)
    x, ph = torch.zeros(1, 20, 5), torch.zeros(1, 20, 3)
    m = torch.zeros(1, 20, dtype=torch.bool)
    m[0, 0] = True
    s = DDIMScheduler(50, prediction_type="sample")
    s.set_timesteps(3)
    r = model.sample(x, m, ph, s, x_T="zero")[0, 0] - model.base(x, m)[0]  # (20, 5)
    torch.testing.assert_close(r[1] * 5, r[10], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(r[10], r[19])
    assert torch.all(r[0] == 0) and torch.all(r[10] > 0)

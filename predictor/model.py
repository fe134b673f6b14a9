"""LTrajDiff: layout-sequence diffusion conditioned on the noisy phone signal (ACM MM 2023).

The whole network, top to bottom (nanoGPT style). All tensors are in the normalised space of
trackfuse.predictor.normalize (layouts relative to the last seen box, z-scored phone).

    inputs per frame t:  x_t (5) the layout (only trusted where m_t = 1), m_t (1), s_t (C)
    RMS   random mask, training only: r ~ U(0,1), floor(r T) frames hidden, >= 1 seen
    TAM   FC -> transformer encoder -> FC over [interp(x * m), m, s]         -> e (B, T, D)
    LEM   transformer encoder over the seen frames only (key padding mask),
          mean over the seen frames                                          -> o (B, D)
    MFM   (mu, sigma) = f(e);  z = sigma * g(o) + mu                          -> z (B, T, D)
    denoiser  transformer decoder on the noisy layouts y_k + step embedding,
          cross-attending to z, predicts y_0 or eps                           -> (B, T, 5)
    residual  (config `residual`, default on) the diffusion runs over
          r_0 = (x - base) / residual_scale, base = residual_base(x on the seen frames, m):
          linear interpolation between the seen frames, the end velocity (clamped) or a
          constant beyond them; r_0 = 0 on the seen frames (written back as 0); the sample
          is base + residual_scale r. Off, or without the visual input: over x itself.
          `base_kind="pdr"`: the base (cx, cy, h) is the phone-dead-reckoning fill of the
          window (trackfuse.predictor.pdr_base, computed outside the network from the seen
          boxes, the IMU and the scene camera), the internal base where that is unavailable,
          and TAM sees the base instead of interp(x)
    loss  sum_t w_t || y0_hat_t - r_0,t ||^2 / sum_t w_t (or the paper's eps_hat - eps),
          y_k = sqrt(a_bar_k) r_0 + sqrt(1 - a_bar_k) eps, one random k per window,
          w_t = 1 on hidden frames, `seen_loss_weight` on seen ones

Switches (the ablations, by config, not by copies): use_rms, use_tam, use_lem, use_mfm,
use_mobile, use_visual. MID (a baseline) is this network with TAM, LEM and MFM off: the
decoder then attends to one FC embedding of the concatenated input per frame.
The sampler lives in trackfuse.predictor.scheduler.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from trackfuse.config import Config, bounded
from trackfuse.predictor.scheduler import DDPMScheduler, sample_loop

LAYOUT_DIM = 5
BASE_EXTRAPOLATIONS = ("constant", "velocity")
BASE_KINDS = ("internal", "pdr")


@dataclass(frozen=True, kw_only=True)
class LTrajDiffConfig(Config):
    """LTrajDiff hyper-parameters (CPU-sized defaults; the prototype used width 512).

    Attributes:
        length: window length T.
        phone_dim: number of phone channels C.
        d_model: transformer width D; n_heads: attention heads (divides d_model).
        n_enc_layers: layers of TAM and of LEM; n_dec_layers: denoiser decoder layers.
        d_ff: feed-forward width; dropout: dropout probability.
        diffusion_steps: K of the forward process; schedule: "cosine" or "linear" betas.
        prediction_type: what the denoiser regresses: "sample" (the clean layouts y_0, the
            default) or "epsilon" (the paper: the noise). Same sampler either way (diffusers'
            convention). With CPU-sized training, eps-prediction left the sampler far off
            (hidden-frame MSE-T 45x that of y_0-prediction on the toy corpus): the error of
            eps_hat is amplified by 1/sqrt(a_bar) at the noisy steps.
        use_rms: train with the random mask strategy (off: a fixed ratio `fixed_mask_ratio`
            of shuffled positions, MAE style).
        use_tam / use_lem / use_mfm: the modules (off: see the module docstring).
        use_mobile: feed the phone signal; use_visual: feed the seen layouts (off: the model
            predicts from the phone alone, layouts normalised absolutely).
        residual: diffuse the residual r_0 = x_0 - base over `residual_base` of the seen
            frames instead of x_0 itself; the sample is base + r. Only where use_visual is on:
            the "w/o visual" model has no seen frames, its base is 0 (it diffuses x_0).
        base_extrapolation: the base before the first / after the last seen frame:
            "constant" (the nearest seen layout) or "velocity" (continue the velocity of the
            two nearest seen frames, the offset clamped to +-`base_max_offset`).
        base_max_offset: clamp of the velocity extrapolation, in normalised layout units
            (1 = the RMS offset from the last seen box on the training split); raising it
            trusts the end velocity further from the last seen frame.
        residual_scale: the diffusion runs over (x_0 - base) / residual_scale. The residual
            is small (RMS about 0.15 on hidden frames in normalised units), so a scale below 1
            brings it nearer the unit noise and makes the network's output error smaller in
            layout units; the sampler clips its y_0 estimate at +-10, i.e. the residual at
            +-10 residual_scale.
        seen_loss_weight: weight of the seen frames in the loss (hidden frames weigh 1),
            where the visual input is on (w/o visual every frame weighs 1): the sampler
            overwrites the seen frames (and with the residual their target is exactly 0),
            so a small weight spends the capacity on the hidden frames.
        base_kind: what the residual is relative to: "internal" (`residual_base`, built by
            the model from the seen frames) or "pdr" (the phone-dead-reckoning fill of
            trackfuse.fill.pdr.PhoneBridgeInfiller for the window under the current mask,
            computed outside the network in raw units from the seen boxes, the phone's IMU
            and the scene's camera, and mapped into the normalised space:
            trackfuse.predictor.pdr_base; cx, cy and h from it, w and depth from the internal
            base, `pdr_base.PDR_COMPONENTS`). Where the PDR base is not available (no camera,
            no phone, no IMU channel; frames it leaves NaN) the internal base is used, per
            window / frame. Only with the residual and both inputs on: the "w/o visual" and
            "w/o mobile" ablations have no boxes / no phone to dead-reckon and use the
            internal base (w/o visual: none).
        size_scale_px: 0 (off), or a box height in pixels: the residual of a window whose
            last seen box is h pixels tall is scaled by k = clip(h / size_scale_px, 0.05, 1)
            on top of `residual_scale` in cx, cy, w, h (not depth, whose errors grow with
            the distance), i.e. the diffusion runs over (x_0 - base) / (residual_scale k)
            there. The layouts are normalised with one pixel
            scale for every box, so the network's output error is the same number of pixels
            for a 5 px wide far person as for a near one, which costs the small boxes most of
            their IoU; with k the error shrinks with the box below the reference height (the
            median box is 87 px tall on the simulated training windows). Needs the anchor
            height (`size_factor`).
        zero_init_out: start the denoiser's output layer at zero, so that the untrained
            y_0-predicting residual model returns its base exactly and training can only
            move it from there (as DiT and ControlNet zero-start their last layers). Off, a
            randomly initialised output adds a random residual that short trainings do not
            remove (after one CPU minute: IoU-D 0.78 against its base's 0.92). It changes
            only the initialisation.
        gap_scale_frames: 0 (off), or G frames: the residual of a hidden frame d frames from
            the nearest seen one is scaled by min(1, d / G) on top of the other scales (seen
            frames: 1 / G; a window with no seen frame: 1), i.e. the diffusion runs over
            (x_0 - base) / (residual_scale k g). The base is nearly exact next to a seen
            frame and drifts with the distance from it, so the scaled target has about the
            same spread everywhere and the network's output error shrinks where the base is
            already right (after one CPU minute without it the network shifted well-seen
            windows by about a pixel, which costs narrow boxes a tenth of their IoU). Larger
            G trusts the base further from the seen frames.
    """

    length: int = bounded(50, 2, 1000, integer=True)
    phone_dim: int = bounded(22, 0, 256, integer=True)
    d_model: int = bounded(64, 8, 1024, integer=True)
    n_heads: int = bounded(4, 1, 32, integer=True)
    n_enc_layers: int = bounded(2, 1, 12, integer=True)
    n_dec_layers: int = bounded(2, 1, 12, integer=True)
    d_ff: int = bounded(128, 8, 4096, integer=True)
    dropout: float = bounded(0.1, 0.0, 0.9)
    diffusion_steps: int = bounded(1000, 2, 10000, integer=True)
    schedule: str = "cosine"
    prediction_type: str = "sample"
    use_rms: bool = True
    fixed_mask_ratio: float = bounded(0.75, 0.0, 0.98)
    use_tam: bool = True
    use_lem: bool = True
    use_mfm: bool = True
    use_mobile: bool = True
    use_visual: bool = True
    residual: bool = True
    base_extrapolation: str = "velocity"
    base_max_offset: float = bounded(2.0, 0.0, 100.0)
    seen_loss_weight: float = bounded(0.3, 0.0, 1.0)
    residual_scale: float = bounded(0.1, 1e-3, 100.0)
    base_kind: str = "pdr"
    size_scale_px: float = bounded(80.0, 0.0, 1e5)
    zero_init_out: bool = True
    gap_scale_frames: float = bounded(10.0, 0.0, 1000.0)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(
                f"prediction_type must be 'epsilon' or 'sample', got {self.prediction_type!r}"
            )
        if self.schedule not in ("cosine", "linear"):
            raise ValueError(f"schedule must be 'cosine' or 'linear', got {self.schedule!r}")
        if not (self.use_mobile or self.use_visual):
            raise ValueError("at least one of use_mobile and use_visual must be on")
        if self.base_extrapolation not in BASE_EXTRAPOLATIONS:
            raise ValueError(
                f"base_extrapolation must be one of {BASE_EXTRAPOLATIONS}, "
                f"got {self.base_extrapolation!r}"
            )
        if self.base_kind not in BASE_KINDS:
            raise ValueError(f"base_kind must be one of {BASE_KINDS}, got {self.base_kind!r}")

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------- masks
def random_mask(
    batch: int,
    length: int,
    *,
    generator: torch.Generator | None = None,
    ratio: float | None = None,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """RMS: (B, T) bool, True = seen. Per window r ~ U(0,1) (or the fixed `ratio`),
    round(r T) positions hidden, positions shuffled, at least one frame seen."""
    if ratio is None:
        r = torch.rand(batch, generator=generator)
    else:
        r = torch.full((batch,), float(ratio))
    n_hidden = torch.clamp((r * length).floor().long(), max=length - 1)  # (B,)
    ranks = torch.rand(batch, length, generator=generator).argsort(dim=1).argsort(dim=1)
    return (ranks >= n_hidden[:, None]).to(device)  # (B, T): the n_hidden lowest ranks hidden


def interpolate_masked(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Fill hidden frames by linear interpolation between the seen ones, constant beyond
    the first / last seen frame; rows with no seen frame become 0.

    Args:
        x: (B, T, D); mask: (B, T) bool (True = seen).
    Returns:
        (B, T, D), equal to x on seen frames. Vectorised (cummax), no Python loop over B.
    """
    b, t, d = x.shape
    idx = torch.arange(t, device=x.device).expand(b, t)  # (B, T)
    prev = torch.where(mask, idx, torch.full_like(idx, -1)).cummax(dim=1).values  # (B, T)
    nxt = torch.where(mask, idx, torch.full_like(idx, t)).flip(1).cummin(dim=1).values.flip(1)
    has_prev, has_next = prev >= 0, nxt < t
    p = torch.where(has_prev, prev, torch.where(has_next, nxt, torch.zeros_like(nxt)))
    n = torch.where(has_next, nxt, p)
    xp = x.gather(1, p[..., None].expand(b, t, d))  # (B, T, D)
    xn = x.gather(1, n[..., None].expand(b, t, d))
    span = (n - p).clamp(min=1).to(x.dtype)
    w = ((idx - p).to(x.dtype) / span).clamp(0.0, 1.0)[..., None]  # (B, T, 1)
    out = xp + w * (xn - xp)
    out = torch.where(mask[..., None], x, out)
    return torch.where(mask.any(dim=1)[:, None, None], out, torch.zeros_like(out))


def gap_factor(mask: torch.Tensor, frames: float) -> torch.Tensor:
    """(n, T) min(1, d / frames), d the distance in frames from each frame to the nearest
    seen one (seen frames: d = 1; windows with no seen frame: 1). mask: (n, T) bool seen."""
    n, t = mask.shape
    pos = torch.arange(t, device=mask.device, dtype=torch.float32).expand(n, t)
    big = torch.full_like(pos, float(4 * t + 4))
    last = torch.cummax(torch.where(mask, pos, -big), dim=1).values  # last seen at or before
    nxt = torch.where(mask, pos, big).flip(1).cummin(dim=1).values.flip(1)  # next seen
    d = torch.minimum(pos - last, nxt - pos).clamp(min=1.0)
    return (d / frames).clamp(max=1.0)


def residual_base(
    x: torch.Tensor,
    mask: torch.Tensor,
    *,
    extrapolation: str = "constant",
    max_offset: float = 1.0,
) -> torch.Tensor:
    """The base the residual diffusion is relative to, from the seen frames only.

    Between seen frames: linear interpolation (`interpolate_masked`). Beyond the first / last
    seen frame: "constant" repeats the nearest seen layout; "velocity" continues the velocity
    of the two nearest seen frames (x_last + v (t - t_last), v = (x_last - x_second) /
    (t_last - t_second) per frame), the offset clamped to +-max_offset per component; a
    window with one seen frame stays constant.

    Args:
        x: (B, T, D) normalised layouts (hidden frames are not read); mask: (B, T) bool.
        extrapolation: "constant" or "velocity"; max_offset: in the units of x.
    Returns:
        (B, T, D), equal to x on the seen frames; 0 for rows with no seen frame.
    """
    x = torch.nan_to_num(torch.where(mask[..., None], x, torch.zeros_like(x)))
    base = interpolate_masked(x, mask)  # (B, T, D)
    if extrapolation == "constant":
        return base
    if extrapolation != "velocity":
        raise ValueError(
            f"extrapolation must be one of {BASE_EXTRAPOLATIONS}, got {extrapolation!r}"
        )
    b, t, d = x.shape
    idx = torch.arange(t, device=x.device).expand(b, t)  # (B, T)
    rows = torch.arange(b, device=x.device)
    for tail in (True, False):
        if tail:  # the last two seen frames
            end = torch.where(mask, idx, -1).amax(dim=1)  # (B,)
            second = torch.where(mask & (idx < end[:, None]), idx, -1).amax(dim=1)
            beyond = idx > end[:, None]
            ok = second >= 0
        else:  # the first two seen frames
            end = torch.where(mask, idx, t).amin(dim=1)
            second = torch.where(mask & (idx > end[:, None]), idx, t).amin(dim=1)
            beyond = idx < end[:, None]
            ok = second < t
        e, s = end.clamp(0, t - 1), second.clamp(0, t - 1)
        # change per frame moving away from the seen frames (forwards at the tail,
        # backwards at the head), so the offset grows with |t - t_end| on both sides
        v = (x[rows, e] - x[rows, s]) / (e - s).abs().clamp(min=1).to(x.dtype)[:, None]  # (B, D)
        steps = (idx - e[:, None]).abs().to(x.dtype)[..., None]  # (B, T, 1)
        offset = (v[:, None] * steps).clamp(-max_offset, max_offset)  # (B, T, D)
        extra = x[rows, e][:, None] + offset
        use = (beyond & ok[:, None] & mask.any(dim=1)[:, None])[..., None]
        base = torch.where(use, extra, base)
    return base


# ----------------------------------------------------------------------------- blocks
def sinusoidal_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    """(B,) integer steps -> (B, dim) sinusoidal features (Vaswani et al.)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=k.device) / max(half - 1, 1))
    args = k.float()[:, None] * freqs[None]  # (B, half)
    emb = torch.cat([args.sin(), args.cos()], dim=1)
    return F.pad(emb, (0, dim - emb.shape[1]))


def encoder(cfg: LTrajDiffConfig, n_layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        cfg.d_model, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)


class TAM(nn.Module):
    """Temporal Alignment Module: FC -> transformer encoder -> FC over all T frames."""

    def __init__(self, cfg: LTrajDiffConfig, in_dim: int) -> None:
        super().__init__()
        self.fc_in = nn.Linear(in_dim, cfg.d_model)
        self.pos = nn.Parameter(torch.zeros(1, cfg.length, cfg.d_model))
        self.encoder = encoder(cfg, cfg.n_enc_layers) if cfg.use_tam else None
        self.fc_out = nn.Linear(cfg.d_model, cfg.d_model)
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, inp: torch.Tensor) -> torch.Tensor:
        h = self.fc_in(inp) + self.pos[:, : inp.shape[1]]  # (B, T, D)
        if self.encoder is not None:
            h = self.encoder(h)  # (B, T, D)
        return self.fc_out(h)  # (B, T, D)


class LEM(nn.Module):
    """Layout Extracting Module: a transformer encoder over the seen frames only (key padding
    mask, so the variable count needs no loop), mean-pooled over the seen frames."""

    def __init__(self, cfg: LTrajDiffConfig) -> None:
        super().__init__()
        self.fc_in = nn.Linear(LAYOUT_DIM, cfg.d_model)
        self.pos = nn.Parameter(torch.zeros(1, cfg.length, cfg.d_model))
        self.encoder = encoder(cfg, cfg.n_enc_layers)
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x (B, T, 5), mask (B, T) -> o (B, D)."""
        # a row with no seen frame would make attention NaN: let it attend to frame 0 (its
        # output is discarded by the filler, which returns NaN for such windows)
        none = ~mask.any(dim=1)
        mask = mask.clone()
        mask[none, 0] = True
        h = self.fc_in(x * mask[..., None]) + self.pos[:, : x.shape[1]]  # (B, T, D)
        h = self.encoder(h, src_key_padding_mask=~mask)  # (B, T, D); hidden frames ignored
        m = mask[..., None].to(h.dtype)
        return (h * m).sum(dim=1) / m.sum(dim=1)  # (B, D): mean over the seen frames


class MFM(nn.Module):
    """Modality Fusion Module: (mu, sigma) = f(e); z = sigma * g(o) + mu."""

    def __init__(self, cfg: LTrajDiffConfig) -> None:
        super().__init__()
        self.f = nn.Linear(cfg.d_model, 2 * cfg.d_model)
        self.g = nn.Sequential(
            nn.Linear(cfg.d_model, cfg.d_model), nn.GELU(), nn.Linear(cfg.d_model, cfg.d_model)
        )

    def forward(self, e: torch.Tensor, o: torch.Tensor) -> torch.Tensor:
        mu, s = self.f(e).chunk(2, dim=-1)  # (B, T, D) each
        sigma = F.softplus(s) + 1e-4
        return sigma * self.g(o)[:, None] + mu  # (B, T, D)


class Denoiser(nn.Module):
    """Transformer decoder over the noisy layouts y_k (+ step embedding), cross-attending to
    the condition z; predicts y_0 (default) or the noise eps."""

    def __init__(self, cfg: LTrajDiffConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.fc_in = nn.Linear(LAYOUT_DIM, d)
        self.pos = nn.Parameter(torch.zeros(1, cfg.length, d))
        self.step = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, d))
        layer = nn.TransformerDecoderLayer(
            d, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.n_dec_layers)
        self.norm = nn.LayerNorm(d)
        self.fc_out = nn.Linear(d, LAYOUT_DIM)
        self.d = d
        nn.init.normal_(self.pos, std=0.02)
        if cfg.zero_init_out:
            nn.init.zeros_(self.fc_out.weight)
            nn.init.zeros_(self.fc_out.bias)

    def forward(self, y: torch.Tensor, k: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """y (B, T, 5), k (B,) steps, memory (B, S, D) -> eps_hat (B, T, 5)."""
        temb = self.step(sinusoidal_embedding(k, self.d))  # (B, D)
        h = self.fc_in(y) + self.pos[:, : y.shape[1]] + temb[:, None]  # (B, T, D)
        h = self.decoder(h, memory + temb[:, None])  # (B, T, D)
        return self.fc_out(self.norm(h))  # (B, T, 5)

    @torch.no_grad()
    def bind(self, memory: torch.Tensor) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """The same function as `forward(y, k, memory)` for a fixed memory, for sampling: the
        cross-attention keys and values of the memory are projected once, not once per step
        (the step embedding enters them linearly: (m + e) W = m W + e W). Eval mode only.

        Returns:
            denoise(y (B, T, 5), k (B,)) -> (B, T, 5).
        """
        if self.training:
            raise RuntimeError("Denoiser.bind is for inference (call .eval() first)")
        h_heads = self.decoder.layers[0].self_attn.num_heads
        b, s, d = memory.shape
        cached = []
        for layer in self.decoder.layers:
            wq, wk, wv = layer.multihead_attn.in_proj_weight.chunk(3)  # (D, D) each
            bq, bk, bv = layer.multihead_attn.in_proj_bias.chunk(3)
            cached.append(
                (layer, wq, bq, wk, wv, F.linear(memory, wk, bk), F.linear(memory, wv, bv))
            )

        def heads(x: torch.Tensor) -> torch.Tensor:  # (B, L, D) -> (B, H, L, D/H)
            return x.view(x.shape[0], x.shape[1], h_heads, d // h_heads).transpose(1, 2)

        def merge(x: torch.Tensor) -> torch.Tensor:  # (B, H, L, D/H) -> (B, L, D)
            return x.transpose(1, 2).reshape(x.shape[0], x.shape[2], d)

        def denoise(y: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
            temb = self.step(sinusoidal_embedding(k, self.d))  # (B, D)
            h = self.fc_in(y) + self.pos[:, : y.shape[1]] + temb[:, None]  # (B, T, D)
            for layer, wq, bq, wk, wv, mem_k, mem_v in cached:
                sa = layer.self_attn
                q, kk, v = F.linear(layer.norm1(h), sa.in_proj_weight, sa.in_proj_bias).chunk(
                    3, dim=-1
                )
                a = F.scaled_dot_product_attention(heads(q), heads(kk), heads(v))  # (B, H, T, D/H)
                h = h + sa.out_proj(merge(a))
                q = F.linear(layer.norm2(h), wq, bq)  # (B, T, D)
                key = mem_k + F.linear(temb, wk)[:, None]  # (B, S, D)
                val = mem_v + F.linear(temb, wv)[:, None]
                a = F.scaled_dot_product_attention(heads(q), heads(key), heads(val))
                h = h + layer.multihead_attn.out_proj(merge(a))
                h = h + layer.linear2(layer.activation(layer.linear1(layer.norm3(h))))
            return self.fc_out(self.norm(h))  # (B, T, 5)

        return denoise


# ----------------------------------------------------------------------------- model
class LTrajDiff(nn.Module):
    """The conditional noise predictor. `encode` once per window, `denoise` once per step."""

    kind = "diffusion"

    def __init__(self, cfg: LTrajDiffConfig) -> None:
        super().__init__()
        self.cfg = cfg
        in_dim = (LAYOUT_DIM + 1 if cfg.use_visual else 0) + (
            cfg.phone_dim if cfg.use_mobile else 0
        )
        if in_dim == 0:
            raise ValueError("LTrajDiff needs an input: phone_dim is 0 and use_visual is off")
        self.tam = TAM(cfg, in_dim)
        self.lem = LEM(cfg) if (cfg.use_lem and cfg.use_visual) else None
        self.mfm = MFM(cfg) if (cfg.use_mfm and self.lem is not None) else None
        self.denoiser = Denoiser(cfg)
        self.train_scheduler = DDPMScheduler(cfg.diffusion_steps, schedule=cfg.schedule,
                                             prediction_type=cfg.prediction_type)  # fmt: skip

    def condition_input(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        phone: torch.Tensor,
        base: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The per-frame TAM input: [interp(x on seen frames) (5), m (1)] and/or s (C).

        With the PDR base (`pdr_base`) the first five are the base itself (`base`, (B, T, 5),
        from `base`): the residual is relative to it, so the network must see it."""
        parts = []
        if self.cfg.use_visual:
            first = base if (base is not None and self.pdr_base) else interpolate_masked(x, mask)
            parts += [first, mask[..., None].to(x.dtype)]
        if self.cfg.use_mobile:
            parts.append(phone)
        return torch.cat(parts, dim=-1)  # (B, T, in_dim)

    def encode(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        phone: torch.Tensor,
        base: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """x (B, T, 5) (only seen frames read), mask (B, T), phone (B, T, C) -> memory (B, S, D).
        base: (B, T, 5) the residual base (`base`), TAM's input with the PDR base."""
        x = torch.where(mask[..., None], x, torch.zeros_like(x))  # hidden frames never leak
        x = torch.nan_to_num(x)
        e = self.tam(self.condition_input(x, mask, phone, base))  # (B, T, D)
        if self.lem is None:
            return e
        o = self.lem(x, mask)  # (B, D)
        if self.mfm is None:
            return torch.cat([e, o[:, None]], dim=1)  # (B, T + 1, D): plain concatenation
        return self.mfm(e, o)  # (B, T, D)

    def denoise(self, y: torch.Tensor, k: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        return self.denoiser(y, k, memory)

    @property
    def residual(self) -> bool:
        """True when the diffusion runs over the residual to `base` (config `residual` and
        the visual input on; the "w/o visual" model has no seen frames to build a base)."""
        return self.cfg.residual and self.cfg.use_visual

    @property
    def pdr_base(self) -> bool:
        """True when the residual is relative to an external (PDR) base where one is given
        (`base_kind` "pdr", the residual on, the phone input on)."""
        return self.residual and self.cfg.base_kind == "pdr" and self.cfg.use_mobile

    def base(
        self, x: torch.Tensor, mask: torch.Tensor, external: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, T, 5) the layouts the diffusion is relative to, from the seen frames of x only:
        `residual_base` with the configured extrapolation, or 0 when `residual` is off.

        external: (B, T, 5) normalised PDR base (trackfuse.predictor.pdr_base), NaN where it
            is not available; used where finite when `pdr_base` is on (ignored otherwise),
            the internal base elsewhere. The seen frames are x itself either way."""
        if not self.residual:
            return torch.zeros_like(x)
        base = residual_base(x, mask, extrapolation=self.cfg.base_extrapolation,
                             max_offset=self.cfg.base_max_offset)  # fmt: skip
        if external is None or not self.pdr_base:
            return base
        external = external.to(dtype=base.dtype, device=base.device)
        base = torch.where(torch.isfinite(external), external, base)
        return torch.where(mask[..., None], torch.nan_to_num(x), base)

    def size_factor(self, anchor: torch.Tensor | None) -> torch.Tensor | None:
        """(B,) the per-window residual factor k of `size_scale_px` from the (B, 5) raw
        anchor (the last seen box, pixels; NaN rows -> 1), or None (off / no anchor)."""
        if anchor is None or not (self.residual and self.cfg.size_scale_px > 0):
            return None
        k = (anchor[:, 3] / self.cfg.size_scale_px).clamp(0.05, 1.0)
        return torch.nan_to_num(k, nan=1.0).to(anchor.dtype)

    def _residual_scale(
        self, size: torch.Tensor | None, mask: torch.Tensor
    ) -> torch.Tensor | float:
        """The scale of the diffused residual: residual_scale, x k per window on cx, cy, w, h
        when `size` is given (depth keeps 1), x the gap factor per frame (`gap_factor`)
        when `gap_scale_frames` is on; a float, or (n, 1 or T, 5). mask: (n, T) bool seen."""
        if not self.residual:
            return 1.0
        n = mask.shape[0]
        s: torch.Tensor | float = self.cfg.residual_scale
        if size is not None:
            k = size.reshape(n, 1, 1).expand(n, 1, 4)
            s = self.cfg.residual_scale * torch.cat([k, torch.ones_like(k[..., :1])], dim=-1)
        if self.cfg.gap_scale_frames > 0:
            s = s * gap_factor(mask, self.cfg.gap_scale_frames)[..., None]  # (n, T, 1 or 5)
        return s

    @torch.no_grad()
    def sample(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        phone: torch.Tensor,
        scheduler: DDPMScheduler,
        *,
        samples: int = 1,
        write_back: bool = True,
        generator: torch.Generator | None = None,
        base: torch.Tensor | None = None,
        x_T: str = "noise",
        size: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Sample whole windows in model space (eval mode).

        Args:
            x: (B, T, 5) normalised layouts (only seen frames read); mask: (B, T) bool;
            phone: (B, T, C) normalised; scheduler: `set_timesteps` already called.
            samples: k samples per window; write_back: write the seen frames back after
                every step (inpainting; with the residual the written value is r = 0), only
                where the visual input is on.
            base: (n, T, 5) the external (PDR) base, normalised, NaN where unavailable (see
                `base`); None: the internal base.
            x_T: the start of the reverse process: "noise" (x_T ~ N(0, I)) or "zero" (x_T = 0
                and the written-back frames not noised: with DDIM eta 0 one deterministic
                path, an approximation of the conditional mean; `sample_loop`).
            size: (n,) the residual factor k (`size_factor`), None: 1.
        Returns:
            (B, k, T, 5): base + residual_scale r for every sample (x itself, base = 0,
            without the residual).
        """
        n, t, d = x.shape
        x = torch.nan_to_num(torch.where(mask[..., None], x, torch.zeros_like(x)))
        base = self.base(x, mask, base)  # (n, T, 5)
        memory = self.encode(x, mask, phone, base).repeat_interleave(samples, dim=0)  # (n k, S, D)
        use_wb = write_back and self.cfg.use_visual
        s = self._residual_scale(size, mask)  # float or (n, 1 or T, 5)
        known = ((x - base) / s).repeat_interleave(samples, dim=0)  # exactly 0 on seen frames
        r = sample_loop(
            self.denoiser.bind(memory),  # memory K/V projected once
            scheduler,
            (n * samples, t, d),
            known=known if use_wb else None,
            mask=mask.repeat_interleave(samples, dim=0) if use_wb else None,
            generator=generator,
            device=x.device,
            x_T=x_T,
        ).view(n, samples, t, d)
        s = s if isinstance(s, float) else s[:, None]  # (n, 1, 1 or T, 5) over the samples
        return base[:, None] + s * r

    def forward(self, *args, **kwargs) -> torch.Tensor:  # noqa: ANN002, ANN003
        """The training loss (so DistributedDataParallel's forward hooks see it)."""
        return self.loss(*args, **kwargs)

    def training_mask(self, batch: int, generator: torch.Generator | None) -> torch.Tensor:
        ratio = None if self.cfg.use_rms else self.cfg.fixed_mask_ratio
        return random_mask(batch, self.cfg.length, generator=generator, ratio=ratio)

    def loss(
        self,
        x0: torch.Tensor,
        mask: torch.Tensor,
        phone: torch.Tensor,
        *,
        context: torch.Tensor | None = None,
        group: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        base: torch.Tensor | None = None,
        size: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Weighted L2 loss of the denoiser at one random step k per window (on eps, or on
        the clean sample with prediction_type "sample"). The clean sample is r_0 = x0 - base
        (the residual, `base` from the seen frames only) or x0 itself (residual off).

        Args:
            x0: (B, T, 5) normalised layouts, every frame (the hidden ones are the targets);
            mask: (B, T) bool seen; phone: (B, T, C) normalised; base: (B, T, 5) the
            external (PDR) base, normalised, NaN where unavailable (see `base`); size: (B,)
            the residual factor k (`size_factor`), None: 1.
        Returns:
            scalar: sum_t w_t ||out_t - target_t||^2 / (5 sum_t w_t), w_t = 1 on hidden
            frames and `seen_loss_weight` on seen ones (1, or no visual input: the mean).
        """
        del context, group
        b = x0.shape[0]
        k = torch.randint(0, self.cfg.diffusion_steps, (b,), generator=generator).to(x0.device)
        eps = torch.randn(x0.shape, generator=generator).to(x0.device)
        b0 = self.base(x0, mask, base)  # from the seen frames of x0 only (and the PDR base)
        r0 = x0 - b0  # (B, T, 5); 0 on the seen frames with the residual
        if self.residual:
            r0 = r0 / self._residual_scale(size, mask)
        y = self.train_scheduler.add_noise(r0, eps, k)  # y_k = sqrt(a_bar) r0 + sqrt(1-a_bar) eps
        out = self.denoise(y, k, self.encode(x0, mask, phone, b0))
        target = r0 if self.cfg.prediction_type == "sample" else eps
        if self.cfg.seen_loss_weight == 1.0 or not self.cfg.use_visual:
            return F.mse_loss(out, target)
        w = torch.where(mask, self.cfg.seen_loss_weight, 1.0).to(out.dtype)[..., None]  # (B, T, 1)
        return ((out - target) ** 2 * w).sum() / (w.sum() * out.shape[-1]).clamp(min=1e-12)


def mid_config(**kw) -> LTrajDiffConfig:
    """MID baseline: a transformer diffusion model conditioned on the concatenated input,
    without TAM's encoder, LEM and MFM."""
    return LTrajDiffConfig(**{"use_tam": False, "use_lem": False, "use_mfm": False, **kw})

"""The paper's learned baselines, adapted as the paper adapts them, plus linear interpolation.

Every learned baseline reads the same per-frame input, the masked layouts concatenated with the
phone signal and the mask, I_t = [x_t * m_t (5), m_t (1), s_t (C)], and regresses the whole
window (B, T, 5) in the normalised space with an L2 loss over all frames:

- LSTMEncDec: LSTM encoder -> final state -> LSTM decoder over T learned step queries.
- TransformerEncDec: transformer encoder over I, transformer decoder over T learned queries.
- UNet1D: a 1-D convolutional U-Net over time (two down/up levels, skip connections).
- XTranslator (ViTag): a bidirectional LSTM encoder and an LSTM decoder that "translates" the
  input sequence frame by frame into the layout sequence (lite version, one modality pair).
- HiVTLite: HiVT's local temporal encoder per agent, then attention across the agents of the
  same scene window (a group) at each frame, keyed by their absolute positions, then a global
  temporal layer. Windows with no group partner attend only to themselves.
- MID is the diffusion network of trackfuse.predictor.model with TAM, LEM and MFM off
  (`mid_config`), sampled by the same scheduler.

The training-free references (linear interpolation / extrapolation, Kalman + RTS smoothing) are
trackfuse.fill.classic' `LinearInfiller` and `KalmanInfiller`; the experiments use those.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from trackfuse.config import Config, bounded
from trackfuse.predictor.model import LAYOUT_DIM, encoder

REGRESSION_MODELS = ("lstm", "transformer", "unet", "xtranslator", "hivt")


@dataclass(frozen=True, kw_only=True)
class BaselineConfig(Config):
    """Shared hyper-parameters of the regression baselines.

    Attributes:
        name: one of REGRESSION_MODELS.
        length: T; phone_dim: C; d_model: hidden width; n_heads; n_layers; d_ff; dropout.
        use_rms / fixed_mask_ratio: the training mask (as for LTrajDiff).
        use_mobile / use_visual: always on for baselines (kept for a uniform config).
    """

    name: str = "transformer"
    length: int = bounded(50, 2, 1000, integer=True)
    phone_dim: int = bounded(22, 0, 256, integer=True)
    d_model: int = bounded(64, 8, 1024, integer=True)
    n_heads: int = bounded(4, 1, 32, integer=True)
    n_layers: int = bounded(2, 1, 12, integer=True)
    d_ff: int = bounded(128, 8, 4096, integer=True)
    dropout: float = bounded(0.1, 0.0, 0.9)
    use_rms: bool = True
    fixed_mask_ratio: float = bounded(0.75, 0.0, 0.98)
    use_mobile: bool = True
    use_visual: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if self.name not in REGRESSION_MODELS:
            raise ValueError(f"unknown baseline {self.name!r}; choose from {REGRESSION_MODELS}")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")

    def to_dict(self) -> dict:
        return asdict(self)

    # the encoder/decoder transformer blocks read these LTrajDiff-named fields
    @property
    def n_enc_layers(self) -> int:
        return self.n_layers


def masked_input(x: torch.Tensor, mask: torch.Tensor, phone: torch.Tensor) -> torch.Tensor:
    """I = [x * m, m, s]: (B, T, 5 + 1 + C); hidden frames carry zeros."""
    x = torch.nan_to_num(torch.where(mask[..., None], x, torch.zeros_like(x)))
    return torch.cat([x, mask[..., None].to(x.dtype), phone], dim=-1)


class RegressionBaseline(nn.Module):
    """Common loss / training mask of the regression baselines."""

    kind = "regression"

    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.in_dim = LAYOUT_DIM + 1 + cfg.phone_dim

    def training_mask(self, batch: int, generator: torch.Generator | None) -> torch.Tensor:
        from trackfuse.predictor.model import random_mask

        ratio = None if self.cfg.use_rms else self.cfg.fixed_mask_ratio
        return random_mask(batch, self.cfg.length, generator=generator, ratio=ratio)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        """(B, T, 5) normalised layouts for the whole window."""
        raise NotImplementedError

    def forward(self, *args, **kwargs) -> torch.Tensor:  # noqa: ANN002, ANN003
        """The training loss (so DistributedDataParallel's forward hooks see it)."""
        return self.loss(*args, **kwargs)

    def loss(self, x, mask, phone, *, context=None, group=None, generator=None) -> torch.Tensor:  # noqa: ANN001
        """L2 over every frame of the window (the paper's baselines)."""
        del generator
        return F.mse_loss(self.predict(x, mask, phone, context=context, group=group), x)


class LSTMEncDec(RegressionBaseline):
    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__(cfg)
        d = cfg.d_model
        self.fc_in = nn.Linear(self.in_dim, d)
        self.enc = nn.LSTM(
            d, d, cfg.n_layers, batch_first=True, dropout=cfg.dropout if cfg.n_layers > 1 else 0.0
        )
        self.queries = nn.Parameter(torch.randn(1, cfg.length, d) * 0.02)
        self.dec = nn.LSTM(
            d, d, cfg.n_layers, batch_first=True, dropout=cfg.dropout if cfg.n_layers > 1 else 0.0
        )
        self.fc_out = nn.Linear(d, LAYOUT_DIM)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        _, state = self.enc(self.fc_in(masked_input(x, mask, phone)))  # (L, B, D) x2
        q = self.queries[:, : x.shape[1]].expand(x.shape[0], -1, -1)  # (B, T, D)
        h, _ = self.dec(q, state)  # (B, T, D)
        return self.fc_out(h)  # (B, T, 5)


class TransformerEncDec(RegressionBaseline):
    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__(cfg)
        d = cfg.d_model
        self.fc_in = nn.Linear(self.in_dim, d)
        self.pos = nn.Parameter(torch.randn(1, cfg.length, d) * 0.02)
        self.queries = nn.Parameter(torch.randn(1, cfg.length, d) * 0.02)
        self.enc = encoder(cfg, cfg.n_layers)
        layer = nn.TransformerDecoderLayer(
            d, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
        )
        self.dec = nn.TransformerDecoder(layer, cfg.n_layers)
        self.norm = nn.LayerNorm(d)
        self.fc_out = nn.Linear(d, LAYOUT_DIM)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        t = x.shape[1]
        src = self.fc_in(masked_input(x, mask, phone)) + self.pos[:, :t]  # (B, T, D)
        tgt = self.queries[:, :t].expand(x.shape[0], -1, -1)
        memory = self.enc(src)  # (B, T, D)
        return self.fc_out(self.norm(self.dec(tgt, memory)))  # (B, T, 5)


class UNet1D(RegressionBaseline):
    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__(cfg)
        c = cfg.d_model

        def block(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(nn.Conv1d(i, o, 5, padding=2), nn.GroupNorm(8, o), nn.GELU(),
                                 nn.Conv1d(o, o, 5, padding=2), nn.GroupNorm(8, o), nn.GELU())  # fmt: skip

        self.inc = block(self.in_dim, c)
        self.down1 = block(c, 2 * c)
        self.down2 = block(2 * c, 2 * c)
        self.up1 = block(4 * c, c)
        self.up2 = block(2 * c, c)
        self.out = nn.Conv1d(c, LAYOUT_DIM, 1)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        h0 = self.inc(masked_input(x, mask, phone).transpose(1, 2))  # (B, c, T)
        h1 = self.down1(F.avg_pool1d(h0, 2, ceil_mode=True))  # (B, 2c, T/2)
        h2 = self.down2(F.avg_pool1d(h1, 2, ceil_mode=True))  # (B, 2c, T/4)
        u1 = F.interpolate(h2, size=h1.shape[-1], mode="linear", align_corners=False)
        u1 = self.up1(torch.cat([u1, h1], dim=1))  # (B, c, T/2)
        u2 = F.interpolate(u1, size=h0.shape[-1], mode="linear", align_corners=False)
        u2 = self.up2(torch.cat([u2, h0], dim=1))  # (B, c, T)
        return self.out(u2).transpose(1, 2)  # (B, T, 5)


class XTranslator(RegressionBaseline):
    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__(cfg)
        d = cfg.d_model
        self.fc_in = nn.Linear(self.in_dim, d)
        self.enc = nn.LSTM(d, d // 2, cfg.n_layers, batch_first=True, bidirectional=True)
        self.dec = nn.LSTM(d, d, 1, batch_first=True)
        self.fc_out = nn.Linear(d, LAYOUT_DIM)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        h, _ = self.enc(self.fc_in(masked_input(x, mask, phone)))  # (B, T, D)
        h, _ = self.dec(h)  # (B, T, D)
        return self.fc_out(h)


class HiVTLite(RegressionBaseline):
    def __init__(self, cfg: BaselineConfig) -> None:
        super().__init__(cfg)
        d = cfg.d_model
        self.fc_in = nn.Linear(self.in_dim, d)
        self.pos = nn.Parameter(torch.randn(1, cfg.length, d) * 0.02)
        self.local = encoder(cfg, cfg.n_layers)  # per-agent temporal encoder
        self.ctx = nn.Sequential(nn.Linear(LAYOUT_DIM, d), nn.GELU(), nn.Linear(d, d))
        self.cross = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.norm = nn.LayerNorm(d)
        self.glob = encoder(cfg, 1)
        self.fc_out = nn.Linear(d, LAYOUT_DIM)

    def predict(self, x, mask, phone, *, context=None, group=None) -> torch.Tensor:  # noqa: ANN001
        b, t, _ = x.shape
        h = self.local(self.fc_in(masked_input(x, mask, phone)) + self.pos[:, :t])  # (B, T, D)
        if group is None:
            group = torch.arange(b, device=x.device)
        ctx = self.ctx(torch.zeros(b, LAYOUT_DIM, device=x.device) if context is None else context)
        # agent-agent attention at every frame, only inside a group: (T, B, D) x (T, B, D)
        q = (h + ctx[:, None]).transpose(0, 1)  # (T, B, D)
        blocked = group[:, None] != group[None, :]  # (B, B) True = may not attend
        a, _ = self.cross(q, q, h.transpose(0, 1), attn_mask=blocked)
        h = self.norm(h + a.transpose(0, 1))  # (B, T, D)
        return self.fc_out(self.glob(h))  # (B, T, 5)


BASELINE_CLASSES: dict[str, type[RegressionBaseline]] = {
    "lstm": LSTMEncDec,
    "transformer": TransformerEncDec,
    "unet": UNet1D,
    "xtranslator": XTranslator,
    "hivt": HiVTLite,
}


def build_baseline(cfg: BaselineConfig) -> RegressionBaseline:
    return BASELINE_CLASSES[cfg.name](cfg)

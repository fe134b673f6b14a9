"""Normalisation of layouts and phone signals; the statistics travel inside checkpoints.

Decision (the spec leaves it open): layouts are made *relative to the last seen box* of the
window, then divided by per-component scales fitted on the training split:

    x_t = (l_t - l_anchor) / scale,   l_anchor = l at the last frame the camera saw

so the model is translation-invariant in the image and in depth, and one seen frame already
pins the box size (x = 0 there). All five components (cx, cy, w, h, depth) are treated alike.
The phone channels are z-scored per channel (mean / std over the finite training values);
a missing reading (NaN) becomes 0 after normalisation, i.e. "the training mean", and the
model also receives nothing else about it (the mask channel marks only camera frames).

A window without any seen frame has no anchor: `anchor` is NaN there, and fillers return NaN
for such a window (the Infiller contract).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from trackfuse.predictor.windows import Windows

LAYOUT_NAMES = ("cx", "cy", "w", "h", "depth")


def last_seen_index(mask: torch.Tensor) -> torch.Tensor:
    """(B, T) bool -> (B,) index of the last True frame (0 where none is True)."""
    t = mask.shape[1]
    idx = torch.arange(t, device=mask.device).expand_as(mask)
    return torch.where(mask, idx, torch.full_like(idx, -1)).amax(dim=1).clamp(min=0)


def anchor_of(layouts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, T, 5), (B, T) -> (B, 5) layout at the last seen frame; NaN rows where none is seen."""
    idx = last_seen_index(mask)
    anchor = layouts[torch.arange(layouts.shape[0], device=layouts.device), idx]  # (B, 5)
    none = ~mask.any(dim=1)
    return torch.where(none[:, None], torch.full_like(anchor, float("nan")), anchor)


@dataclass(frozen=True, eq=False)
class Prepared:
    """One batch in model space.

    Attributes:
        x: (B, T, 5) normalised layouts (targets; only seen frames are model input).
        mask: (B, T) bool seen frames.
        phone: (B, T, C) normalised phone signal.
        anchor: (B, 5) pixels/metres the output is relative to (NaN rows: no seen frame).
        context: (B, 5) z-scored absolute anchor (HiVT-lite's scene position); 0 where unknown.
        absolute: True when x is absolute (no visual input).
    """

    x: torch.Tensor
    mask: torch.Tensor
    phone: torch.Tensor
    anchor: torch.Tensor
    context: torch.Tensor
    absolute: bool = False


@dataclass(frozen=True, eq=False)
class Normalizer:
    """Per-component statistics (fitted on the training split).

    Attributes:
        layout_scale: (5,) scale of (layout - anchor), pixels x4 and metres.
        layout_mean, layout_std: (5,) absolute layout statistics, for the models that see no
            layout (the "w/o visual" ablation) and for the anchor feature of HiVT-lite.
        phone_mean: (C,) channel means; phone_std: (C,) channel standard deviations (>0).
        channels: names of the C phone channels.
    """

    layout_scale: NDArray[np.float64]
    phone_mean: NDArray[np.float64]
    phone_std: NDArray[np.float64]
    channels: tuple[str, ...]
    layout_mean: NDArray[np.float64] | None = None
    layout_std: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        scale = np.asarray(self.layout_scale, np.float64)
        mean = np.asarray(self.phone_mean, np.float64)
        std = np.asarray(self.phone_std, np.float64)
        if scale.shape != (5,) or not (np.isfinite(scale).all() and (scale > 0).all()):
            raise ValueError(f"Normalizer.layout_scale must be 5 positive numbers, got {scale}")
        c = len(self.channels)
        if mean.shape != (c,) or std.shape != (c,):
            raise ValueError(
                f"Normalizer phone stats must be ({c},), got {mean.shape}, {std.shape}"
            )
        if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
            raise ValueError("Normalizer phone stats must be finite with std > 0")
        object.__setattr__(self, "layout_scale", scale)
        lm = np.zeros(5) if self.layout_mean is None else np.asarray(self.layout_mean, np.float64)
        ls = np.ones(5) if self.layout_std is None else np.asarray(self.layout_std, np.float64)
        if lm.shape != (5,) or ls.shape != (5,) or not (np.isfinite(lm).all() and (ls > 0).all()):
            raise ValueError("Normalizer.layout_mean/layout_std must be 5 finite numbers, std > 0")
        object.__setattr__(self, "layout_mean", lm)
        object.__setattr__(self, "layout_std", ls)
        object.__setattr__(self, "phone_mean", mean)
        object.__setattr__(self, "phone_std", std)
        object.__setattr__(self, "channels", tuple(self.channels))

    @classmethod
    def fit(cls, windows: Windows, *, seed: int = 0, n_masks: int = 4) -> Normalizer:
        """Fit on training windows: layout scales from the RMS-masked relative layouts (the
        distribution the model sees), phone stats from all finite readings."""
        if len(windows) == 0:
            raise ValueError("Normalizer.fit needs at least one window")
        from trackfuse.predictor.model import random_mask  # the one RMS implementation

        gen = torch.Generator().manual_seed(seed)
        lay = torch.as_tensor(windows.layouts)
        rel = []
        for _ in range(n_masks):
            mask = random_mask(len(windows), windows.length, generator=gen)
            rel.append((lay - anchor_of(lay, mask)[:, None]).reshape(-1, 5))
        rel_all = torch.cat(rel).numpy()
        scale = np.sqrt(np.mean(rel_all**2, axis=0))
        scale = np.where(np.isfinite(scale) & (scale > 1e-6), scale, 1.0)
        flat = windows.phone.reshape(-1, windows.phone.shape[-1])
        with np.errstate(all="ignore"):
            mean = np.nanmean(np.where(np.isfinite(flat), flat, np.nan), axis=0)
            std = np.nanstd(np.where(np.isfinite(flat), flat, np.nan), axis=0)
        mean = np.where(np.isfinite(mean), mean, 0.0)
        std = np.where(np.isfinite(std) & (std > 1e-6), std, 1.0)
        flat_lay = windows.layouts.reshape(-1, 5)
        lay_std = flat_lay.std(axis=0)
        lay_std = np.where(lay_std > 1e-6, lay_std, 1.0)
        return cls(scale, mean, std, windows.channels, flat_lay.mean(axis=0), lay_std)

    # -- torch transforms (float32 tensors on any device) --------------------------------
    def layouts_to_model(
        self, layouts: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, 5) pixels/metres, (B, T) bool -> x (B, T, 5) normalised, anchor (B, 5).

        Hidden frames are transformed too (their values are the targets in training; at
        inference they are ignored). Rows without a seen frame come out NaN."""
        anchor = anchor_of(layouts, mask)
        scale = torch.as_tensor(self.layout_scale, dtype=layouts.dtype, device=layouts.device)
        return (layouts - anchor[:, None]) / scale, anchor

    def relative_to_model(self, layouts: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
        """(B, T, 5) pixels/metres -> normalised relative to a given (B, 5) anchor (the
        mapping of `layouts_to_model`, e.g. for a base filled outside the model; NaN stays
        NaN)."""
        scale = torch.as_tensor(self.layout_scale, dtype=layouts.dtype, device=layouts.device)
        return (layouts - anchor[:, None].to(layouts.dtype)) / scale

    def absolute_to_model(self, layouts: torch.Tensor) -> torch.Tensor:
        """(B, T, 5) or (B, 5) pixels/metres -> z-scored absolute layouts."""
        mean = torch.as_tensor(self.layout_mean, dtype=layouts.dtype, device=layouts.device)
        std = torch.as_tensor(self.layout_std, dtype=layouts.dtype, device=layouts.device)
        return (layouts - mean) / std

    def prepare(
        self,
        layouts: torch.Tensor,
        mask: torch.Tensor,
        phone: torch.Tensor,
        *,
        absolute: bool = False,
    ) -> Prepared:
        """Everything a model needs from raw (B, T, 5) layouts, (B, T) mask, (B, T, C) phone.

        absolute=True (models without the visual input): x is the z-scored absolute layout and
        `anchor` is the training mean layout, so the output needs no seen frame."""
        ph = self.phone_to_model(phone)
        if absolute:
            x = self.absolute_to_model(layouts)
            mean = torch.as_tensor(self.layout_mean, dtype=layouts.dtype, device=layouts.device)
            anchor = mean.expand(layouts.shape[0], 5)
            return Prepared(x, mask, ph, anchor, torch.zeros_like(anchor), True)
        x, anchor = self.layouts_to_model(layouts, mask)
        ctx = torch.nan_to_num(self.absolute_to_model(anchor))
        return Prepared(x, mask, ph, anchor, ctx, False)

    def layouts_from_model(self, x: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
        """Inverse of `layouts_to_model`: (B, T, 5) normalised, (B, 5) -> pixels/metres."""
        scale = torch.as_tensor(self.layout_scale, dtype=x.dtype, device=x.device)
        return x * scale + anchor[:, None]

    def output(self, x: torch.Tensor, prep: Prepared) -> torch.Tensor:
        """Model-space (B, T, 5) -> pixels/metres, the inverse of `prepare`."""
        if prep.absolute:
            std = torch.as_tensor(self.layout_std, dtype=x.dtype, device=x.device)
            return x * std + prep.anchor[:, None]
        return self.layouts_from_model(x, prep.anchor)

    def spread_from_model(self, s: torch.Tensor, absolute: bool = False) -> torch.Tensor:
        """A (B, T, 5) standard deviation in model units -> pixels/metres."""
        scale = self.layout_std if absolute else self.layout_scale
        return s * torch.as_tensor(scale, dtype=s.dtype, device=s.device)

    def phone_to_model(self, phone: torch.Tensor) -> torch.Tensor:
        """(B, T, C) raw -> z-scored, NaN/inf -> 0."""
        if phone.shape[-1] != len(self.channels):
            raise ValueError(
                f"phone has {phone.shape[-1]} channels, the model was trained on "
                f"{len(self.channels)}: {self.channels}"
            )
        mean = torch.as_tensor(self.phone_mean, dtype=phone.dtype, device=phone.device)
        std = torch.as_tensor(self.phone_std, dtype=phone.dtype, device=phone.device)
        z = (phone - mean) / std
        return torch.where(torch.isfinite(z), z, torch.zeros_like(z)).clamp(-10.0, 10.0)

    # -- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "layout": "relative_to_last_seen",
            "layout_scale": self.layout_scale.tolist(),
            "phone_mean": self.phone_mean.tolist(),
            "phone_std": self.phone_std.tolist(),
            "channels": list(self.channels),
            "layout_mean": self.layout_mean.tolist(),
            "layout_std": self.layout_std.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        if d.get("layout") != "relative_to_last_seen":
            raise ValueError(f"unknown layout normalisation {d.get('layout')!r}")
        return cls(
            np.asarray(d["layout_scale"]), np.asarray(d["phone_mean"]), np.asarray(d["phone_std"]),
            tuple(d["channels"]), np.asarray(d["layout_mean"]), np.asarray(d["layout_std"]),
        )  # fmt: skip

    def with_channels(self, channels: Sequence[str]) -> Normalizer:
        """Statistics restricted to `channels` (KeyError naming a missing one)."""
        missing = [c for c in channels if c not in self.channels]
        if missing:
            raise KeyError(f"channels {missing} have no statistics (have {self.channels})")
        cols = [self.channels.index(c) for c in channels]
        return Normalizer(
            self.layout_scale, self.phone_mean[cols], self.phone_std[cols], tuple(channels),
            self.layout_mean, self.layout_std,
        )  # fmt: skip

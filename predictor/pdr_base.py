"""The phone-dead-reckoning (PDR) residual base of LTrajDiff (config `base_kind="pdr"`).

With `base_kind="pdr"` the diffusion learns a correction on top of
`trackfuse.fill.pdr.PhoneBridgeInfiller` (the "pdr" filler: dead reckoning on the ground plane
from the phone's IMU, aligned to the seen boxes, linear where the phone cannot be used)
instead of on top of the model's own linear / velocity base (`model.residual_base`).

The base is computed here, in raw units (pixels, metres), with numpy, outside autograd: from
the layouts with the hidden frames blanked, the mask, the frame times, the phone (IMU first,
trackfuse.channels.PHONE_CHANNELS order) and the camera of each window's scene. Windows are
grouped by camera (one PhoneBridgeInfiller call per scene in the batch). The result is mapped
into the model's normalised space by `Normalizer.relative_to_model` (relative to the last seen
box, divided by the RMS scales: the same mapping as the layouts). Only cx, cy and h are taken
from the PDR fill (`PDR_COMPONENTS`); w and depth stay the internal base. Frames where the base
is not available come back NaN and the model uses its internal base there
(`LTrajDiff.base`): a window without a camera (or without a camera height), without a phone
or without the IMU channels, and the frames the filler leaves NaN.

`BASE_FILLER` are the settings of the filler used as the base: the defaults of
PhoneBridgeInfiller except that the extrapolation reaches the whole window (5 s; the default
stops at 3 s and would leave the last frames of short inputs to the internal base, a jump
in the base).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray

from trackfuse.channels import (
    BEARING_CHANNELS,
    BEARING_PHONE_CHANNELS,
    IMU_CHANNELS,
    PHONE_CHANNELS,
)

#: PhoneBridgeInfiller settings of the base (see the module docs)
BASE_FILLER: dict = {"max_gap_s": 1e6, "max_extrapolate_s": 1e6, "heading_max_s": 1e6}
#: the layout components (cx, cy, w, h, depth) the base takes from the PDR fill; the others
#: (w, depth) stay the internal base. Measured on the simulated val windows (RMS masks): the
#: PDR width (metric width x fx / depth) and depth (geometric, scaled) are worse than linear
#: interpolation of the seen ones (normalised RMS 0.27 vs 0.17 and 0.16 vs 0.10), while its
#: cx is better; cx, cy, h from PDR and w, depth internal gave MSE-T 389 / IoU-D 0.924 /
#: depth RMSE 0.29 m against 394 / 0.913 / 0.43 m for all five from PDR (internal alone:
#: 454 / 0.913 / 0.29 m).
PDR_COMPONENTS = (0, 1, 3)


def full_phone(phone: NDArray | None, channels: Sequence[str]) -> NDArray | None:
    """(N, T, C) in `channels` order -> (N, T, 22) in PHONE_CHANNELS order (NaN for the
    channels not given), or (N, T, 24) BEARING_PHONE_CHANNELS when `channels` has the bearing
    channels (the PDR fill then walks along the bearing where its own fit cannot,
    `PhoneBridgeInfiller.fill`); None when `phone` is None or no IMU channel is among
    `channels`."""
    if phone is None:
        return None
    channels = tuple(channels)
    if not any(c in channels for c in IMU_CHANNELS):
        return None
    phone = np.asarray(phone, np.float64)
    names = (
        BEARING_PHONE_CHANNELS if all(c in channels for c in BEARING_CHANNELS) else PHONE_CHANNELS
    )
    if channels == tuple(names):
        return phone
    out = np.full((*phone.shape[:2], len(names)), np.nan)
    for j, c in enumerate(channels):
        if c in names:
            out[..., names.index(c)] = phone[..., j]
    return out


def pdr_base_raw(
    layouts: NDArray,
    mask: NDArray,
    times: NDArray,
    phone: NDArray | None,
    cameras: Sequence[object | None],
    *,
    valid: NDArray | None = None,
    image_size: tuple[float, float] | None = None,
    filler_kwargs: dict | None = None,
    components: Sequence[int] | None = PDR_COMPONENTS,
) -> NDArray[np.float64]:
    """The PDR fill of every window under `mask`, raw units; NaN where it is not available
    and in the components not in `components` (default `PDR_COMPONENTS`; None: all five).

    Args:
        layouts: (N, T, 5) pixels / metres (hidden frames are not read: blanked here).
        mask: (N, T) bool seen; times: (N, T) seconds; valid: (N, T) (default all True).
        phone: (N, T, 22) PHONE_CHANNELS order or (N, T, 24) BEARING_PHONE_CHANNELS (see
            `full_phone`), or None.
        cameras: (N,) the camera of each window (None: no base for that window).
        filler_kwargs: PhoneBridgeInfiller settings (default `BASE_FILLER`).
    Returns:
        (N, T, 5) float64: the filler's layouts (equal to `layouts` on the seen frames), NaN
        for windows without camera / phone / seen frame, and where the filler gives NaN.
    """
    from trackfuse.fill.base import InfillBatch
    from trackfuse.fill.pdr import PhoneBridgeInfiller

    layouts = np.asarray(layouts, np.float64)
    n, t, _ = layouts.shape
    mask = np.asarray(mask, bool)
    out = np.full((n, t, 5), np.nan)
    if phone is None or n == 0:
        return out
    valid = np.ones((n, t), bool) if valid is None else np.asarray(valid, bool)
    seen = mask & valid & np.isfinite(layouts).all(axis=2)
    blank = np.where(seen[..., None], layouts, np.nan)
    times = np.asarray(times, np.float64)
    phone = np.asarray(phone, np.float64)
    groups: dict[int, tuple[object, list[int]]] = {}
    for i, cam in enumerate(cameras):
        if cam is None or getattr(cam, "height_m", None) is None:
            continue
        groups.setdefault(id(cam), (cam, []))[1].append(i)
    kw = BASE_FILLER if filler_kwargs is None else filler_kwargs
    for cam, rows in groups.values():
        idx = np.asarray(rows)
        idx = idx[seen[idx].any(axis=1)]
        if len(idx) == 0:
            continue
        batch = InfillBatch(blank[idx], seen[idx], times[idx], valid[idx], phone[idx],
                            image_size=image_size)  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out[idx] = PhoneBridgeInfiller(camera=cam, **kw).fill(batch).layouts
    out[~valid] = np.nan
    if components is not None:
        drop = [j for j in range(5) if j not in set(components)]
        out[..., drop] = np.nan
    return out


def to_model_space(normalizer: object, raw: NDArray, anchor: torch.Tensor) -> torch.Tensor:
    """A raw (B, T, 5) base -> the model's normalised space, relative to the same anchor
    (the last seen box) as the layouts (`Normalizer.relative_to_model`); NaN stays NaN."""
    t = torch.as_tensor(raw, dtype=anchor.dtype, device=anchor.device)
    return normalizer.relative_to_model(t, anchor)  # type: ignore[attr-defined]


class PdrBaseSource:
    """The PDR base of windows of one `Windows` set (training / validation), for index
    batches under masks drawn later: keeps the arrays the filler reads (phone in
    PHONE_CHANNELS order, each window's camera)."""

    def __init__(self, windows: object) -> None:
        self.layouts = windows.layouts  # type: ignore[attr-defined]
        self.times = windows.times  # type: ignore[attr-defined]
        self.phone = full_phone(windows.phone, windows.channels)  # type: ignore[attr-defined]
        self.cameras = windows.row_cameras()  # type: ignore[attr-defined]

    @property
    def available(self) -> bool:
        """False when no window can have a PDR base (no IMU channel or no camera)."""
        return self.phone is not None and any(
            c is not None and getattr(c, "height_m", None) is not None for c in self.cameras
        )

    def raw(self, idx: NDArray, mask: NDArray) -> NDArray[np.float64]:
        """(len(idx), T, 5) raw PDR base of windows `idx` under `mask` (len(idx), T)."""
        idx = np.asarray(idx, np.int64)
        mask = np.asarray(mask, bool)
        if not self.available:
            return np.full((*mask.shape, 5), np.nan)
        return pdr_base_raw(self.layouts[idx], mask, self.times[idx], self.phone[idx],
                            [self.cameras[i] for i in idx])  # fmt: skip

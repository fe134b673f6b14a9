"""The one gap-filling interface (DESIGN.md): every filler, from linear interpolation to
LTrajDiff, takes a batch of windows and returns the filled layouts. The tracker never knows
which one it holds; calls are batched (all gaps of a frame in one call).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class InfillBatch:
    """B windows of T frames each.

    Attributes:
        layouts: (B, T, 5) [cx, cy, w, h, depth]; values where `mask` is False are ignored
            (they may be NaN).
        mask: (B, T) bool, True where the camera saw the box (the conditioning frames).
        times: (B, T) seconds of each frame (irregular spacing allowed).
        valid: (B, T) bool, False for padding frames of windows shorter than T.
        phone: optional (B, T, C) phone features (trackfuse.channels.PHONE_CHANNELS by
            default), NaN where missing; None when no phone is matched.
        image_size: optional (width, height) pixels, for fillers that reason about the frame edge.
    """

    layouts: NDArray[np.float64]
    mask: NDArray[np.bool_]
    times: NDArray[np.float64]
    valid: NDArray[np.bool_]
    phone: NDArray[np.float64] | None = None
    image_size: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        lay = np.asarray(self.layouts, dtype=np.float64)
        if lay.ndim != 3 or lay.shape[2] != 5:
            raise ValueError(f"InfillBatch.layouts must be (B, T, 5), got {lay.shape}")
        b, t, _ = lay.shape
        for name in ("mask", "times", "valid"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (b, t):
                raise ValueError(f"InfillBatch.{name} must be ({b}, {t}), got {arr.shape}")
        if self.phone is not None:
            ph = np.asarray(self.phone, dtype=np.float64)
            if ph.ndim != 3 or ph.shape[:2] != (b, t):
                raise ValueError(f"InfillBatch.phone must be ({b}, {t}, C), got {ph.shape}")
            object.__setattr__(self, "phone", ph)
        object.__setattr__(self, "layouts", lay)
        object.__setattr__(self, "mask", np.asarray(self.mask, dtype=bool))
        object.__setattr__(self, "valid", np.asarray(self.valid, dtype=bool))
        object.__setattr__(self, "times", np.asarray(self.times, dtype=np.float64))

    @property
    def shape(self) -> tuple[int, int]:
        return self.layouts.shape[0], self.layouts.shape[1]

    @classmethod
    def pack(
        cls,
        rows: Sequence[tuple[NDArray, NDArray, NDArray, NDArray | None]],
        image_size: tuple[float, float] | None = None,
        *,
        length: int | None = None,
        phone_channels: int | None = None,
    ) -> InfillBatch:
        """A batch from per-track rows of different lengths (the one place batches are built).

        Args:
            rows: per window (layouts (n, 5), mask (n,), times (n,), phone (n, C) or None);
                n >= 1 frames, all of them valid.
            image_size: (width, height) pixels.
            length: T, the padded length (default: the longest row; at least that).
            phone_channels: C; with it the batch has a phone array, NaN where a row has no
                phone (None: no phone array).

        Padding frames are invalid, unseen, NaN, and repeat the row's last time.
        """
        b = len(rows)
        n_max = max((len(r[1]) for r in rows), default=0)
        t = n_max if length is None else int(length)
        if t < n_max:
            raise ValueError(f"InfillBatch.pack: a row of {n_max} frames exceeds length {t}")
        lay = np.full((b, t, 5), np.nan)
        mask = np.zeros((b, t), bool)
        valid = np.zeros((b, t), bool)
        times = np.zeros((b, t))
        phone = None if phone_channels is None else np.full((b, t, int(phone_channels)), np.nan)
        for i, (r_lay, r_mask, r_times, r_phone) in enumerate(rows):
            n = len(r_mask)
            lay[i, :n] = r_lay
            mask[i, :n] = r_mask
            valid[i, :n] = True
            times[i, :n] = r_times
            times[i, n:] = r_times[n - 1]
            if phone is not None and r_phone is not None:
                phone[i, :n] = r_phone
        return cls(lay, mask, times, valid, phone, image_size)


@dataclass(frozen=True, eq=False)
class InfillResult:
    """Filled windows.

    Attributes:
        layouts: (B, T, 5) layouts for every frame (seen frames may be kept or smoothed).
        spread: optional (B, T, 5) per-frame standard deviation (from several samples).
    """

    layouts: NDArray[np.float64]
    spread: NDArray[np.float64] | None = None


class Infiller(ABC):
    """Fills the hidden frames of a batch of windows.

    A window with no visible frame has nothing to anchor it: fillers return NaN layouts
    there, unless they document otherwise (phone-conditioned fillers may use the phone).
    """

    name: str = "infiller"

    @abstractmethod
    def fill(self, batch: InfillBatch) -> InfillResult:
        """Return (B, T, 5) layouts for every valid frame of every window."""


def neighbours(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For (B, T) masks: index of the previous and next True frame at each frame (-1 / T)."""
    b, t = mask.shape
    idx = np.broadcast_to(np.arange(t), (b, t))
    prev = np.maximum.accumulate(np.where(mask, idx, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(mask, idx, t)[:, ::-1], axis=1)[:, ::-1]
    return prev, nxt

"""The one gap-filling interface (DESIGN.md): every filler, from linear interpolation to
LTrajDiff, takes a batch of windows and returns the filled layouts. The tracker never knows
which one it holds; calls are batched (all gaps of a frame in one call).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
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

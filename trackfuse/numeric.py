"""Small array reductions shared by the phone matcher and the fillers, in the one form that
is fast on the many small arrays they see."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = ["row_nanmedian"]


def row_nanmedian(a: ArrayLike) -> F64:
    """np.nanmedian(a, axis=-1) for (..., T), NaN for all-NaN rows, without numpy's per-row
    masked-array path (which dominates on small arrays: the PDR fill's batches, the learned
    matching function's windows): the sorted row's middle value, or the mean of its two
    middle values. Identical values, in float64 (tests/test_bridge.py checks it against
    numpy, 1-D to 3-D, infinities and empty rows included)."""
    a = np.asarray(a, np.float64)
    if a.shape[-1:] == (0,):  # numpy: the median of nothing is NaN
        return np.full(a.shape[:-1], np.nan)
    # rows flattened to (B, T): plain fancy indexing, cheaper than take_along_axis per call
    s = np.sort(a.reshape(-1, a.shape[-1]), axis=-1)  # NaN last, as numpy sorts
    n = (~np.isnan(s)).sum(axis=-1)
    r = np.arange(s.shape[0])
    lo, hi = np.maximum((n - 1) // 2, 0), np.maximum(n // 2, 0)
    with np.errstate(invalid="ignore"):
        out = (s[r, lo] + s[r, hi]) / 2.0
    return np.where(n > 0, out, np.nan).reshape(a.shape[:-1])

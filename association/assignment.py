"""The one assignment function every matching stage calls (DESIGN.md)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment


def linear_assignment(
    cost: ArrayLike, thresh: float = np.inf
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Minimum-cost assignment of rows to columns with a gate.

    Args:
        cost: (N, M) cost matrix. NaN or +inf means "may not pair" (motmetrics' convention).
        thresh: pairs whose cost exceeds `thresh` are not matched. Raising it accepts
            worse pairs (fewer unmatched, more wrong matches).

    Returns:
        matches (K, 2) [row, col], unmatched rows (N-K,), unmatched cols (M-K,), sorted.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"cost must be 2-D, got shape {c.shape}")
    n, m = c.shape
    if n == 0 or m == 0:
        return np.zeros((0, 2), dtype=np.int64), np.arange(n), np.arange(m)
    allowed = np.isfinite(c) & (c <= thresh)
    if not allowed.any():
        return np.zeros((0, 2), dtype=np.int64), np.arange(n), np.arange(m)
    # Forbidden pairs cost more than any whole set of allowed pairs, so the solver uses as
    # many allowed pairs as it can, then minimises their cost; forbidden pairs are dropped.
    forbidden = (np.abs(c[allowed]).max() + 1.0) * (min(n, m) + 1)
    work = np.where(allowed, c, forbidden)
    rows, cols = linear_sum_assignment(work)
    keep = allowed[rows, cols]
    matches = np.stack([rows[keep], cols[keep]], axis=1).astype(np.int64)
    row_free = np.ones(n, dtype=bool)
    row_free[matches[:, 0]] = False
    col_free = np.ones(m, dtype=bool)
    col_free[matches[:, 1]] = False
    return matches, np.flatnonzero(row_free), np.flatnonzero(col_free)

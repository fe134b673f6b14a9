"""The LTrajDiff paper's trajectory metrics on layout arrays [cx, cy, w, h, depth].

Layouts are arrays (..., 5): centre x, centre y, width, height in pixels, depth in metres.
`mask` (...,) selects the frames to evaluate (e.g. the hidden frames, or all frames); say
which with every number.

- MSE-T: mean over the selected frames of the squared error summed over the layout
  components, sum_k (p_k - q_k)^2. Units: pixels^2 (plus metres^2 for depth) unless `scale`
  divides the components first (e.g. by the image size to get a normalised space).
- IoU-D: IoU(box, box_hat) * (1 - |d - d_hat| / max(d, d_hat)), the evident intent of the
  paper (its printed formula rewards depth error). Unclamped by default; `clamped=True` clamps
  both factors below at 0.1, as the paper's prototype did (which inflates poor predictions).
  Where the true depth is NaN (no depth ground truth) the depth factor is 1 (plain IoU);
  where only the predicted depth is NaN the depth factor is 0 (a prediction that gives no
  depth is wrong about it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.boxes import cxcywh_to_xyxy, iou_paired

__all__ = ["iou_d", "iou_d_per_frame", "mse_t", "mse_t_per_frame"]

CLAMP_FLOOR = 0.1


def _layouts(pred: ArrayLike, true: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    p = np.asarray(pred, dtype=np.float64)
    q = np.asarray(true, dtype=np.float64)
    if p.shape != q.shape or p.shape[-1:] != (5,):
        raise ValueError(
            f"layouts must be aligned arrays (..., 5) [cx, cy, w, h, depth]; got {p.shape} "
            f"and {q.shape}"
        )
    return p, q


def _masked_mean(values: NDArray[np.float64], mask: ArrayLike | None) -> float:
    if mask is None:
        m = np.ones(values.shape, dtype=bool)
    else:
        m = np.asarray(mask, dtype=bool)
        if m.shape != values.shape:
            raise ValueError(f"mask has shape {m.shape}, expected {values.shape}")
    n = int(m.sum())
    return float(values[m].sum() / n) if n else float("nan")


def mse_t_per_frame(
    pred: ArrayLike, true: ArrayLike, *, scale: ArrayLike | None = None, dims: slice | None = None
) -> NDArray[np.float64]:
    """Squared layout error per frame, (...,): sum over components of ((p - q) / scale)^2.

    Args:
        pred, true: (..., 5) layouts. scale: (5,) divisor per component (default 1).
        dims: which components to use (default all five; `slice(0, 4)` for the box only).
    """
    p, q = _layouts(pred, true)
    d = p - q
    if scale is not None:
        d = d / np.asarray(scale, dtype=np.float64)
    if dims is not None:
        d = d[..., dims]
    return (d * d).sum(axis=-1)


def mse_t(
    pred: ArrayLike,
    true: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    scale: ArrayLike | None = None,
    dims: slice | None = None,
) -> float:
    """MSE-T over the frames where `mask` (...,) is True (all frames when None); NaN if none.

    NaN components (e.g. missing true depth) make that frame NaN: select `dims` to leave them
    out.
    """
    return _masked_mean(mse_t_per_frame(pred, true, scale=scale, dims=dims), mask)


def iou_d_per_frame(
    pred: ArrayLike, true: ArrayLike, *, clamped: bool = False
) -> NDArray[np.float64]:
    """IoU-D per frame, (...,) in [0, 1] (in [0.01, 1] when clamped)."""
    p, q = _layouts(pred, true)
    iou = iou_paired(cxcywh_to_xyxy(p[..., :4]), cxcywh_to_xyxy(q[..., :4]))
    d_hat, d = p[..., 4], q[..., 4]
    big = np.maximum(d, d_hat)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(big > 0, np.abs(d - d_hat) / big, 0.0)
    depth_factor = 1.0 - rel
    depth_factor = np.where(np.isnan(d_hat), 0.0, depth_factor)
    depth_factor = np.where(np.isnan(d), 1.0, depth_factor)
    if clamped:
        iou = np.maximum(iou, CLAMP_FLOOR)
        depth_factor = np.maximum(depth_factor, CLAMP_FLOOR)
    return iou * depth_factor


def iou_d(
    pred: ArrayLike, true: ArrayLike, mask: ArrayLike | None = None, *, clamped: bool = False
) -> float:
    """Mean IoU-D over the frames where `mask` (...,) is True (all when None); NaN if none."""
    return _masked_mean(iou_d_per_frame(pred, true, clamped=clamped), mask)

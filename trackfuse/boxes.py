"""Box conversions: the one module that owns xyxy / tlwh / cxcywh / layout.

All functions are vectorised over leading dimensions: boxes are arrays of shape (..., 4)
in pixels, layouts are (..., 5) = [cx, cy, w, h, depth] (pixels x4, metres). Inputs are not
modified; outputs are new float64 arrays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def _as4(boxes: ArrayLike) -> F64:
    b = np.asarray(boxes, dtype=np.float64)
    if b.shape[-1:] != (4,):
        raise ValueError(f"boxes must have shape (..., 4), got {b.shape}")
    return b


def tlwh_to_xyxy(tlwh: ArrayLike) -> F64:
    """[left, top, width, height] -> [x1, y1, x2, y2], shape (..., 4)."""
    b = _as4(tlwh)
    return np.concatenate([b[..., :2], b[..., :2] + b[..., 2:]], axis=-1)


def xyxy_to_tlwh(xyxy: ArrayLike) -> F64:
    """[x1, y1, x2, y2] -> [left, top, width, height], shape (..., 4)."""
    b = _as4(xyxy)
    return np.concatenate([b[..., :2], b[..., 2:] - b[..., :2]], axis=-1)


def xyxy_to_cxcywh(xyxy: ArrayLike) -> F64:
    """[x1, y1, x2, y2] -> [cx, cy, w, h], shape (..., 4)."""
    b = _as4(xyxy)
    wh = b[..., 2:] - b[..., :2]
    return np.concatenate([b[..., :2] + wh / 2.0, wh], axis=-1)


def cxcywh_to_xyxy(cxcywh: ArrayLike) -> F64:
    """[cx, cy, w, h] -> [x1, y1, x2, y2], shape (..., 4)."""
    b = _as4(cxcywh)
    half = b[..., 2:] / 2.0
    return np.concatenate([b[..., :2] - half, b[..., :2] + half], axis=-1)


def tlwh_to_cxcywh(tlwh: ArrayLike) -> F64:
    """[left, top, width, height] -> [cx, cy, w, h], shape (..., 4)."""
    return xyxy_to_cxcywh(tlwh_to_xyxy(tlwh))


def cxcywh_to_tlwh(cxcywh: ArrayLike) -> F64:
    """[cx, cy, w, h] -> [left, top, width, height], shape (..., 4)."""
    b = _as4(cxcywh)
    return np.concatenate([b[..., :2] - b[..., 2:] / 2.0, b[..., 2:]], axis=-1)


def xyxy_to_layout(xyxy: ArrayLike, depth: ArrayLike) -> F64:
    """Boxes (..., 4) xyxy and depth (...,) metres -> layouts (..., 5) [cx, cy, w, h, depth]."""
    c = xyxy_to_cxcywh(xyxy)
    d = np.broadcast_to(np.asarray(depth, dtype=np.float64), c.shape[:-1])
    return np.concatenate([c, d[..., None]], axis=-1)


def layout_to_xyxy(layout: ArrayLike) -> F64:
    """Layouts (..., 5) -> boxes (..., 4) xyxy pixels (depth dropped)."""
    lay = np.asarray(layout, dtype=np.float64)
    if lay.shape[-1:] != (5,):
        raise ValueError(f"layouts must have shape (..., 5), got {lay.shape}")
    return cxcywh_to_xyxy(lay[..., :4])


def layout_to_tlwh(layout: ArrayLike) -> F64:
    """Layouts (..., 5) -> boxes (..., 4) tlwh pixels (depth dropped)."""
    return xyxy_to_tlwh(layout_to_xyxy(layout))


def tlwh_to_layout(tlwh: ArrayLike, depth: ArrayLike) -> F64:
    """Boxes (..., 4) tlwh and depth (...,) -> layouts (..., 5)."""
    return xyxy_to_layout(tlwh_to_xyxy(tlwh), depth)


def iou_matrix(a_xyxy: ArrayLike, b_xyxy: ArrayLike) -> F64:
    """Pairwise IoU of boxes a (N, 4) and b (M, 4), xyxy pixels -> (N, M) in [0, 1].

    Degenerate boxes (zero area) have IoU 0 with everything.
    """
    a = _as4(a_xyxy).reshape(-1, 4)
    b = _as4(b_xyxy).reshape(-1, 4)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0.0, None).prod(axis=-1)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0.0, None).prod(axis=-1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0.0, None).prod(axis=-1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / union, 0.0)
    return out


def iou_paired(a_xyxy: ArrayLike, b_xyxy: ArrayLike) -> F64:
    """Element-wise IoU of aligned boxes a (..., 4) and b (..., 4) -> (...)."""
    a = _as4(a_xyxy)
    b = _as4(b_xyxy)
    lt = np.maximum(a[..., :2], b[..., :2])
    rb = np.minimum(a[..., 2:], b[..., 2:])
    inter = np.clip(rb - lt, 0.0, None).prod(axis=-1)
    area_a = np.clip(a[..., 2:] - a[..., :2], 0.0, None).prod(axis=-1)
    area_b = np.clip(b[..., 2:] - b[..., :2], 0.0, None).prod(axis=-1)
    union = area_a + area_b - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def clip_xyxy(xyxy: ArrayLike, width: float, height: float) -> F64:
    """Clip boxes (..., 4) to the image [0, width] x [0, height]."""
    b = _as4(xyxy).copy()
    b[..., 0::2] = np.clip(b[..., 0::2], 0.0, width)
    b[..., 1::2] = np.clip(b[..., 1::2], 0.0, height)
    return b


def inside_image(xyxy: ArrayLike, width: float, height: float) -> NDArray[np.bool_]:
    """True where a box (..., 4) overlaps the image [0, width] x [0, height] with positive area."""
    b = _as4(xyxy)
    return (b[..., 2] > 0) & (b[..., 0] < width) & (b[..., 3] > 0) & (b[..., 1] < height)

"""The `Detector` protocol and the frame checks and NMS that every image detector shares.

A detector turns one camera frame into one `Detections` (boxes xyxy pixels of the frame it
was given, scores, classes, depth). Frame conventions, the same for every detector here:

- A frame is an (H, W, 3) BGR image (OpenCV's order), the form `cv2.VideoCapture.read` and
  `Sequence.read_frame` return.
- `None` or a zero-size array is "no frame" (a dropped or unreadable frame): image
  detectors return `Detections.empty()` and do not update any internal state. Detectors
  that read boxes from a file ignore the frame altogether.
- Grayscale frames, (H, W) or (H, W, 1), are converted to BGR; (H, W, 4) BGRA frames lose
  their alpha channel.
- dtype: uint8 is used as is; uint16 is scaled to 0-255 (divided by 257); bool becomes
  0/255; float16/32/64 frames are taken as intensities in [0, 1] (the convention of
  skimage and of `cv2.dnn` blobs), clipped and scaled to 0-255. Any other dtype (signed or
  wider integers, complex, object), a NaN in a float frame, or any other shape raises
  `TypeError` / `ValueError` naming the problem.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.types import Detections

__all__ = ["Detector", "PERSON_CLASS", "as_bgr_uint8", "nms"]

PERSON_CLASS = 0  # the class id trackfuse's own detectors give people (COCO's "person")


@runtime_checkable
class Detector(Protocol):
    """Anything that turns a frame into that frame's detections.

    `detect(frame, frame_index)`:
        frame: (H, W, 3) BGR image, or None / zero-size for "no frame" (see module docs).
        frame_index: the frame number, 1-based as in MOTChallenge files; detectors that read
            precomputed boxes look it up, image detectors may use it for warm-up bookkeeping.
        Returns: `Detections` with boxes in the frame's pixel coordinates.
    """

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections: ...


def as_bgr_uint8(frame: np.ndarray | None) -> NDArray[np.uint8] | None:
    """Check a frame and bring it to (H, W, 3) uint8 BGR, or None for "no frame".

    See the module docstring for the accepted shapes and dtypes; the input is never
    modified (a new array is returned whenever a conversion was needed).
    """
    if frame is None:
        return None
    if not isinstance(frame, np.ndarray):
        raise TypeError(f"frame must be a numpy array or None, got {type(frame).__name__}")
    if frame.size == 0:
        return None
    img = _to_uint8(frame)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 3:
        return np.ascontiguousarray(img)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    raise ValueError(
        f"frame must have shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), got {frame.shape}"
    )


def _to_uint8(frame: np.ndarray) -> NDArray[np.uint8]:
    dt = frame.dtype
    if dt == np.uint8:
        return frame
    if dt == np.bool_:
        return frame.astype(np.uint8) * np.uint8(255)
    if dt == np.uint16:
        return (frame.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    if np.issubdtype(dt, np.floating):
        if np.isnan(frame).any():
            raise ValueError("frame contains NaN; float frames must be intensities in [0, 1]")
        scaled = np.clip(frame.astype(np.float32), 0.0, 1.0) * 255.0 + 0.5
        return scaled.astype(np.uint8)
    raise TypeError(
        f"frame dtype {dt} is not supported; use uint8 (0-255), uint16, bool or float in [0, 1]"
    )


def nms(boxes_xyxy: ArrayLike, scores: ArrayLike, iou_threshold: float) -> NDArray[np.int64]:
    """Greedy non-maximum suppression (cv2.dnn.NMSBoxes) -> kept indices, best score first.

    Args:
        boxes_xyxy: (N, 4) xyxy pixels.
        scores: (N,) any scale (higher is better).
        iou_threshold: a box is dropped when its IoU with a better kept box exceeds this.
            Raising it keeps more overlapping boxes (more duplicates, fewer merged neighbours).

    Returns:
        (K,) int64 indices into the inputs.
    """
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(b) != len(s):
        raise ValueError(f"nms: {len(b)} boxes but {len(s)} scores")
    if not 0.0 <= iou_threshold <= 1.0:
        raise ValueError(f"nms: iou_threshold must be in [0, 1], got {iou_threshold}")
    if len(b) == 0:
        return np.zeros(0, dtype=np.int64)
    tlwh = np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1)
    # NMSBoxes wants scores above a threshold >= 0; shifting them (order kept) to >= 1 makes
    # this function only suppress: callers filter scores themselves.
    shifted = s - s.min() + 1.0
    keep = cv2.dnn.NMSBoxes(tlwh.tolist(), shifted.tolist(), 0.0, float(iou_threshold))
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    return keep[np.argsort(-s[keep], kind="stable")]

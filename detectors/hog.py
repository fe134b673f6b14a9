"""OpenCV's HOG + linear SVM people detector (Dalal & Triggs), for real video on CPU.

`cv2.HOGDescriptor_getDefaultPeopleDetector()` is the 64x128 INRIA person model. The frame
is resized by a processing scale (by default down to at most `max_width` pixels wide: a
1920-wide frame is searched at 960), the window slides with `win_stride` over an image
pyramid with step `scale`, every window whose SVM margin exceeds `hit_threshold` is kept
(OpenCV's own grouping is off), and greedy NMS at `nms_iou` removes duplicates.

The window of the INRIA model holds the person with a margin (about 16 px of 128 above and
below, a fifth of the width each side), so with `tighten=True` (default) each window is
shrunk to the person inside it (`TIGHTEN_MARGINS`), which is what MOTChallenge boxes hold.

Score: the SVM margin m (distance to the decision plane, 0 on the boundary, about 3 for a
clear upright person) is mapped to [0, 1) as 1 - exp(-m), monotone: m = 0.5 -> 0.39,
m = 1 -> 0.63, m = 2 -> 0.86. Only boxes with m >= `min_margin` are returned.

Smallest person found: 128 / process-scale pixels tall (about 256 px with the 960-wide
default on 1920 video); set `process_scale` > 1 to find smaller people (slower).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from trackfuse.config import Config, bounded
from trackfuse.detectors.base import PERSON_CLASS, as_bgr_uint8, nms
from trackfuse.types import Detections

__all__ = ["HOGConfig", "HOGDetector", "TIGHTEN_MARGINS"]

# (left, top, right, bottom) fractions of the 64x128 window outside the person.
TIGHTEN_MARGINS = (0.2, 0.1, 0.2, 0.08)


@dataclass(frozen=True, kw_only=True)
class HOGConfig(Config):
    """Settings of `HOGDetector`.

    Attributes:
        process_scale: resize factor applied before detection; None picks
            min(1, max_width / frame width). Raising it finds smaller people, slower
            (time grows with the square of the scale).
        max_width: the width that `process_scale=None` scales down to.
        win_stride: window step in pixels (a multiple of the 8 px block stride). Smaller
            steps localise better and find more people, slower.
        padding: pixels added around the image so windows can reach its borders.
        scale: pyramid step (> 1). Closer to 1 tries more sizes (better recall, slower).
        hit_threshold: SVM margin below which windows are not even reported by OpenCV.
        min_margin: smallest SVM margin returned. Raising it trades recall for precision.
        nms_iou: NMS overlap threshold. Raising it keeps more overlapping boxes (more
            duplicates, but people close together survive).
        tighten: shrink windows to the person inside (see `TIGHTEN_MARGINS`).
    """

    process_scale: float | None = None
    max_width: int = bounded(
        960, 64, 1_000_000, "width process_scale=None scales down to, pixels", integer=True
    )
    win_stride: tuple[int, int] = (8, 8)
    padding: tuple[int, int] = (8, 8)
    scale: float = bounded(1.05, 1.0, 1e6, "pyramid step, > 1")
    hit_threshold: float = bounded(0.0, -1e6, 1e6, "SVM margin OpenCV reports windows above")
    min_margin: float = bounded(0.3, -1e6, 1e6, "smallest SVM margin returned")
    nms_iou: float = bounded(0.4, 0.0, 1.0, "NMS overlap threshold")
    tighten: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if not self.scale > 1.0:
            raise ValueError(f"HOGConfig.scale={self.scale} must be > 1 (pyramid step)")
        if self.process_scale is not None and not 0.0 < self.process_scale <= 4.0:
            raise ValueError(
                f"HOGConfig: process_scale must be in (0, 4], got {self.process_scale}"
            )
        if any(s <= 0 or s % 8 for s in self.win_stride):
            raise ValueError(f"HOGConfig: win_stride must be multiples of 8, got {self.win_stride}")
        if any(p < 0 for p in self.padding):
            raise ValueError(f"HOGConfig: padding must be >= 0, got {self.padding}")


class HOGDetector:
    """People boxes from OpenCV's default HOG people detector (stateless).

    `detect(frame, frame_index)` -> Detections (classes 0 = person, depth NaN), boxes in the
    input frame's pixels, best first. `last_margins` holds the raw SVM margins (K,).
    """

    def __init__(self, config: HOGConfig | None = None, **overrides: object) -> None:
        base = config or HOGConfig()
        if overrides:
            base = HOGConfig(**{**base.__dict__, **overrides})  # type: ignore[arg-type]
        self.config = base
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self.last_margins = np.zeros(0)

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        img = as_bgr_uint8(frame)
        self.last_margins = np.zeros(0)
        if img is None:
            return Detections.empty()
        c = self.config
        h, w = img.shape[:2]
        s = c.process_scale if c.process_scale is not None else min(1.0, c.max_width / w)
        work = img
        if s != 1.0:
            interp = cv2.INTER_AREA if s < 1.0 else cv2.INTER_LINEAR
            work = cv2.resize(
                img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=interp
            )
        if work.shape[0] < 128 or work.shape[1] < 64:
            return Detections.empty()  # smaller than one detection window
        rects, weights = self._hog.detectMultiScale(
            work,
            hitThreshold=c.hit_threshold,
            winStride=c.win_stride,
            padding=c.padding,
            scale=c.scale,
            groupThreshold=0,
        )
        if len(rects) == 0:
            return Detections.empty()
        tlwh = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
        margin = np.asarray(weights, dtype=np.float64).reshape(-1)
        ok = margin >= c.min_margin
        tlwh, margin = tlwh[ok], margin[ok]
        if c.tighten:
            left, top, right, bottom = TIGHTEN_MARGINS
            tlwh = np.stack(
                [
                    tlwh[:, 0] + left * tlwh[:, 2],
                    tlwh[:, 1] + top * tlwh[:, 3],
                    tlwh[:, 2] * (1.0 - left - right),
                    tlwh[:, 3] * (1.0 - top - bottom),
                ],
                axis=1,
            )
        xyxy = np.concatenate([tlwh[:, :2], tlwh[:, :2] + tlwh[:, 2:]], axis=1) / s
        xyxy[:, 0::2] = np.clip(xyxy[:, 0::2], 0.0, w)
        xyxy[:, 1::2] = np.clip(xyxy[:, 1::2], 0.0, h)
        keep = nms(xyxy, margin, c.nms_iou)
        self.last_margins = margin[keep]
        return Detections(
            xyxy[keep],
            1.0 - np.exp(-margin[keep]),
            np.full(len(keep), PERSON_CLASS, dtype=np.int64),
        )

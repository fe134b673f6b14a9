"""A user's own YOLO-family ONNX person model, run on CPU through `cv2.dnn`.

Pipeline per frame:

1. Letterbox: the frame is resized, keeping its aspect, to fit the network input
   (`input_size`, width x height) and centred on a `pad_value` grey canvas; the blob is
   scaled by 1/255 and, with `swap_rb=True`, converted BGR -> RGB (what Ultralytics models
   expect).
2. Decode the raw output, shape (1, A, B) or (A, B). Two layouts are understood:
   - YOLOv5 (and v7): rows [cx, cy, w, h, objectness, class_0 .. class_{C-1}], score =
     objectness * class probability;
   - YOLOv8 (and v11): rows [cx, cy, w, h, class_0 .. class_{C-1}], score = class score.
   Coordinates are network-input pixels (the Ultralytics export default). The anchor axis is
   the longer one (thousands of anchors, 4-5 + C channels), so both orientations are read.
   `layout="auto"` takes YOLOv8 when the channel axis comes first, (1, 4+C, N) as
   Ultralytics exports v8, and YOLOv5 when it comes last, (1, N, 5+C) as v5 exports; a v8
   model exported transposed needs `layout="yolov8"`.
3. Keep the classes in `classes` (default (0,): COCO person; None keeps all) with score >=
   `conf_threshold`, per-class NMS at `nms_iou` (cv2.dnn.NMSBoxes), at most
   `max_detections` boxes, best first.
4. Undo the letterbox: boxes go back to the original frame's pixels, clipped to it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.config import Config, bounded
from trackfuse.detectors.base import as_bgr_uint8, nms
from trackfuse.types import Detections

__all__ = ["Letterbox", "ONNXConfig", "ONNXDetector", "decode_yolo", "letterbox"]

Layout = Literal["auto", "yolov5", "yolov8"]


@dataclass(frozen=True)
class Letterbox:
    """How a frame was placed into the network input.

    Attributes:
        scale_x, scale_y: network pixels per frame pixel (equal up to rounding).
        pad_x, pad_y: left and top padding, network pixels.
    """

    scale_x: float
    scale_y: float
    pad_x: int
    pad_y: int

    def to_frame(self, xyxy: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 4) xyxy network-input pixels -> (N, 4) xyxy frame pixels (not clipped)."""
        out = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4).copy()
        out[:, 0::2] = (out[:, 0::2] - self.pad_x) / self.scale_x
        out[:, 1::2] = (out[:, 1::2] - self.pad_y) / self.scale_y
        return out


def letterbox(
    image: NDArray[np.uint8], size: tuple[int, int], pad_value: int = 114
) -> tuple[NDArray[np.uint8], Letterbox]:
    """Resize `image` (H, W, 3) keeping its aspect to fit `size` = (width, height), centred.

    Returns the (height, width, 3) canvas and the `Letterbox` that maps boxes back.
    """
    out_w, out_h = size
    h, w = image.shape[:2]
    r = min(out_w / w, out_h / h)
    new_w, new_h = max(1, round(w * r)), max(1, round(h * r))
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    pad_x, pad_y = (out_w - new_w) // 2, (out_h - new_h) // 2
    canvas = np.full((out_h, out_w, 3), pad_value, dtype=np.uint8)
    canvas[pad_y : pad_y + new_h, pad_x : pad_x + new_w] = resized
    return canvas, Letterbox(new_w / w, new_h / h, pad_x, pad_y)


def decode_yolo(
    output: NDArray, layout: Layout = "auto"
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Raw YOLO output -> boxes (N, 4) xyxy network pixels, scores (N,), classes (N,).

    `output`: (1, A, B) or (A, B); see the module docstring for the layouts. No filtering.
    """
    out = np.asarray(output, dtype=np.float64)
    if out.ndim == 3:
        if out.shape[0] != 1:
            raise ValueError(f"YOLO output must have batch size 1, got shape {out.shape}")
        out = out[0]
    if out.ndim != 2:
        raise ValueError(f"YOLO output must have shape (1, A, B) or (A, B), got {output.shape}")
    channels_first = out.shape[0] < out.shape[1]
    if layout == "auto":
        layout = "yolov8" if channels_first else "yolov5"
    elif layout not in ("yolov5", "yolov8"):
        raise ValueError(f"layout must be 'auto', 'yolov5' or 'yolov8', got {layout!r}")
    rows = out.T if channels_first else out  # (N anchors, channels)
    first_class = 5 if layout == "yolov5" else 4
    if rows.shape[1] < first_class + 1:
        raise ValueError(
            f"{layout} output needs at least {first_class + 1} channels "
            f"(box{', objectness' if layout == 'yolov5' else ''}, >= 1 class), got shape {output.shape}"
        )
    class_scores = rows[:, first_class:]
    classes = np.argmax(class_scores, axis=1).astype(np.int64)
    scores = class_scores[np.arange(len(rows)), classes]
    if layout == "yolov5":
        scores = scores * rows[:, 4]
    return bx.cxcywh_to_xyxy(rows[:, :4]), scores, classes


@dataclass(frozen=True, kw_only=True)
class ONNXConfig(Config):
    """Settings of `ONNXDetector`.

    Attributes:
        input_size: network input (width, height) pixels; must match the exported model.
        conf_threshold: smallest kept score. Raising it trades recall for precision (the
            tracker's low-score stage wants some low boxes: ByteTrack uses 0.1).
        nms_iou: per-class NMS overlap threshold. Raising it keeps more overlapping boxes.
        classes: class ids to keep (COCO person = 0); None keeps every class.
        layout: "auto", "yolov5" or "yolov8" (see module docstring).
        swap_rb: feed RGB (Ultralytics) rather than BGR.
        pad_value: letterbox grey level (Ultralytics uses 114).
        max_detections: at most this many boxes per frame, best first.
    """

    input_size: tuple[int, int] = (640, 640)
    conf_threshold: float = bounded(0.25, 0.0, 1.0, "smallest kept score")
    nms_iou: float = bounded(0.45, 0.0, 1.0, "per-class NMS overlap threshold")
    classes: tuple[int, ...] | None = (0,)
    layout: Layout = "auto"
    swap_rb: bool = True
    pad_value: int = bounded(114, 0, 255, "letterbox grey level", integer=True)
    max_detections: int = bounded(
        300, 1, 1_000_000, "most boxes per frame, best first", integer=True
    )

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if len(self.input_size) != 2 or min(self.input_size) < 1:
            raise ValueError(
                f"ONNXConfig: input_size must be (width, height) >= 1, got {self.input_size}"
            )
        if self.layout not in ("auto", "yolov5", "yolov8"):
            raise ValueError(
                f"ONNXConfig: layout must be auto, yolov5 or yolov8, got {self.layout!r}"
            )


class ONNXDetector:
    """Person boxes from a YOLOv5/YOLOv8-style ONNX model via `cv2.dnn` (stateless).

    Args:
        model_path: the .onnx file.
        config: `ONNXConfig`; keyword overrides (e.g. `conf_threshold=0.1`) are applied on top.

    `detect(frame, frame_index)` -> Detections in the frame's pixels (classes = model class
    ids, depth NaN). `None` or zero-size frames give no detections.
    """

    def __init__(
        self,
        model_path: str | os.PathLike[str],
        config: ONNXConfig | None = None,
        **overrides: object,
    ) -> None:
        base = config or ONNXConfig()
        if overrides:
            if "input_size" in overrides:
                overrides["input_size"] = tuple(overrides["input_size"])  # type: ignore[arg-type]
            if overrides.get("classes") is not None:
                overrides["classes"] = tuple(overrides["classes"])  # type: ignore[arg-type]
            base = ONNXConfig(**{**base.__dict__, **overrides})  # type: ignore[arg-type]
        self.config = base
        path = Path(model_path)
        if not path.is_file():
            raise FileNotFoundError(f"ONNX model not found: {path}")
        try:
            self._net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise ValueError(f"cv2.dnn cannot read ONNX model {path}: {exc}") from exc
        self.model_path = path

    def raw_output(self, image: NDArray[np.uint8]) -> tuple[NDArray, Letterbox]:
        """Letterbox a (H, W, 3) BGR uint8 image and run the network -> (output, letterbox)."""
        c = self.config
        canvas, lb = letterbox(image, c.input_size, c.pad_value)
        blob = cv2.dnn.blobFromImage(
            canvas, 1.0 / 255.0, c.input_size, swapRB=c.swap_rb, crop=False
        )
        self._net.setInput(blob)
        try:
            output = self._net.forward()
        except cv2.error as exc:
            raise ValueError(
                f"{self.model_path}: the network failed on a {c.input_size[0]}x{c.input_size[1]} "
                f"input (does input_size match the exported model?): {exc}"
            ) from exc
        return np.asarray(output), lb

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        img = as_bgr_uint8(frame)
        if img is None:
            return Detections.empty()
        c = self.config
        output, lb = self.raw_output(img)
        boxes, scores, classes = decode_yolo(output, c.layout)
        keep = scores >= c.conf_threshold
        if c.classes is not None:
            keep &= np.isin(classes, np.asarray(c.classes, dtype=np.int64))
        keep &= (
            np.isfinite(boxes).all(axis=1)
            & (boxes[:, 2] > boxes[:, 0])
            & (boxes[:, 3] > boxes[:, 1])
        )
        boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
        if len(boxes) == 0:
            return Detections.empty()
        # Per-class NMS in one call: shift each class's boxes far apart so they never overlap.
        offset = classes[:, None].astype(np.float64) * (4.0 * max(c.input_size) + 1.0)
        kept = nms(boxes + offset, scores, c.nms_iou)[: c.max_detections]
        h, w = img.shape[:2]
        frame_boxes = bx.clip_xyxy(lb.to_frame(boxes[kept]), w, h)
        return Detections(frame_boxes, scores[kept], classes[kept])

"""Build a detector (and a depth estimator) from the command line's short specs.

Detector specs (`trackfuse track --detector ...`):
    "file"        the sequence's det/det.txt (needs `sequence`)
    "file:PATH"   a det.txt file, or a sequence folder's det/det.txt
    "mog2"        background subtraction (static cameras)
    "hog"         OpenCV's HOG people detector
    "onnx:PATH"   a YOLOv5/YOLOv8-layout ONNX model

Depth specs (`depth=` keyword of `make_detector`, or `make_depth_estimator`):
    "none"        no depth (detections keep what they have: det.txt's 11th column or NaN)
    "ground"      ground plane from camera.json (height_m needed), height prior for boxes
                  cut by the bottom edge
    "height"      person-height prior (camera.json's fy and pitch, or the default camera)
    "auto"        "ground" when camera.json has height_m, else "height"
    "map:DIR"     per-frame depth maps in DIR
"""

from __future__ import annotations

import os
from pathlib import Path

from trackfuse.detectors.base import Detector
from trackfuse.detectors.depth import (
    ChainedDepth,
    DepthEstimator,
    DepthMapDepth,
    GroundPlaneDepth,
    HeightPriorDepth,
    WithDepth,
)
from trackfuse.detectors.files import FileDetector
from trackfuse.detectors.hog import HOGDetector
from trackfuse.detectors.mog2 import MOG2Detector
from trackfuse.detectors.onnx import ONNXDetector
from trackfuse.geometry import CameraModel
from trackfuse.io.datasets import Sequence

__all__ = ["DETECTOR_SPECS", "DEPTH_SPECS", "make_depth_estimator", "make_detector"]

DETECTOR_SPECS = ("file", "file:PATH", "mog2", "hog", "onnx:PATH")
DEPTH_SPECS = ("none", "auto", "ground", "height", "map:DIR")


def _open(sequence: Sequence | str | os.PathLike[str] | None) -> Sequence | None:
    if sequence is None or isinstance(sequence, Sequence):
        return sequence
    return Sequence.open(Path(sequence))


def make_detector(
    spec: str,
    sequence: Sequence | str | os.PathLike[str] | None = None,
    *,
    depth: str | None = None,
    **kw: object,
) -> Detector:
    """A detector from its spec (module docstring); `kw` go to the detector's config.

    Args:
        spec: one of DETECTOR_SPECS.
        sequence: the `Sequence` (or its folder) being tracked; needed by "file" and by the
            camera-based depth specs.
        depth: optional depth spec; when given (and not "none") the detector is wrapped in
            `WithDepth`, which fills depths the detector left NaN.
        **kw: settings of the detector (e.g. `min_margin=0.5` for hog, `conf_threshold=0.1`
            for onnx, `warmup_frames=20` for mog2, `min_score=` for file).

    Raises:
        ValueError: unknown spec, missing PATH, or "file" without a sequence.
        FileNotFoundError: a named file or folder is absent.
    """
    if not isinstance(spec, str):
        raise TypeError(f"detector spec must be a string, got {type(spec).__name__}")
    seq = _open(sequence)
    name, _, arg = spec.strip().partition(":")
    name = name.lower()
    detector: Detector
    if name == "file":
        if arg:
            detector = FileDetector.from_path(arg, **kw)  # type: ignore[arg-type]
        elif seq is None:
            raise ValueError("detector 'file' reads the sequence's det/det.txt: pass the sequence")
        else:
            detector = FileDetector.from_sequence(seq, **kw)  # type: ignore[arg-type]
    elif name in ("mog2", "hog") and not arg:
        detector = MOG2Detector(**kw) if name == "mog2" else HOGDetector(**kw)
    elif name == "onnx":
        if not arg:
            raise ValueError("detector 'onnx' needs a model path: onnx:PATH/TO/model.onnx")
        detector = ONNXDetector(arg, **kw)
    else:
        raise ValueError(f"unknown detector {spec!r}; expected one of {', '.join(DETECTOR_SPECS)}")
    estimator = make_depth_estimator(depth, seq) if depth is not None else None
    return detector if estimator is None else WithDepth(detector, estimator)


def make_depth_estimator(
    spec: str | None, sequence: Sequence | str | os.PathLike[str] | None = None
) -> DepthEstimator | None:
    """A depth estimator from its spec (module docstring), or None for "none"/None.

    Camera-based specs use the sequence's camera.json; "height" and "auto" fall back to
    `CameraModel.default(width, height)` (fx = fy = image width) when there is none, which
    makes depths a rough guess (the focal length is guessed).
    """
    if spec is None:
        return None
    seq = _open(sequence)
    name, _, arg = spec.strip().partition(":")
    name = name.lower()
    if name == "none" and not arg:
        return None
    if name == "map":
        if not arg:
            raise ValueError("depth 'map' needs a folder: map:DIR")
        size = seq.image_size if seq is not None else None
        return DepthMapDepth(arg, image_size=size)
    if name not in ("auto", "ground", "height") or arg:
        raise ValueError(f"unknown depth spec {spec!r}; expected one of {', '.join(DEPTH_SPECS)}")
    if seq is None:
        raise ValueError(f"depth {name!r} needs the sequence (its camera.json and image size)")
    camera: CameraModel = seq.camera or CameraModel.default(*seq.image_size)
    height_prior = HeightPriorDepth(camera)
    has_ground = camera.height_m is not None
    if name == "ground" and not has_ground:
        raise ValueError(
            f"depth 'ground' needs {Path(seq.path) / 'camera.json'} with height_m "
            "(and pitch_deg); use 'height' or 'auto'"
        )
    if name == "height" or not has_ground:
        return height_prior
    ground = GroundPlaneDepth(camera, image_height=seq.image_size[1])
    return ChainedDepth([ground, height_prior])

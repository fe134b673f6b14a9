"""Depth per detection: metres along the camera's optical axis (camera-frame z).

The depth of a detection is that of its box centre, the meaning of gt/depth.txt and of the
last entry of a layout [cx, cy, w, h, depth]. Three estimators, one interface:

- `DepthMapDepth`: a folder of per-frame depth maps (.npy or .png; metres or millimetres);
  the median of the valid pixels in the central part of each box.
- `GroundPlaneDepth`: camera.json with `height_m` and `pitch_deg`; the ray through the box's
  bottom-centre (the nearest foot) meets the ground plane; the body axis is taken
  `body_radius_m` farther and the box centre `target_height_m` up that axis.
- `HeightPriorDepth`: a person is `person_height_m` (1.7 m) tall; with pitch 0 and a thin
  person the depth is fy * H / h_pixels; the camera's pitch and the body's depth
  (`body_radius_m`) are modelled exactly for an upright cylinder.

`ChainedDepth([a, b, ...])` fills what the first leaves NaN from the next (e.g. ground plane
for people whose feet are visible, the height prior for those cut by the bottom edge).
The ground plane is the more accurate where the feet are in the box; its error grows with
the box's bottom-edge noise. The height prior's error is the spread of people's heights
around the prior: with each person's true height and radius it is near exact (measured:
docs/results.md).

Camera conventions (those of trackfuse.sim.camera): x right, y down, z forward; no roll;
pitch positive when looking down; the ground is a plane `height_m` below the camera centre.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Sequence as SequenceOf
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.detectors.base import Detector
from trackfuse.geometry import CameraModel
from trackfuse.types import Detections

__all__ = [
    "ChainedDepth",
    "DepthEstimator",
    "DepthMapDepth",
    "GroundPlaneDepth",
    "HeightPriorDepth",
    "WithDepth",
    "BODY_RADIUS_M",
    "PERSON_HEIGHT_M",
]

PERSON_HEIGHT_M = 1.7  # the height prior: a standing adult, metres
BODY_RADIUS_M = 0.2  # body axis to the nearest foot along the line of sight (depth, stride)

F64 = NDArray[np.float64]


def _boxes(boxes_xyxy: ArrayLike) -> F64:
    b = np.asarray(boxes_xyxy, dtype=np.float64)
    if b.size == 0:
        return np.zeros((0, 4))
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"boxes must have shape (N, 4) xyxy, got {b.shape}")
    return b


class DepthEstimator(ABC):
    """Estimates the depth of each box of a frame (metres along the optical axis)."""

    @abstractmethod
    def estimate(self, boxes_xyxy: ArrayLike, frame_index: int) -> F64:
        """Boxes (N, 4) xyxy pixels of 1-based frame `frame_index` -> depth (N,) metres,
        NaN where this estimator cannot tell."""

    def with_depth(
        self, detections: Detections, frame_index: int, *, overwrite: bool = False
    ) -> Detections:
        """Detections with depth filled in: by default only where it is NaN (a depth from
        det.txt is kept); `overwrite=True` replaces every depth this estimator can give."""
        if len(detections) == 0:
            return detections
        est = np.asarray(self.estimate(detections.boxes, frame_index), dtype=np.float64)
        est = np.where(np.isfinite(est) & (est > 0), est, np.nan)
        old = detections.depth
        if overwrite:
            new = np.where(np.isfinite(est), est, old)
        else:
            new = np.where(np.isfinite(old), old, est)
        return detections.with_depth(new)


class ChainedDepth(DepthEstimator):
    """The first estimator's depth, NaN entries filled by the next one, and so on."""

    def __init__(self, estimators: SequenceOf[DepthEstimator]) -> None:
        if not estimators:
            raise ValueError("ChainedDepth needs at least one estimator")
        self.estimators = tuple(estimators)

    def estimate(self, boxes_xyxy: ArrayLike, frame_index: int) -> F64:
        b = _boxes(boxes_xyxy)
        out = np.full(len(b), np.nan)
        for est in self.estimators:
            missing = ~np.isfinite(out)
            if not missing.any():
                break
            out[missing] = np.asarray(est.estimate(b[missing], frame_index))
        return out


class GroundPlaneDepth(DepthEstimator):
    """Depth from where a person's feet meet the ground (a calibrated, static camera).

    The ray through the bottom-centre (u, y2) has camera direction d = (x, y, 1) =
    ((u - cx)/fx, (y2 - cy)/fy, 1). Below the horizon it meets the ground at z_feet =
    height_m / (y cos p + sin p) (p: pitch). The box bottom is the person's nearest foot; the
    body axis stands `body_radius_m` farther along the ray's ground direction, which adds
    r cos p (cos p - y sin p) / sqrt((cos p - y sin p)^2 + x^2) to z; a point
    `target_height_m` up that axis lies at z - target_height_m sin p along the optical axis.

    Args:
        camera: `CameraModel` with `height_m` and `pitch_deg` (pitch may be None = 0).
        target_height_m: height above the ground of the point whose depth is reported; 0.85
            is the centre of a 1.7 m person (the box centre, as gt/depth.txt). 0 gives feet.
        body_radius_m: how far the body axis stands behind the nearest foot (body depth and
            stride); 0 treats the person as a vertical line through the box bottom.
        image_height: when given, boxes whose bottom is within `edge_margin_px` of the image
            bottom get NaN (the feet are probably cut off, so the ray would hit too near).
        max_depth_m: rays that meet the ground farther than this (just below the horizon,
            where a pixel of error is metres of depth) give NaN. Raising it keeps far people
            with large errors.
    """

    def __init__(
        self,
        camera: CameraModel,
        *,
        target_height_m: float = PERSON_HEIGHT_M / 2,
        body_radius_m: float = BODY_RADIUS_M,
        image_height: int | None = None,
        edge_margin_px: float = 2.0,
        max_depth_m: float = 200.0,
    ) -> None:
        if camera.height_m is None or camera.height_m <= 0:
            raise ValueError(
                "GroundPlaneDepth needs camera.json with a positive height_m (camera height "
                f"above the ground), got {camera.height_m}"
            )
        if not 0.0 <= target_height_m < camera.height_m + 10.0:
            raise ValueError(f"target_height_m must be >= 0 metres, got {target_height_m}")
        if max_depth_m <= 0:
            raise ValueError(f"max_depth_m must be positive, got {max_depth_m}")
        if body_radius_m < 0:
            raise ValueError(f"body_radius_m must be >= 0, got {body_radius_m}")
        self.camera = camera
        self.target_height_m = float(target_height_m)
        self.body_radius_m = float(body_radius_m)
        self.image_height = image_height
        self.edge_margin_px = float(edge_margin_px)
        self.max_depth_m = float(max_depth_m)

    def estimate(self, boxes_xyxy: ArrayLike, frame_index: int) -> F64:
        b = _boxes(boxes_xyxy)
        cam = self.camera
        pitch = np.deg2rad(cam.pitch_deg or 0.0)
        ray_y = (b[:, 3] - cam.cy) / cam.fy  # (N,) camera y of the ray with z = 1
        denom = ray_y * np.cos(pitch) + np.sin(pitch)  # (N,) world-down component of the ray
        with np.errstate(divide="ignore", invalid="ignore"):
            z_feet = np.where(denom > 1e-9, cam.height_m / denom, np.nan)
        ray_x = ((b[:, 0] + b[:, 2]) / 2.0 - cam.cx) / cam.fx
        fwd = np.cos(pitch) - ray_y * np.sin(pitch)  # ray's horizontal component, forward
        axis_shift = self.body_radius_m * np.cos(pitch) * fwd / np.hypot(fwd, ray_x)
        z = z_feet + axis_shift - self.target_height_m * np.sin(pitch)
        bad = ~(z > 0) | ~(z_feet <= self.max_depth_m)
        if self.image_height is not None:
            bad |= b[:, 3] >= self.image_height - self.edge_margin_px
        return np.where(bad, np.nan, z)


class HeightPriorDepth(DepthEstimator):
    """Depth from the box height, assuming every person is `person_height_m` tall.

    The rows y1, y2 are seen at angles below the horizontal b_i = p + atan((y_i - cy) / fy)
    (p: pitch), t_i = tan(b_i). The person is a vertical cylinder H tall and `body_radius_m`
    = r deep whose axis stands at horizontal distance D. A circle below the camera shows
    its near edge lowest and its far edge highest in the image, one above the camera the
    reverse: the box bottom is the feet circle's edge at D - r sign(t2), the box top the head
    circle's edge at D + r sign(t1). With y_top the head's depth below the camera:
    y_top = (D + r sign t1) t1 and y_top + H = (D - r sign t2) t2, so
    D = (H + r (|t1| + |t2|)) / (t2 - t1), and the centre lies at z = D cos p + (y_top + H/2)
    sin p along the optical axis. With r = 0 and p = 0 this is the familiar fy H / (y2 - y1).
    The ground plane is not assumed (people on stairs or a slope are fine).

    Errors: proportional to the person's true height / H (children, sitting people read far)
    and to box-height errors (a box cut by an occluder reads far).

    Args:
        camera: `CameraModel` (fy, cy; pitch_deg used when `use_pitch` and set).
        person_height_m: the prior. Raising it moves every estimate proportionally farther.
        use_pitch: apply the pitch correction when the camera has a pitch.
        body_radius_m: the cylinder's radius (0: a vertical line; fy H / h at pitch 0).
        min_height_px: boxes shorter than this give NaN (a few pixels of error would be a
            large part of the height).
    """

    def __init__(
        self,
        camera: CameraModel,
        *,
        person_height_m: float = PERSON_HEIGHT_M,
        use_pitch: bool = True,
        body_radius_m: float = BODY_RADIUS_M,
        min_height_px: float = 4.0,
    ) -> None:
        if not person_height_m > 0:
            raise ValueError(f"person_height_m must be positive, got {person_height_m}")
        if body_radius_m < 0:
            raise ValueError(f"body_radius_m must be >= 0, got {body_radius_m}")
        self.body_radius_m = float(body_radius_m)
        self.camera = camera
        self.person_height_m = float(person_height_m)
        self.pitch_rad = float(np.deg2rad(camera.pitch_deg or 0.0)) if use_pitch else 0.0
        self.min_height_px = float(min_height_px)

    def estimate(self, boxes_xyxy: ArrayLike, frame_index: int) -> F64:
        b = _boxes(boxes_xyxy)
        cam, p, height = self.camera, self.pitch_rad, self.person_height_m
        r = self.body_radius_m
        h_px = b[:, 3] - b[:, 1]
        t1 = np.tan(p + np.arctan((b[:, 1] - cam.cy) / cam.fy))  # top of the box
        t2 = np.tan(p + np.arctan((b[:, 3] - cam.cy) / cam.fy))  # bottom: the nearest foot
        with np.errstate(divide="ignore", invalid="ignore"):
            horiz = (height + r * (np.abs(t1) + np.abs(t2))) / (t2 - t1)  # D, metres
        y_top = (horiz + r * np.sign(t1)) * t1
        z = horiz * np.cos(p) + (y_top + height / 2.0) * np.sin(p)
        return np.where((h_px >= self.min_height_px) & (z > 0) & np.isfinite(z), z, np.nan)


class DepthMapDepth(DepthEstimator):
    """Depth from a folder of per-frame depth maps.

    Files are named by their frame number (`000001.npy`, `1.png`, `frame_000001.png`: the
    last run of digits in the stem); `.npy` (2-D array) and 16-bit `.png` are read.
    Units (`metres_per_unit`): None takes floating-point maps as metres and integer maps
    (16-bit PNG, integer .npy) as millimetres, the common depth-camera convention; give it
    explicitly otherwise (e.g. 1/5000 for TUM RGB-D). Zero and non-finite pixels are invalid.

    A box's depth is the median of the valid pixels in its central region (the middle
    `central_fraction` of its width and height; raising it uses more pixels, but more of
    them are background around the person). Frames without a map, and boxes without
    valid pixels, give NaN.

    Args:
        folder: the depth-map folder.
        metres_per_unit: see above.
        central_fraction: in (0, 1].
        image_size: (width, height) of the camera frames when the maps have another
            resolution; boxes are scaled to the map. None: maps are frame-sized.
    """

    SUFFIXES = (".npy", ".png")

    def __init__(
        self,
        folder: str | os.PathLike[str],
        *,
        metres_per_unit: float | None = None,
        central_fraction: float = 0.5,
        image_size: tuple[int, int] | None = None,
    ) -> None:
        root = Path(folder)
        if not root.is_dir():
            raise FileNotFoundError(f"depth-map folder not found: {root}")
        if not 0.0 < central_fraction <= 1.0:
            raise ValueError(f"central_fraction must be in (0, 1], got {central_fraction}")
        if metres_per_unit is not None and not metres_per_unit > 0:
            raise ValueError(f"metres_per_unit must be positive, got {metres_per_unit}")
        self.folder = root
        self.metres_per_unit = metres_per_unit
        self.central_fraction = float(central_fraction)
        self.image_size = image_size
        self.files: dict[int, Path] = {}
        for f in sorted(root.iterdir()):
            if f.suffix.lower() not in self.SUFFIXES:
                continue
            digits = "".join(ch if ch.isdigit() else " " for ch in f.stem).split()
            if digits:
                self.files.setdefault(int(digits[-1]), f)
        if not self.files:
            raise ValueError(f"{root}: no depth maps (*.npy / *.png named by frame number)")
        self._cache: tuple[int, F64 | None] | None = None

    def depth_map(self, frame_index: int) -> F64 | None:
        """(H, W) metres (NaN invalid) of a frame, or None when the folder has no map for it."""
        if self._cache is not None and self._cache[0] == frame_index:
            return self._cache[1]
        path = self.files.get(int(frame_index))
        out = None if path is None else self._load(path)
        self._cache = (frame_index, out)
        return out

    def _load(self, path: Path) -> F64:
        if path.suffix.lower() == ".npy":
            raw = np.load(path, allow_pickle=False)
        else:
            raw = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
            if raw is None:
                raise ValueError(f"{path}: cannot read depth image")
        if raw.ndim == 3 and raw.shape[2] == 1:
            raw = raw[:, :, 0]
        if raw.ndim != 2:
            raise ValueError(f"{path}: a depth map must be 2-D, got shape {raw.shape}")
        if not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
            raise ValueError(f"{path}: depth dtype {raw.dtype} is not numeric")
        unit = self.metres_per_unit
        if unit is None:
            unit = 1.0 if np.issubdtype(raw.dtype, np.floating) else 0.001
        depth = raw.astype(np.float64) * unit
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return depth

    def estimate(self, boxes_xyxy: ArrayLike, frame_index: int) -> F64:
        b = _boxes(boxes_xyxy)
        out = np.full(len(b), np.nan)
        dmap = self.depth_map(frame_index)
        if dmap is None or len(b) == 0:
            return out
        mh, mw = dmap.shape
        if self.image_size is not None:
            b = b * np.array([mw / self.image_size[0], mh / self.image_size[1]] * 2)
        cw = (b[:, 2] - b[:, 0]) * self.central_fraction / 2.0
        ch = (b[:, 3] - b[:, 1]) * self.central_fraction / 2.0
        cx, cy = (b[:, 0] + b[:, 2]) / 2.0, (b[:, 1] + b[:, 3]) / 2.0
        x1 = np.clip(np.floor(cx - cw), 0, mw).astype(np.int64)
        x2 = np.clip(np.ceil(cx + cw), 0, mw).astype(np.int64)
        y1 = np.clip(np.floor(cy - ch), 0, mh).astype(np.int64)
        y2 = np.clip(np.ceil(cy + ch), 0, mh).astype(np.int64)
        # At least one pixel for tiny boxes inside the map.
        x2 = np.where((x2 == x1) & (x1 < mw), x1 + 1, x2)
        y2 = np.where((y2 == y1) & (y1 < mh), y1 + 1, y2)
        for i in range(len(b)):  # per-box medians over windows of different sizes
            patch = dmap[y1[i] : y2[i], x1[i] : x2[i]]
            valid = patch[np.isfinite(patch)]
            if valid.size:
                out[i] = float(np.median(valid))
        return out


class WithDepth:
    """A `Detector` that runs another detector, then fills depth with an estimator."""

    def __init__(self, detector: Detector, estimator: DepthEstimator, *, overwrite: bool = False):
        self.detector = detector
        self.estimator = estimator
        self.overwrite = overwrite

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        dets = self.detector.detect(frame, frame_index)
        return self.estimator.with_depth(dets, frame_index, overwrite=self.overwrite)

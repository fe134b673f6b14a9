"""Camera and ground-plane geometry: the one home of the pinhole model (`CameraModel`, camera.json)
and of every ray through it: box ranges from the camera and ground positions for phone
matching, foot points to the ground and back for phone dead reckoning. Layouts are [cx, cy, w, h, depth].

Conventions
- Camera frame: x right, y down, z forward along the optical axis (OpenCV). Pixel (u, v)
  at depth z (metres along the optical axis) is the point z * ((u - cx)/fx, (v - cy)/fy, 1).
- `depth` in a layout is the depth of the box centre (gt/depth.txt, det.txt's 11th column),
  so the range uses the box centre: the point where the depth was measured, and about the
  height at which a phone is carried (pocket, hand, bag: torso height).
- Level ("world") frame: x right, y down (vertical), z forward horizontal. The camera is
  pitched down by `pitch_deg` (positive = looking down); `height_m` is the camera's height
  above the ground plane. Ground-plane coordinates are (x, z) of that frame, metres.
- The FTM receiver is at the camera, so FTM range is compared with the camera-to-point range.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

#: nearest forward distance (metres) of a point that projects into the image
NEAR_M = 0.3


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera: focal lengths and principal point in pixels; optionally the camera's
    height above the ground plane (metres), its downward pitch (degrees) and `north_deg`, the
    compass bearing of its optical axis projected on the ground (degrees clockwise from
    north; None: unknown)."""

    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float | None = None
    pitch_deg: float | None = None
    north_deg: float | None = None

    def __post_init__(self) -> None:
        for f in ("fx", "fy", "cx", "cy", "height_m", "pitch_deg", "north_deg"):
            v = getattr(self, f)
            if v is None and f in ("height_m", "pitch_deg", "north_deg"):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"CameraModel.{f} must be a finite number, got {v!r}")
            object.__setattr__(self, f, float(v))
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(
                f"CameraModel focal lengths must be positive, got fx={self.fx}, fy={self.fy}"
            )

    @classmethod
    def default(cls, width: int, height: int) -> CameraModel:
        """A guess for an unknown camera: fx = fy = width (about 53 degrees horizontal field of
        view), principal point at the image centre, no height or pitch."""
        return cls(float(width), float(width), width / 2.0, height / 2.0)

    @property
    def matrix(self) -> F64:
        """(3, 3) intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, float]:
        d = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        if self.height_m is not None:
            d["height_m"] = self.height_m
        if self.pitch_deg is not None:
            d["pitch_deg"] = self.pitch_deg
        if self.north_deg is not None:
            d["north_deg"] = self.north_deg
        return d


@runtime_checkable
class CameraLike(Protocol):
    """Anything with pinhole intrinsics (pixels); `trackfuse.io.datasets.CameraModel` is one.

    `height_m` and `pitch_deg` may be None (unknown); they are only needed for the ground
    plane fallback when depth is missing.
    """

    fx: float
    fy: float
    cx: float
    cy: float


_warned_default = False


def resolve_camera(camera: CameraLike | None, image_size: tuple[float, float]) -> CameraLike:
    """Return `camera`, or the default camera for `image_size` (width, height) pixels when it
    is None, warning once per process that the range from the camera is then approximate."""
    global _warned_default
    if camera is not None:
        for name in ("fx", "fy", "cx", "cy"):
            if not hasattr(camera, name):
                raise TypeError(
                    f"camera must have fx, fy, cx, cy; {type(camera).__name__} lacks {name}"
                )
        if not (camera.fx > 0 and camera.fy > 0):
            raise ValueError(
                f"camera focal lengths must be positive, got fx={camera.fx}, fy={camera.fy}"
            )
        return camera
    if not _warned_default:
        warnings.warn(
            f"no camera intrinsics (camera.json absent): using a default camera "
            f"fx = fy = {image_size[0]:g} px, principal point at the image centre; "
            "ranges from the camera are approximate",
            stacklevel=2,
        )
        _warned_default = True
    return CameraModel.default(*image_size)


def _check_layouts(layouts: ArrayLike) -> F64:
    lay = np.asarray(layouts, dtype=np.float64)
    if lay.shape[-1:] != (5,):
        raise ValueError(f"layouts must have shape (..., 5) [cx, cy, w, h, depth], got {lay.shape}")
    return lay


def _pitch_rad(camera: CameraLike) -> float:
    p = getattr(camera, "pitch_deg", None)
    return 0.0 if p is None or not np.isfinite(p) else float(np.deg2rad(p))


def _height(camera: CameraLike) -> float:
    h = getattr(camera, "height_m", None)
    return np.nan if h is None or not np.isfinite(h) or h <= 0 else float(h)


def ground_depth(layouts: ArrayLike, camera: CameraLike) -> F64:
    """Depth (metres along the optical axis) of each box's bottom-centre pixel, from the
    intersection of its ray with the ground plane; NaN where the camera height is unknown or
    the ray does not hit the ground (at or above the horizon).

    Args:
        layouts: (..., 5) [cx, cy, w, h, depth].
    Returns:
        (...,) metres.
    """
    lay = _check_layouts(layouts)
    h = _height(camera)
    th = _pitch_rad(camera)
    ry = (lay[..., 1] + lay[..., 3] / 2.0 - camera.cy) / camera.fy  # bottom edge ray, z = 1
    down = np.cos(th) * ry + np.sin(th)  # vertical (down) component of the ray in level frame
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(down > 1e-6, h / down, np.nan)
    return s


def centre_depth(layouts: ArrayLike, camera: CameraLike) -> F64:
    """Depth of each box centre: the layout's depth where finite and positive, else the
    ground-plane depth of the bottom-centre (the feet and the centre are at about the same
    distance for an upright person). (...,) metres, NaN where neither is known."""
    lay = _check_layouts(layouts)
    d = lay[..., 4]
    ok = np.isfinite(d) & (d > 0)
    if ok.all():
        return d.copy()
    return np.where(ok, d, ground_depth(lay, camera))


def camera_points(layouts: ArrayLike, camera: CameraLike) -> F64:
    """3-D camera-frame points (x right, y down, z forward; metres) of the box centres.

    Args:
        layouts: (..., 5) [cx, cy, w, h, depth]; missing depth uses `centre_depth`'s fallback.
    Returns:
        (..., 3) metres, NaN where the depth is unknown.
    """
    lay = _check_layouts(layouts)
    z = centre_depth(lay, camera)
    x = z * (lay[..., 0] - camera.cx) / camera.fx
    y = z * (lay[..., 1] - camera.cy) / camera.fy
    return np.stack([x, y, z], axis=-1)


def track_range(
    layouts: ArrayLike, camera: CameraLike, receiver_height_m: float | None = None
) -> F64:
    """Range from the FTM receiver to each box centre.

    With the receiver at the camera centre (`receiver_height_m` None):
    range = depth * sqrt(1 + ((u - cx)/fx)^2 + ((v - cy)/fy)^2), with (u, v) the box centre.
    With the receiver on the camera's vertical but `receiver_height_m` above the ground (an
    access point on the tripod below a raised camera) and the camera height known, the
    vertical offset is taken out: range = |p - receiver| in the level frame.

    Args:
        layouts: (..., 5) [cx, cy, w, h, depth] pixels and metres.
        camera: intrinsics (pixels); `height_m` and `pitch_deg` when the receiver is not at it.
        receiver_height_m: metres above the ground, or None (at the camera).
    Returns:
        (...,) metres, NaN where depth is unknown (and no ground-plane fallback exists).
    """
    lay = _check_layouts(layouts)
    h_cam = _height(camera)
    if receiver_height_m is not None and np.isfinite(h_cam):
        p = camera_points(lay, camera)
        th = _pitch_rad(camera)
        y_level = np.cos(th) * p[..., 1] + np.sin(th) * p[..., 2]  # down, from the camera
        z_level = -np.sin(th) * p[..., 1] + np.cos(th) * p[..., 2]
        dy = y_level - (h_cam - receiver_height_m)
        return np.sqrt(p[..., 0] ** 2 + dy**2 + z_level**2)
    z = centre_depth(lay, camera)
    rx = (lay[..., 0] - camera.cx) / camera.fx
    ry = (lay[..., 1] - camera.cy) / camera.fy
    return z * np.sqrt(1.0 + rx * rx + ry * ry)


def ground_positions(layouts: ArrayLike, camera: CameraLike) -> F64:
    """Ground-plane positions (x right, z forward horizontal; metres) of the box centres,
    in the level frame (the camera's pitch removed).

    Args:
        layouts: (..., 5).
    Returns:
        (..., 2) metres, NaN where depth is unknown.
    """
    p = camera_points(layouts, camera)
    th = _pitch_rad(camera)
    z_level = -np.sin(th) * p[..., 1] + np.cos(th) * p[..., 2]
    return np.stack([p[..., 0], z_level], axis=-1)


def ground_motion(
    positions: ArrayLike, times: ArrayLike, baseline_s: float = 1.0
) -> tuple[F64, F64]:
    """Speed and heading of ground-plane paths, from displacements over a time baseline.

    Depth noise makes frame-to-frame differences useless; each frame's velocity is the
    displacement from the latest frame at least `baseline_s` earlier (or the earliest valid
    frame of the window when none is that old). Raising `baseline_s` smooths more and reacts
    to starts, stops and turns later.

    Args:
        positions: (N, T, 2) metres, NaN where unknown (unseen frames).
        times: (T,) or (N, T) seconds, increasing along T.
        baseline_s: seconds.
    Returns:
        speed (N, T) m/s and heading (N, T) radians (atan2(dz, dx), counter-clockwise seen
        from above), NaN where no baseline pair of known positions exists.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 2:
        raise ValueError(f"positions must be (N, T, 2), got {pos.shape}")
    n, t_len, _ = pos.shape
    tt = np.broadcast_to(np.asarray(times, dtype=np.float64), (n, t_len))
    if baseline_s <= 0:
        raise ValueError(f"baseline_s must be positive, got {baseline_s}")
    valid = np.isfinite(pos).all(axis=-1)  # (N, T)
    # For each (n, k): index j < k of the latest valid frame with t_j <= t_k - baseline,
    # else the earliest valid frame before k: one binary search over every row's valid
    # times laid end to end (rows kept apart by an offset), O(N T log T), not the (T, T)
    # table of every pair, so hour-long tracks fit in memory.
    gap = float(np.nanmax(tt) - np.nanmin(tt)) + baseline_s + 1.0 if tt.size else 1.0
    off = np.arange(n, dtype=np.float64)[:, None] * gap
    keys = (tt + off)[valid]  # increasing: row-major, times increasing within a row
    cols = np.nonzero(valid)[1]
    start = np.r_[0, np.cumsum(valid.sum(axis=1))[:-1]]  # (N,) each row's first key
    p = np.searchsorted(keys, tt + off - baseline_s + 1e-9, side="right") - 1  # (N, T)
    in_row = p >= start[:, None]
    j_old = np.where(in_row, cols[np.clip(p, 0, None)] if len(cols) else 0, -1)
    has_any = valid.any(axis=1)
    first = np.where(has_any, cols[np.minimum(start, max(len(cols) - 1, 0))] if len(cols) else 0,
                     t_len)  # fmt: skip
    j_first = np.where(first[:, None] < np.arange(t_len)[None], first[:, None], t_len)
    j = np.where(j_old >= 0, j_old, j_first)
    has = (j < t_len) & valid
    jc = np.clip(j, 0, t_len - 1)
    rows = np.arange(n)[:, None]
    disp = pos - pos[rows, jc]
    span = tt - tt[rows, jc]
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = disp / span[..., None]
    vel[~has] = np.nan
    speed = np.hypot(vel[..., 0], vel[..., 1])
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    heading[~has] = np.nan
    return speed, heading


def foot_to_ground(u: F64, v: F64, camera: CameraModel) -> tuple[F64, F64, F64]:
    """Image points on the ground (feet) -> ground-plane positions.

    Args:
        u, v: (...) pixels.
        camera: intrinsics plus `height_m` (required) and `pitch_deg` (None: level).
    Returns:
        x (...) metres right, z (...) metres forward (level frame), and the camera-frame depth
        (...) metres of the point; NaN where the ray does not meet the ground (at or above the
        horizon) or the camera height is unknown.
    """
    h = _height(camera)
    th = _pitch_rad(camera)
    rx = (np.asarray(u, np.float64) - camera.cx) / camera.fx
    ry = (np.asarray(v, np.float64) - camera.cy) / camera.fy
    down = np.cos(th) * ry + np.sin(th)  # level-frame vertical of the ray with z_cam = 1
    fwd = -np.sin(th) * ry + np.cos(th)
    with np.errstate(invalid="ignore", divide="ignore"):
        zc = np.where(down > 1e-6, h / down, np.nan)  # camera-frame depth of the ground point
    return zc * rx, zc * fwd, zc


def ground_to_image(x: F64, z: F64, above_m: F64, camera: CameraModel) -> tuple[F64, F64, F64]:
    """Level-frame points `above_m` metres over the ground at (x, z) -> pixels and depth.

    Returns:
        u, v pixels and the camera-frame depth (metres), NaN where the point is nearer than
        `NEAR_M` (behind the camera).
    """
    h = _height(camera)
    th = _pitch_rad(camera)
    y_level = h - np.asarray(above_m, np.float64)  # down from the camera
    yc = np.cos(th) * y_level - np.sin(th) * z  # level -> camera (inverse of the pitch)
    zc = np.sin(th) * y_level + np.cos(th) * z
    ok = zc > NEAR_M
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(ok, camera.fx * x / zc + camera.cx, np.nan)
        v = np.where(ok, camera.fy * yc / zc + camera.cy, np.nan)
    return u, v, np.where(ok, zc, np.nan)


def height_above_ground(v_top: F64, z: F64, camera: CameraModel) -> F64:
    """Height (metres) of the point at forward distance z whose image row is v_top."""
    h = _height(camera)
    th = _pitch_rad(camera)
    a = (v_top - camera.cy) / camera.fy
    # a = y_c / z_c with y_c = cos Y - sin Z, z_c = sin Y + cos Z  =>  Y = Z (sin + a cos)/(cos - a sin)
    den = np.cos(th) - a * np.sin(th)
    with np.errstate(invalid="ignore", divide="ignore"):
        y_level = np.where(den > 1e-6, z * (np.sin(th) + a * np.cos(th)) / den, np.nan)
    return h - y_level

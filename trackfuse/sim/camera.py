"""Pinhole camera with a per-frame pose, for the scene simulator.

World frame: a ground plane in metres, x and y on the ground, z up (right-handed). Camera
frame (OpenCV): x right, y down, z forward along the optical axis. The pose of frame k is the
camera centre `position[k]` (x, y, z metres; z is the height above the ground), the heading
`yaw[k]` (radians, direction of the optical axis on the ground, counter-clockwise from +x) and
the `pitch[k]` (radians, positive looking down). There is no roll.

Depth is the camera-frame z (metres along the optical axis), the meaning of gt/depth.txt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

#: Points nearer than this along the optical axis (metres) count as behind the camera.
NEAR_PLANE_M = 0.3


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics plus one pose per frame.

    Attributes:
        fx, fy, cx, cy: intrinsics in pixels.
        width, height: image size in pixels.
        position: (F, 3) camera centre per frame, metres (z = height above ground).
        yaw: (F,) heading of the optical axis, radians.
        pitch: (F,) downward tilt, radians (positive looks down).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    position: F64
    yaw: F64
    pitch: F64

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=np.float64).reshape(-1, 3)
        f = len(pos)
        yaw = np.broadcast_to(np.asarray(self.yaw, dtype=np.float64), (f,)).copy()
        pitch = np.broadcast_to(np.asarray(self.pitch, dtype=np.float64), (f,)).copy()
        if f == 0:
            raise ValueError("CameraModel.position must hold at least one pose")
        if min(self.fx, self.fy) <= 0 or self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"CameraModel needs positive fx, fy, width, height; got fx={self.fx}, "
                f"fy={self.fy}, size={self.width}x{self.height}"
            )
        if not (np.isfinite(pos).all() and np.isfinite(yaw).all() and np.isfinite(pitch).all()):
            raise ValueError("CameraModel pose arrays must be finite")
        if (pos[:, 2] <= 0).any():
            raise ValueError("CameraModel.position z (height above ground) must be positive")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "yaw", yaw)
        object.__setattr__(self, "pitch", pitch)

    @classmethod
    def static(
        cls,
        *,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        position: ArrayLike,
        yaw: float,
        pitch: float,
        n_frames: int,
    ) -> CameraModel:
        """A camera that holds one pose for `n_frames` frames."""
        pos = np.tile(np.asarray(position, dtype=np.float64).reshape(1, 3), (n_frames, 1))
        return cls(
            fx, fy, cx, cy, width, height, pos, np.full(n_frames, yaw), np.full(n_frames, pitch)
        )

    @property
    def n_frames(self) -> int:
        return len(self.position)

    @property
    def is_static(self) -> bool:
        return bool(
            np.ptp(self.position, axis=0).max() == 0
            and np.ptp(self.yaw) == 0
            and np.ptp(self.pitch) == 0
        )

    @property
    def intrinsics(self) -> F64:
        """(3, 3) K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def rotation(self) -> F64:
        """(F, 3, 3) world -> camera rotations; rows are the camera's right, down, forward axes."""
        cy_, sy = np.cos(self.yaw), np.sin(self.yaw)
        cp, sp = np.cos(self.pitch), np.sin(self.pitch)
        forward = np.stack([cp * cy_, cp * sy, -sp], axis=-1)
        right = np.stack([sy, -cy_, np.zeros_like(sy)], axis=-1)
        down = np.cross(forward, right)
        return np.stack([right, down, forward], axis=-2)

    def to_camera(self, points: ArrayLike, frames: ArrayLike | None = None) -> F64:
        """World points -> camera-frame points.

        Args:
            points: (F, ..., 3) world points, one leading row per frame (or per entry of `frames`).
            frames: optional (F,) 0-based frame indices selecting the poses; default all frames.

        Returns:
            (F, ..., 3) camera-frame points (x right, y down, z forward), metres.
        """
        p = np.asarray(points, dtype=np.float64)
        idx = np.arange(self.n_frames) if frames is None else np.asarray(frames, dtype=np.int64)
        if p.shape[0] != len(idx) or p.shape[-1] != 3:
            raise ValueError(f"points must have shape ({len(idx)}, ..., 3), got {p.shape}")
        rot = self.rotation()[idx]  # (F, 3, 3)
        rel = p - self.position[idx].reshape((len(idx),) + (1,) * (p.ndim - 2) + (3,))
        flat = rel.reshape(len(idx), -1, 3)
        cam = np.einsum("fij,fnj->fni", rot, flat)
        return cam.reshape(p.shape)

    def project(self, points: ArrayLike, frames: ArrayLike | None = None) -> tuple[F64, F64]:
        """World points -> pixels and depth.

        Returns:
            uv (F, ..., 2) pixels (NaN where depth < NEAR_PLANE_M) and depth (F, ...) metres.
        """
        cam = self.to_camera(points, frames)
        z = cam[..., 2]
        ok = z >= NEAR_PLANE_M
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(ok, self.fx * cam[..., 0] / z + self.cx, np.nan)
            v = np.where(ok, self.fy * cam[..., 1] / z + self.cy, np.nan)
        return np.stack([u, v], axis=-1), z

    def pixel_rays(self, uv: ArrayLike, frames: ArrayLike) -> F64:
        """Pixels -> world ray directions scaled so that one unit of length is one metre of depth.

        Args:
            uv: (F, ..., 2) pixel coordinates.
            frames: (F,) 0-based frame indices.

        Returns:
            (F, ..., 3) world directions d with camera-frame z = 1, so the point at depth s
            on the ray is position[frame] + s * d.
        """
        q = np.asarray(uv, dtype=np.float64)
        idx = np.asarray(frames, dtype=np.int64)
        cam = np.stack(
            [
                (q[..., 0] - self.cx) / self.fx,
                (q[..., 1] - self.cy) / self.fy,
                np.ones(q.shape[:-1]),
            ],
            axis=-1,
        )
        rot = self.rotation()[idx]  # world -> camera; its transpose maps camera -> world
        flat = cam.reshape(len(idx), -1, 3)
        world = np.einsum("fji,fnj->fni", rot, flat)
        return world.reshape(cam.shape)

    def ground_points(self, uv: ArrayLike, frame: int) -> F64:
        """Pixels (..., 2) -> ground-plane points (..., 2) metres of one frame (NaN above horizon)."""
        q = np.asarray(uv, dtype=np.float64)
        d = self.pixel_rays(q[None], [frame])[0]
        h = self.position[frame, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d[..., 2] < -1e-9, -h / d[..., 2], np.nan)
        return self.position[frame, :2] + s[..., None] * d[..., :2]

    def json_dict(self) -> dict[str, float]:
        """The camera.json fields: intrinsics, height above ground and pitch of frame 1."""
        return {
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "height_m": float(self.position[0, 2]),
            "pitch_deg": float(np.degrees(self.pitch[0])),
        }

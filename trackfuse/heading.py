"""Heading calibration: the offset between a phone's compass heading and its person's direction
of walking on the camera's ground plane, the camera's north from the phones that agree, and a
phone's heading turned into a direction in the camera's ground plane and image.

Angles (degrees, all measured clockwise seen from above, as compass bearings):
- phone bearing beta: the phone's pointing vector (below) clockwise from the phones' north
  (the reference frame of its orientation quaternion, east-north-up).
- track bearing tau: the direction of walking on the ground plane clockwise from the camera's
  optical axis (trackfuse.geometry level frame: tau = 0 walks away from the camera along +z,
  tau = 90 walks to the right, +x).
- offset = wrap(beta - tau) = north_deg + holding_yaw: `north_deg` is the compass bearing of
  the optical axis (camera.json, shared/specs/sequence-format.md) and `holding_yaw` the bearing
  of the phone's pointing vector relative to the direction of walking. It stays put while the
  phone is carried the same way and jumps when it is put away.

The pointing vector is a fixed phone-frame vector made horizontal for the phone's posture:
(e_y - e_z) (the screen's top minus its normal, i.e. forward for a phone held screen up, top
ahead, and the back camera's direction for a phone upright in a pocket) with the component
along the phone-frame up vector (the posture, from the quaternion or the gravity sensor)
removed where that keeps half its length, else e_x made horizontal (they are orthonormal, so
e_x then keeps at least 0.87 of its length). The posture is fixed when a segment starts, so a tilted, rocking phone
still gives one bearing per walking direction.

The estimator (`HeadingEstimator`, vectorised over phones, one `update` per frame):
- a sample is a matched (track, phone) frame while walking: the track's ground speed (over
  `baseline_s`) above `min_speed_mps` and, where the IMU is known, steps in it;
- each phone keeps a circular histogram (5-degree bins, each sample weighted by the seconds
  it stands for) of the differences beta - tau, decaying over `memory_s`; the offset is its
  robust circular estimate: the mode of its von Mises kernel density (`kernel_deg`), then the
  mean of the samples within `window_deg` of it (a redescending M-estimate: turns, where the
  track's direction lags the phone's, and bad track directions get no weight, and a wrong
  start cannot hold the estimate as a running reweighted mean can); its spread is the RMS
  residual within `reject_deg`, its standard error spread * sqrt(corr_s / walking seconds)
  with `floor_deg` (the phone's own heading drift) added in quadrature;
- a change-point test restarts the estimate when the mode of a short-memory histogram
  (`cp_memory_s`) lies more than `jump_deg` from the estimate with at least `cp_consistency`
  of its weight near it (the phone was put away), or the posture turns by more than
  `posture_jump_deg`; the new segment starts at the best split of the recent samples (the
  one that fewest samples contradict) and keeps those after it.

Per camera (`camera_north`): camera.json's north_deg when given (each phone's holding yaw is then
reported); otherwise the weighted mean of the largest cluster (within `consensus_deg`) of the
hand-held phones' offsets, where that cluster holds more than half of their weight. A phone
held for reading (screen up, top raised towards the user, not rolled: `hand_like`) points
where its owner walks, so its offset is the camera's north up to the hand's yaw
(`hand_yaw_std_deg`). Pocket phones point forward or backward (their offsets agree with each
other at north or north + 180) and bag phones anywhere, so they never vote; without a
hand-held phone the north is unknown (null).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.config import Config, bounded
from trackfuse.geometry import (
    CameraLike,
    foot_to_ground,
    ground_motion,
    ground_positions,
    ground_to_image,
)

F64 = NDArray[np.float64]
SOURCES = ("camera.json", "phones")

__all__ = [
    "CameraNorth",
    "HeadingCalibration",
    "HeadingConfig",
    "HeadingEstimator",
    "Segment",
    "calibrate_tracks",
    "camera_north",
    "circular_mean_deg",
    "hand_like",
    "image_direction",
    "mag_bearing_deg",
    "phone_bearing_deg",
    "phone_up",
    "pointing_axis",
    "track_bearing_deg",
    "track_ground",
    "wrap_deg",
    "write_heading_json",
]


@dataclass(frozen=True, kw_only=True)
class HeadingConfig(Config):
    """Heading-calibration thresholds (units in the names; trade-offs in docs/heading.md)."""

    min_speed_mps: float = bounded(0.5, 0.0, 5.0, "track ground speed counted as walking")
    baseline_s: float = bounded(1.5, 0.1, 10.0, "time baseline of the track's direction")
    step_std_mps2: float = bounded(0.25, 0.0, 20.0, "IMU acceleration std (1 s) counted as steps")
    window_deg: float = bounded(25.0, 2.0, 90.0, "half-width of the mean about the mode")
    kernel_deg: float = bounded(10.0, 1.0, 60.0, "width of the von Mises kernel of the mode")
    reject_deg: float = bounded(90.0, 5.0, 180.0, "residuals beyond this leave the spread")
    memory_s: float = bounded(600.0, 5.0, 1e6, "decay time of the offset's window, seconds")
    warmup_s: float = bounded(3.0, 0.0, 60.0, "walking seconds before the spread is trusted")
    corr_s: float = bounded(2.0, 0.01, 60.0, "seconds between independent samples")
    floor_deg: float = bounded(1.5, 0.0, 30.0, "least std of an offset (phone heading drift)")
    jump_deg: float = bounded(45.0, 5.0, 180.0, "offset change that restarts the estimate")
    cp_memory_s: float = bounded(3.0, 0.5, 60.0, "memory of the change-point mean, seconds")
    cp_min_s: float = bounded(3.0, 0.5, 60.0, "walking seconds the jump must be seen for")
    cp_consistency: float = bounded(0.7, 0.0, 1.0, "resultant length of the recent residuals")
    posture_jump_deg: float = bounded(35.0, 5.0, 180.0, "posture turn that restarts")
    min_segment_s: float = bounded(4.0, 0.0, 600.0, "walking seconds before a jump is tested")
    buffer: int = bounded(200, 10, 100_000, "recent samples kept for the jump split", integer=True)
    consensus_deg: float = bounded(25.0, 1.0, 90.0, "phones within this agree on north")
    hand_yaw_std_deg: float = bounded(10.0, 0.0, 90.0, "spread of a hand's yaw about walking")
    screen_up_min: float = bounded(0.35, -1.0, 1.0, "hand-held: phone-frame up z above this")
    top_up_min: float = bounded(0.15, -1.0, 1.0, "hand-held: phone-frame up y above this")
    roll_max: float = bounded(0.4, 0.0, 1.0, "hand-held: |phone-frame up x| below this")
    north_min_walk_s: float = bounded(5.0, 0.0, 600.0, "walking seconds before a phone votes")


# -- angles --------------------------------------------------------------------------------------
def wrap_deg(x: ArrayLike) -> F64:
    """Angles wrapped to [-180, 180) degrees (NaN stays NaN)."""
    a = np.asarray(x, dtype=np.float64)
    return (a + 180.0) % 360.0 - 180.0


def circular_mean_deg(
    angles: ArrayLike, weights: ArrayLike | None = None, axis: int = -1
) -> tuple[F64, F64]:
    """Weighted circular mean along `axis`, ignoring NaN angles.

    Returns:
        mean (degrees in [-180, 180), NaN where no weight) and resultant length R in [0, 1]
        (1: all agree; 0: no weight or uniform).
    """
    a = np.radians(np.asarray(angles, dtype=np.float64))
    w = np.ones_like(a) if weights is None else np.broadcast_to(np.asarray(weights, float), a.shape)
    ok = np.isfinite(a) & np.isfinite(w)
    w = np.where(ok, w, 0.0)
    c = (w * np.cos(np.where(ok, a, 0.0))).sum(axis)
    s = (w * np.sin(np.where(ok, a, 0.0))).sum(axis)
    tot = w.sum(axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(tot > 0, np.hypot(c, s) / tot, 0.0)
        mean = np.where(tot > 0, wrap_deg(np.degrees(np.arctan2(s, c))), np.nan)
    return mean, r


# -- phone orientation ---------------------------------------------------------------------------
def _check_last(name: str, x: ArrayLike, n: int) -> F64:
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1:] != (n,):
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def _unit_quat(quat: ArrayLike) -> F64:
    """(..., 4) quaternions (w, x, y, z) normalised; NaN rows where the norm is not near 1."""
    q = _check_last("quat", quat, 4)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        bad = ~(np.isfinite(n) & (np.abs(n - 1.0) < 0.2))
        return np.where(bad, np.nan, q / n)


def _rotate(q: F64, v: F64) -> F64:
    """R(q) v for quaternions (..., 4) (w, x, y, z) and vectors (..., 3): phone -> reference."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return np.stack(
        [r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz,
         r20 * vx + r21 * vy + r22 * vz], -1,
    )  # fmt: skip


def phone_up(quat: ArrayLike) -> F64:
    """The reference frame's up in phone coordinates, R^T e_z, (..., 3) unit vectors from
    (..., 4) quaternions (w, x, y, z); NaN where the quaternion is missing or not unit."""
    q = _unit_quat(quat)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)


def pointing_axis(up: ArrayLike) -> F64:
    """The phone's pointing vector for a posture: (e_y - e_z) / sqrt(2) made perpendicular to
    the phone-frame up vector `up` (..., 3) where that keeps at least half its length, else e_x
    made perpendicular to it (the two are orthonormal, so e_x then keeps at least 0.87: a
    well-conditioned horizontal vector for every posture); (..., 3) unit."""
    u = _check_last("up", up, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        v = np.broadcast_to(np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0), u.shape)
        a = v - (v * u).sum(-1, keepdims=True) * u
        na = np.linalg.norm(a, axis=-1, keepdims=True)
        ex = np.broadcast_to(np.array([1.0, 0.0, 0.0]), u.shape)
        b = ex - (ex * u).sum(-1, keepdims=True) * u
        nb = np.linalg.norm(b, axis=-1, keepdims=True)
        out = np.where(na >= 0.5, a / na, b / nb)
    return out


def phone_bearing_deg(quat: ArrayLike, axis: ArrayLike) -> F64:
    """Compass bearing (degrees clockwise from the phones' north, [-180, 180)) of the
    phone-frame vector `axis` (..., 3) under orientations `quat` (..., 4) (w, x, y, z;
    phone -> east-north-up); NaN where either is missing."""
    q = _unit_quat(quat)
    a = _check_last("axis", axis, 3)
    w = _rotate(q, np.broadcast_to(a, q.shape[:-1] + (3,)))
    with np.errstate(invalid="ignore"):
        return wrap_deg(np.degrees(np.arctan2(w[..., 0], w[..., 1])))


def mag_bearing_deg(mag: ArrayLike, grav: ArrayLike, axis: ArrayLike) -> F64:
    """The same bearing from the magnetometer (..., 3) microtesla and the gravity sensor
    (..., 3) m/s^2 (pointing up, as Android reports it), both in the phone frame: east =
    mag x up, north = up x east. NaN where either is missing or degenerate."""
    m = _check_last("mag", mag, 3)
    g = _check_last("grav", grav, 3)
    a = _check_last("axis", axis, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = g / np.linalg.norm(g, axis=-1, keepdims=True)
        e = np.cross(m, u)
        ne = np.linalg.norm(e, axis=-1, keepdims=True)
        e = np.where(ne > 1e-6, e / ne, np.nan)
        n = np.cross(u, e)
        return wrap_deg(np.degrees(np.arctan2((a * e).sum(-1), (a * n).sum(-1))))


# -- track direction -----------------------------------------------------------------------------
def track_bearing_deg(
    positions: ArrayLike, times: ArrayLike, baseline_s: float = 1.5
) -> tuple[F64, F64]:
    """Direction of walking of ground-plane paths, clockwise from the optical axis.

    Args:
        positions: (N, T, 2) level-frame ground positions (x right, z forward), metres, NaN
            where unknown (`trackfuse.geometry.ground_positions`).
        times: (T,) or (N, T) seconds.
        baseline_s: displacement baseline (`trackfuse.geometry.ground_motion`).
    Returns:
        bearing (N, T) degrees in [-180, 180) and speed (N, T) m/s, NaN where unknown.
    """
    speed, heading = ground_motion(positions, times, baseline_s)
    return wrap_deg(90.0 - np.degrees(heading)), speed


def track_ground(layouts: ArrayLike, camera: CameraLike) -> F64:
    """Ground positions (N, 2) level-frame metres of boxes (N, 5) [cx, cy, w, h, depth]: the
    feet (bottom centre) through the ground plane where the camera's height is known (a box's
    bottom edge is steadier than a depth estimate), else the box centres at their depth; NaN
    where neither is known."""
    lay = np.asarray(layouts, np.float64)
    gp = ground_positions(lay, camera)
    h = getattr(camera, "height_m", None)
    if h is None or not (math.isfinite(h) and h > 0):
        return gp
    x, z, _ = foot_to_ground(lay[..., 0], lay[..., 1] + lay[..., 3] / 2, camera)  # type: ignore[arg-type]
    feet = np.stack([x, z], -1)
    return np.where(np.isfinite(feet), feet, gp)


def image_direction(
    camera: CameraLike, ground_xz: ArrayLike, bearing_deg: ArrayLike, step_m: float = 1.0
) -> F64:
    """Image direction of walking: unit (du, dv) pixel vectors of a step of `step_m` metres on
    the ground from `ground_xz` (..., 2) level-frame metres along `bearing_deg` (...) (track
    bearing convention), at the feet; NaN where the camera height is unknown or the points
    are behind the camera."""
    p = _check_last("ground_xz", ground_xz, 2)
    b = np.radians(np.asarray(bearing_deg, dtype=np.float64))
    dx, dz = np.sin(b) * step_m, np.cos(b) * step_m
    zero = np.zeros(np.broadcast_shapes(p.shape[:-1], b.shape))
    u0, v0, _ = ground_to_image(p[..., 0] + zero, p[..., 1] + zero, zero, camera)  # type: ignore[arg-type]
    u1, v1, _ = ground_to_image(p[..., 0] + dx, p[..., 1] + dz, zero, camera)  # type: ignore[arg-type]
    d = np.stack([u1 - u0, v1 - v0], -1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        return np.where(n > 0, d / n, np.nan)


# -- the online estimator ------------------------------------------------------------------------
N_BINS = 72  # 5-degree bins of the circular histograms
_CENTRES = -180.0 + (np.arange(N_BINS) + 0.5) * (360.0 / N_BINS)


def _splat(d: F64, w: F64) -> F64:
    """(N, N_BINS) histogram contributions of angles d (N,) degrees with weights w (N,), split
    linearly between the two nearest bin centres (so the mean of the bins is the mean of d);
    NaN angles or weights add nothing."""
    d = np.asarray(d, np.float64).reshape(-1)
    w = np.asarray(w, np.float64).reshape(-1)
    ok = np.isfinite(d) & np.isfinite(w)
    x = (np.where(ok, d, 0.0) + 180.0) / (360.0 / N_BINS) - 0.5
    lo = np.floor(x).astype(np.int64)
    frac = x - lo
    out = np.zeros((len(d), N_BINS))
    rows = np.arange(len(d))
    ww = np.where(ok, w, 0.0)
    np.add.at(out, (rows, lo % N_BINS), ww * (1.0 - frac))
    np.add.at(out, (rows, (lo + 1) % N_BINS), ww * frac)
    return out


_KERNELS: dict[float, F64] = {}


def _kernel(width_deg: float) -> F64:
    """(N_BINS, N_BINS) circulant von Mises smoothing matrix (concentration 1 / width^2)."""
    if width_deg not in _KERNELS:
        diff = np.radians(_CENTRES[:, None] - _CENTRES[None, :])
        _KERNELS[width_deg] = np.exp((np.cos(diff) - 1.0) / math.radians(width_deg) ** 2)
    return _KERNELS[width_deg]


def _mode_mean(h: F64, cfg: HeadingConfig) -> tuple[F64, F64, F64]:
    """Robust circular estimate of histograms h (P, N_BINS): the mode of the von Mises kernel
    density, then the weighted circular mean of the bins within `window_deg` of it (twice, the
    second about the first mean). Returns mean (P,) degrees (NaN for an empty histogram), the
    weighted RMS residual (P,) of the bins within `reject_deg`, and the total weight (P,)."""
    tot = h.sum(1)
    mode = _CENTRES[np.argmax(h @ _kernel(cfg.kernel_deg), axis=1)]
    mean = mode
    for _ in range(2):
        r = wrap_deg(_CENTRES[None, :] - mean[:, None])
        w = np.where(np.abs(r) <= cfg.window_deg, h, 0.0)
        ws = w.sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where(ws > 0, (w * r).sum(1) / ws, 0.0)
        mean = wrap_deg(mean + shift)
    r = wrap_deg(_CENTRES[None, :] - mean[:, None])
    w = np.where(np.abs(r) <= cfg.reject_deg, h, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.sqrt((w * r**2).sum(1) / w.sum(1))
    empty = tot <= 0
    return np.where(empty, np.nan, mean), np.where(empty, np.nan, spread), tot


def _mass_near(h: F64, centre: F64, half_deg: float) -> F64:
    """(P,) share of each histogram's weight within `half_deg` of `centre` (P,) degrees."""
    tot = h.sum(1)
    with np.errstate(invalid="ignore"):
        near = np.abs(wrap_deg(_CENTRES[None, :] - centre[:, None])) <= half_deg
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, (h * near).sum(1) / tot, 0.0)


@dataclass(frozen=True)
class Segment:
    """One stretch of a phone carried the same way: start/end seconds (camera clock), the
    offset and its std (degrees), matched walking seconds, and why it started ("start",
    "jump": the offset jumped, "posture": the phone turned over)."""

    start_s: float
    end_s: float
    offset_deg: float
    std_deg: float
    walking_s: float
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "start_s": _r(self.start_s), "end_s": _r(self.end_s),
            "offset_deg": _r(self.offset_deg), "std_deg": _r(self.std_deg),
            "walking_s": _r(self.walking_s), "reason": self.reason,
        }  # fmt: skip


def _r(x: float, nd: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


class HeadingEstimator:
    """Online per-phone heading offset (module docstring), vectorised over P phones.

    Args:
        phone_ids: (P,) names, in the order of every `update` array.
        config: thresholds.
    """

    def __init__(self, phone_ids: Sequence[str], config: HeadingConfig | None = None) -> None:
        self.config = config or HeadingConfig()
        self.phone_ids = [str(p) for p in phone_ids]
        if len(set(self.phone_ids)) != len(self.phone_ids):
            raise ValueError(f"phone_ids must be distinct, got {self.phone_ids}")
        p = len(self.phone_ids)
        self._axis = np.full((p, 3), np.nan)  # pointing vector of the segment (phone frame)
        self._up_ref = np.full((p, 3), np.nan)  # posture when the segment started
        self._up_s = np.full((p, 3), np.nan)  # smoothed posture
        self._h = np.zeros((p, N_BINS))  # decayed circular histogram of the differences
        self._hs = np.zeros((p, N_BINS))  # the same with the change-point's short memory
        self._walk = np.zeros(p)  # decayed walking seconds of the segment
        self._walk_raw = np.zeros(p)  # undecayed walking seconds of the segment
        self._t_last = np.full(p, np.nan)  # last sample of each phone
        self._t_prev: float | None = None  # last update
        self._seg_start = np.full(p, np.nan)
        self._reason = ["start"] * p
        self._buf_t = np.full((p, self.config.buffer), np.nan)  # recent samples: time, diff, dt
        self._buf_d = np.full((p, self.config.buffer), np.nan)
        self._buf_dt = np.zeros((p, self.config.buffer))
        self._buf_tau = np.full((p, self.config.buffer), np.nan)  # and what d came from
        self._buf_q = np.full((p, self.config.buffer, 4), np.nan)
        self._buf_i = np.zeros(p, np.int64)
        self._posture_sum = np.zeros((p, 3))  # summed up vectors of the segment
        self.closed: list[list[Segment]] = [[] for _ in range(p)]

    # -- state ----------------------------------------------------------------------------
    @property
    def offset_deg(self) -> F64:
        """(P,) current offset, degrees in [-180, 180); NaN before any walking sample."""
        return _mode_mean(self._h, self.config)[0]

    @property
    def walking_s(self) -> F64:
        """(P,) matched walking seconds of the current segment (not decayed)."""
        return self._walk_raw.copy()

    @property
    def std_deg(self) -> F64:
        """(P,) standard error of the offset, degrees (inf before any sample): the weighted
        RMS residual times sqrt(corr_s / walking seconds), with `floor_deg` added in
        quadrature; the spread is taken as at least `window_deg` / 2 until `warmup_s`."""
        cfg = self.config
        with np.errstate(invalid="ignore", divide="ignore"):
            _, spread, tot = _mode_mean(self._h, cfg)
            spread = np.where(
                self._walk_raw < cfg.warmup_s, np.maximum(spread, cfg.window_deg / 2), spread
            )
            n_eff = np.maximum(self._walk / cfg.corr_s, 1.0)
            sd = np.sqrt(spread**2 / n_eff + cfg.floor_deg**2)
        return np.where(tot > 0, sd, np.inf)

    @property
    def posture_up(self) -> F64:
        """(P, 3) mean phone-frame up vector of the current segment (NaN before a sample)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.linalg.norm(self._posture_sum, axis=-1, keepdims=True)
            return np.where(n > 0, self._posture_sum / n, np.nan)

    @property
    def axis(self) -> F64:
        """(P, 3) each phone's pointing vector of its current segment (phone frame; NaN
        before its first sample), a copy: what `HeadingCalibration.direction` needs."""
        return self._axis.copy()

    def segments(self, t_end: float | None = None) -> list[list[Segment]]:
        """Per phone: its closed segments plus the current one (ending at `t_end`, default the
        phone's last sample)."""
        off, sd = self.offset_deg, self.std_deg
        out = []
        for i in range(len(self.phone_ids)):
            segs = list(self.closed[i])
            if math.isfinite(self._seg_start[i]) and self._h[i].sum() > 0:
                end = self._t_last[i] if t_end is None else float(t_end)
                segs.append(Segment(float(self._seg_start[i]), float(end), float(off[i]),
                                    float(sd[i]), float(self._walk_raw[i]), self._reason[i]))  # fmt: skip
            out.append(segs)
        return out

    # -- update ---------------------------------------------------------------------------
    def update(
        self,
        t: float,
        track_bearing: ArrayLike,
        walking: ArrayLike,
        quat: ArrayLike | None = None,
        *,
        mag: ArrayLike | None = None,
        grav: ArrayLike | None = None,
        dt: float | None = None,
    ) -> F64:
        """Add one frame.

        Args:
            t: seconds (camera clock), increasing between calls.
            track_bearing: (P,) the matched track's bearing (degrees, `track_bearing_deg`),
                NaN where the phone has no matched, seen track this frame.
            walking: (P,) bool, the person walks (speed and steps).
            quat: (P, 4) orientation (w, x, y, z), NaN where missing.
            mag, grav: (P, 3) magnetometer and gravity, the fallback where quat is missing.
            dt: seconds this frame stands for (default: since the previous update, at most 1).
        Returns:
            (P,) the current offsets, degrees.
        """
        cfg = self.config
        p = len(self.phone_ids)
        tau = np.asarray(track_bearing, dtype=np.float64).reshape(-1)
        walk = np.asarray(walking, dtype=bool).reshape(-1)
        if tau.shape != (p,) or walk.shape != (p,):
            raise ValueError(f"track_bearing and walking must have shape ({p},)")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        q = np.full((p, 4), np.nan) if quat is None else _check_last("quat", quat, 4).reshape(p, 4)
        up = phone_up(q)
        if grav is not None:
            g = _check_last("grav", grav, 3).reshape(p, 3)
            with np.errstate(invalid="ignore", divide="ignore"):
                gu = g / np.linalg.norm(g, axis=-1, keepdims=True)
            up = np.where(np.isfinite(up), up, gu)
        up_ok = np.isfinite(up).all(-1)
        # time step and decay
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f"t must not decrease between updates ({t} < {self._t_prev})")
        if dt is not None:
            if not (math.isfinite(dt) and dt >= 0):
                raise ValueError(f"dt must be finite and >= 0, got {dt}")
            step = np.full(p, float(dt))
        else:
            prev = t if self._t_prev is None else self._t_prev
            step = np.full(p, min(max(t - prev, 0.0), 1.0))
        self._t_prev = t
        # posture: smoothed up vector, reference set at the first sample of a segment
        a_up = 1.0 - np.exp(-step / 2.0)
        self._up_s = np.where(
            up_ok[:, None],
            np.where(np.isfinite(self._up_s), (1 - a_up[:, None]) * self._up_s + a_up[:, None] * np.nan_to_num(up), up),
            self._up_s,
        )  # fmt: skip
        new_ref = up_ok & ~np.isfinite(self._up_ref).all(-1)
        self._up_ref[new_ref] = up[new_ref]
        self._axis[new_ref] = pointing_axis(up[new_ref])
        beta = phone_bearing_deg(q, self._axis)
        if mag is not None and grav is not None:
            mb = mag_bearing_deg(_check_last("mag", mag, 3).reshape(p, 3), g, self._axis)
            beta = np.where(np.isfinite(beta), beta, mb)
        d = wrap_deg(beta - tau)
        use = walk & np.isfinite(d) & (step > 0)
        self._t_last = np.where(use, t, self._t_last)
        # posture change-point
        with np.errstate(invalid="ignore"):
            cos_turn = (self._up_s * self._up_ref).sum(-1) / np.maximum(
                np.linalg.norm(self._up_s, axis=-1) * np.linalg.norm(self._up_ref, axis=-1), 1e-12
            )
        turned = use & (cos_turn < math.cos(math.radians(cfg.posture_jump_deg)))
        for i in np.flatnonzero(turned):
            self._restart(int(i), t, "posture", keep_from=t, up=up[i])
        beta = np.where(turned, phone_bearing_deg(q, self._axis), beta)
        d = wrap_deg(beta - tau)
        use = walk & np.isfinite(d) & (step > 0)
        if not use.any():
            return self.offset_deg
        # the decayed histograms
        decay = np.exp(-step / cfg.memory_s)
        est = self.offset_deg
        add = _splat(d, np.where(use, step, 0.0))
        self._h = np.where(use[:, None], decay[:, None] * self._h + add, self._h)
        cdec = np.exp(-step / cfg.cp_memory_s)
        self._hs = np.where(use[:, None], cdec[:, None] * self._hs + add, self._hs)
        self._walk = np.where(use, decay * self._walk + step, self._walk)
        self._walk_raw = np.where(use, self._walk_raw + step, self._walk_raw)
        self._posture_sum = np.where(
            use[:, None], self._posture_sum + np.nan_to_num(up) * step[:, None], self._posture_sum
        )
        self._seg_start = np.where(use & ~np.isfinite(self._seg_start), t, self._seg_start)
        # recent samples
        for i in np.flatnonzero(use):
            k = self._buf_i[i] % cfg.buffer
            self._buf_t[i, k], self._buf_d[i, k], self._buf_dt[i, k] = t, d[i], step[i]
            self._buf_tau[i, k], self._buf_q[i, k] = tau[i], q[i]
            self._buf_i[i] += 1
        # the short memory's mode against the estimate before this frame
        short, _, short_w = _mode_mean(self._hs, cfg)
        with np.errstate(invalid="ignore"):
            shift = wrap_deg(short - est)
        consist = _mass_near(self._hs, short, cfg.window_deg)
        cp_seen = short_w
        fire = (
            use
            & (self._walk_raw >= cfg.min_segment_s + cfg.cp_min_s)
            & (np.abs(shift) > cfg.jump_deg)
            & (consist > cfg.cp_consistency)
            & (cp_seen >= min(cfg.cp_min_s, cfg.cp_memory_s) * 0.5)
        )
        for i in np.flatnonzero(fire):
            self._jump(int(i), t, float(est[i]))
        return self.offset_deg

    def _recent(self, i: int) -> tuple[F64, F64, F64]:
        """Phone i's buffered samples in time order: times, differences, seconds."""
        o = self._recent_order(i)
        return self._buf_t[i][o], self._buf_d[i][o], self._buf_dt[i][o]

    def _recent_order(self, i: int) -> NDArray[np.int64]:
        order = np.argsort(self._buf_t[i])
        return order[np.isfinite(self._buf_t[i][order])]

    def _jump(self, i: int, t: float, old: float) -> None:
        """Split the recent samples where they leave the old offset; restart from there."""
        bt, bd, _ = self._recent(i)
        bt, bd = bt[bt >= self._seg_start[i]], bd[bt >= self._seg_start[i]]
        off = np.abs(wrap_deg(bd - old)) > self.config.jump_deg / 2
        # errors of the split before sample k: on-offset after k plus off-offset before k
        before_off = np.concatenate([[0], np.cumsum(off)])
        after_on = np.concatenate([np.cumsum((~off)[::-1])[::-1], [0]])
        k = int(np.argmin(before_off + after_on)) if len(bt) else 0
        t_jump = float(bt[k]) if k < len(bt) else t
        o = self._recent_order(i)
        after = self._buf_t[i][o] >= t_jump
        ups = phone_up(self._buf_q[i][o][after])  # the posture since the jump
        ups = ups[np.isfinite(ups).all(-1)]
        up = ups.mean(0) if len(ups) else self._up_s[i].copy()
        self._restart(i, t_jump, "jump", keep_from=t_jump, up=up / np.linalg.norm(up))

    def _restart(
        self, i: int, t_new: float, reason: str, keep_from: float, up: F64 | None = None
    ) -> None:
        if self._h[i].sum() > 0 and math.isfinite(self._seg_start[i]):
            seg = Segment(float(self._seg_start[i]), float(t_new), float(self.offset_deg[i]),
                          float(self.std_deg[i]), float(self._walk_raw[i]), self._reason[i])  # fmt: skip
            self.closed[i].append(seg)
        o = self._recent_order(i)
        bt, bd, bdt = self._buf_t[i][o], self._buf_d[i][o], self._buf_dt[i][o]
        if up is not None and np.isfinite(up).all():
            # a new posture: a new pointing vector, and the kept samples' differences again
            # with it (those without a quaternion, from the magnetometer, are dropped)
            self._up_ref[i] = up
            self._axis[i] = pointing_axis(up)
            self._up_s[i] = up
            self._posture_sum[i] = 0.0
            bq, btau = self._buf_q[i][o], self._buf_tau[i][o]
            bd = wrap_deg(phone_bearing_deg(bq, self._axis[i]) - btau)
            self._buf_d[i][o] = bd
        keep = (bt >= keep_from) & np.isfinite(bd)
        if reason == "posture":  # the samples before the turn were taken in the old posture
            keep[:] = False
        self._h[i] = _splat(bd[keep], bdt[keep]).sum(0)
        self._hs[i] = 0.0
        self._walk[i] = self._walk_raw[i] = float(bdt[keep].sum())
        self._seg_start[i] = float(bt[keep][0]) if keep.any() else np.nan
        self._reason[i] = reason
        if not keep.any():
            self._seg_start[i] = np.nan
        self._buf_t[i] = np.where(self._buf_t[i] >= keep_from, self._buf_t[i], np.nan)


# -- camera north --------------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraNorth:
    """The camera's north: degrees (compass bearing of the optical axis), its std, where it
    came from ("camera.json" | "phones" | None: unknown) and the phones that voted."""

    north_deg: float | None
    std_deg: float | None
    source: str | None
    phones: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "north_deg": None if self.north_deg is None else _r(self.north_deg),
            "std_deg": None if self.std_deg is None else _r(self.std_deg),
            "source": self.source, "phones": list(self.phones),
        }  # fmt: skip


def camera_north(
    phone_ids: Sequence[str],
    offsets_deg: ArrayLike,
    std_deg: ArrayLike,
    walking_s: ArrayLike,
    up: ArrayLike,
    *,
    known_deg: float | None = None,
    config: HeadingConfig | None = None,
) -> CameraNorth:
    """The camera's north from the phones' offsets (module docstring).

    Args:
        phone_ids: (P,) names.
        offsets_deg, std_deg, walking_s: (P,) each phone's current offset, its std and its
            matched walking seconds.
        up: (P, 3) each phone's mean phone-frame up vector (posture, `hand_like`).
        known_deg: camera.json's north_deg (then returned as it is, source "camera.json").
    """
    cfg = config or HeadingConfig()
    if known_deg is not None:
        if not math.isfinite(known_deg):
            raise ValueError(f"known_deg must be finite, got {known_deg}")
        return CameraNorth(float(wrap_deg(known_deg)), 0.0, "camera.json")
    ids = [str(p) for p in phone_ids]
    off = np.asarray(offsets_deg, np.float64).reshape(-1)
    sd = np.asarray(std_deg, np.float64).reshape(-1)
    ws = np.asarray(walking_s, np.float64).reshape(-1)
    u = np.asarray(up, np.float64).reshape(-1, 3)
    if not (len(ids) == len(off) == len(sd) == len(ws) == len(u)):
        raise ValueError(
            "phone_ids, offsets_deg, std_deg, walking_s and up must have one row per phone"
        )
    ok = np.isfinite(off) & np.isfinite(sd) & (ws >= cfg.north_min_walk_s)
    idx = np.flatnonzero(ok & hand_like(u, cfg))
    if not len(idx):
        return CameraNorth(None, None, None)
    # each phone's vote: its std plus the spread of a hand's yaw about the walking direction
    var = sd[idx] ** 2 + cfg.hand_yaw_std_deg**2
    w = 1.0 / var
    diff = np.abs(wrap_deg(off[idx][:, None] - off[idx][None, :]))
    near = diff <= cfg.consensus_deg
    support = (near * w[None, :]).sum(1)
    best = int(np.argmax(support))
    members = near[best]
    if support[best] <= 0.5 * w.sum():  # the hand-held phones disagree
        return CameraNorth(None, None, None)
    mean, _ = circular_mean_deg(off[idx][members], w[members])
    std = math.sqrt(1.0 / w[members].sum())
    return CameraNorth(float(mean), std, "phones", tuple(ids[j] for j in idx[members]))


def hand_like(up: ArrayLike, config: HeadingConfig | None = None) -> NDArray[np.bool_]:
    """(P,) whether phones with mean phone-frame up vectors `up` (P, 3) are held for reading:
    screen up (up_z > `screen_up_min`), top raised (up_y > `top_up_min`), not rolled
    (|up_x| < `roll_max`); False where unknown."""
    cfg = config or HeadingConfig()
    u = _check_last("up", up, 3)
    with np.errstate(invalid="ignore"):
        return (
            (u[..., 2] > cfg.screen_up_min)
            & (u[..., 1] > cfg.top_up_min)
            & (np.abs(u[..., 0]) < cfg.roll_max)
        )


# -- the bearing as phone channels (trackfuse.channels.BEARING_CHANNELS) ----------------------
def bearing_features(bearing_deg: ArrayLike) -> F64:
    """(...,) track bearings, degrees clockwise from the optical axis -> (..., 2) the
    BEARING_CHANNELS (sin, cos: the x-right and z-forward components of the unit direction);
    NaN stays NaN."""
    b = np.radians(np.asarray(bearing_deg, np.float64))
    return np.stack([np.sin(b), np.cos(b)], axis=-1)


def bearing_from_features(
    phone: ArrayLike | None, channels: Sequence[str] | None = None
) -> F64 | None:
    """The track bearing (degrees, (B, T)) carried by a phone array (B, T, C): its
    BEARING_CHANNELS columns, by name in `channels` or, without names, the two columns after
    PHONE_CHANNELS (C >= 24, trackfuse.channels.BEARING_PHONE_CHANNELS). None when the array
    has no bearing columns; NaN where a frame's bearing is unknown."""
    from trackfuse.channels import BEARING_CHANNELS, N_PHONE

    if phone is None:
        return None
    ph = np.asarray(phone, np.float64)
    if channels is not None:
        names = tuple(channels)
        if not all(c in names for c in BEARING_CHANNELS):
            return None
        js, jc = (names.index(c) for c in BEARING_CHANNELS)
    elif ph.shape[-1] >= N_PHONE + 2:
        js, jc = N_PHONE, N_PHONE + 1
    else:
        return None
    s, c = ph[..., js], ph[..., jc]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(s) & np.isfinite(c) & (np.hypot(s, c) > 1e-6)
    return np.where(ok, np.degrees(np.arctan2(s, c)), np.nan)


# -- the calibration of a whole run --------------------------------------------------------------
@dataclass
class HeadingCalibration:
    """A run's heading calibration: per phone its offset (degrees), std, walking seconds,
    segments and posture, and the camera's north. `direction` turns a phone's heading into
    a ground-plane direction of the camera; `image_direction` (module function) into pixels."""

    phone_ids: list[str]
    offset_deg: F64
    std_deg: F64
    walking_s: F64
    segments: list[list[Segment]]
    up: F64
    north: CameraNorth
    config: HeadingConfig = field(default_factory=HeadingConfig)
    axis: F64 | None = None

    def holding_yaw_deg(self) -> F64:
        """(P,) each phone's holding yaw = offset - north (NaN where the north is unknown)."""
        if self.north.north_deg is None:
            return np.full(len(self.phone_ids), np.nan)
        return wrap_deg(self.offset_deg - self.north.north_deg)

    def direction(self, phone_id: str, quat: ArrayLike) -> tuple[F64, F64]:
        """The track bearing (degrees clockwise from the optical axis on the ground) a phone's
        orientation `quat` (..., 4) says its owner walks in, and its std (degrees; the
        offset's std, plus 10 degrees for the gait's sway of the phone's heading). NaN for
        an unknown phone or one never calibrated."""
        q = _check_last("quat", quat, 4)
        if phone_id not in self.phone_ids or self.axis is None:
            nan = np.full(q.shape[:-1], np.nan)
            return nan, nan
        i = self.phone_ids.index(phone_id)
        beta = phone_bearing_deg(q, self.axis[i])
        tau = wrap_deg(beta - self.offset_deg[i])
        sd = np.full(tau.shape, math.hypot(float(self.std_deg[i]), 10.0))
        return tau, np.where(np.isfinite(tau), sd, np.nan)

    def bearings(self, phone_ids: Sequence[str | None], phone: ArrayLike) -> F64:
        """(B, T) track bearings (degrees, `direction`) for B windows of phone features
        `phone` (B, T, C) (IMU19 first, trackfuse.channels order) carried by `phone_ids`
        (one per window, None: no phone; NaN there): the input of
        `trackfuse.fill.pdr.PhoneBridgeInfiller.fill_with_heading`."""
        from trackfuse.channels import QUAT

        ph = np.asarray(phone, np.float64)
        if ph.ndim != 3 or ph.shape[0] != len(phone_ids) or ph.shape[2] < 19:
            raise ValueError(f"phone must be ({len(phone_ids)}, T, >= 19), got {ph.shape}")
        out = np.full(ph.shape[:2], np.nan)
        for i, pid in enumerate(phone_ids):
            if pid is not None:
                out[i] = self.direction(str(pid), ph[i, :, QUAT])[0]
        return out

    def with_bearing(self, phone_ids: Sequence[str | None], phone: ArrayLike) -> F64:
        """(B, T, 22) phone features in PHONE_CHANNELS order (IMU19 first) -> (B, T, 24)
        BEARING_PHONE_CHANNELS: the same with each window's calibrated bearing (`bearings`)
        appended as BEARING_CHANNELS (NaN for a window without a phone or an uncalibrated one)."""
        ph = np.asarray(phone, np.float64)
        return np.concatenate([ph, bearing_features(self.bearings(phone_ids, ph))], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        """The heading.json document."""
        hold = self.holding_yaw_deg()
        phones = {}
        for i, pid in enumerate(self.phone_ids):
            segs = self.segments[i]
            phones[pid] = {
                "offset_deg": _r(float(self.offset_deg[i])),
                "std_deg": _r(float(self.std_deg[i])),
                "walking_s": _r(float(self.walking_s[i])),
                "holding_yaw_deg": _r(float(hold[i])),
                "hand_held": bool(hand_like(self.up[i], self.config)),
                "segments": [s.to_dict() for s in segs],
                "jumps_s": [_r(s.start_s) for s in segs if s.reason != "start"],
            }
        return {
            "convention": "offset_deg = phone compass bearing - track bearing (clockwise from "
            "the optical axis) = camera north_deg + holding yaw; degrees",
            "camera": self.north.to_dict(),
            "phones": phones,
        }


def _imu_active(lin: F64, frame_rate: float) -> F64:
    """(K, P) std over about 1 s of the acceleration magnitude (NaN where unknown)."""
    from scipy.ndimage import uniform_filter1d

    mag = np.linalg.norm(lin, axis=-1)
    ok = np.isfinite(mag)
    x = np.where(ok, mag, 0.0)
    n = max(3, int(round(frame_rate)))
    cnt = uniform_filter1d(ok.astype(float), n, axis=0, mode="nearest")
    m1 = uniform_filter1d(x, n, axis=0, mode="nearest")
    m2 = uniform_filter1d(x * x, n, axis=0, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = m1 / cnt
        var = m2 / cnt - mean**2
        return np.where(cnt > 0.5, np.sqrt(np.maximum(var, 0.0)), np.nan)


def calibrate_tracks(
    tracks: Sequence[Any],
    times: ArrayLike,
    phone_ids: Sequence[str],
    imu: ArrayLike,
    camera: CameraLike,
    *,
    known_north_deg: float | None = None,
    config: HeadingConfig | None = None,
    observed_only: bool = True,
    history: list[tuple[float, F64, F64, F64]] | None = None,
    camera_xz: ArrayLike | None = None,
) -> HeadingCalibration:
    """Heading calibration of a finished run (the online estimator fed frame by frame).

    Args:
        tracks: `trackfuse.types.Track`s; those with a phone_id are the matched pairs (a phone
            matched to several tracks uses each at its frames).
        times: (K,) frame times, seconds; frame k (1-based) is times[k - 1].
        phone_ids: (P,) phones, the order of `imu`'s second axis.
        imu: (K, P, 19) IMU19 per frame (`trackfuse.io.phones.PhoneSeries.imu`).
        camera: intrinsics with height_m/pitch_deg (or layouts with depth) for ground positions.
        known_north_deg: camera.json's north_deg, if any.
        observed_only: use only the frames where the track was detected.
        history: when a list, (t, offset_deg (P,), std_deg (P,), walking_s (P,)) is appended
            after every update (the online estimate as the run goes on).
        camera_xz: optional (K, 2) position of a moving camera at each frame, metres, in a
            ground-fixed frame with the camera's level axes (x right, z forward; the camera
            translates without turning), e.g. from odometry; added to the track positions so
            the direction of walking is over the ground. Without it the camera must be still:
            a moving camera's own motion is read as the people's (measured:
            docs/heading.md, street preset).
    """
    from trackfuse.channels import GRAV, LIN, MAG, QUAT

    cfg = config or HeadingConfig()
    t = np.asarray(times, np.float64).reshape(-1)
    ids = [str(p) for p in phone_ids]
    x = np.asarray(imu, np.float64)
    k, p = len(t), len(ids)
    if x.shape != (k, p, 19):
        raise ValueError(f"imu must have shape ({k}, {p}, 19), got {x.shape}")
    col = {pid: j for j, pid in enumerate(ids)}
    cam_xz = None
    if camera_xz is not None:
        cam_xz = np.asarray(camera_xz, np.float64)
        if cam_xz.shape != (k, 2) or not np.isfinite(cam_xz).all():
            raise ValueError(f"camera_xz must be finite with shape ({k}, 2), got {cam_xz.shape}")
    tau = np.full((k, p), np.nan)
    spd = np.full((k, p), np.nan)
    for tr in tracks:
        j = col.get(getattr(tr, "phone_id", None) or "")
        if j is None:
            continue
        fr = np.asarray(tr.frames, np.int64)
        keep = (fr >= 1) & (fr <= k)
        if observed_only:
            keep &= np.asarray(tr.states) == 0
        fr, lay = fr[keep], np.asarray(tr.layouts, np.float64)[keep]
        if len(fr) < 2:
            continue
        pos = np.full((1, k, 2), np.nan)
        pos[0, fr - 1] = track_ground(lay, camera)
        if cam_xz is not None:
            pos[0, fr - 1] += cam_xz[fr - 1]
        # only the track's own frames (never across the gap to another track of the phone)
        span = slice(int(fr[0]) - 1, int(fr[-1]))
        b, s = track_bearing_deg(pos[:, span], t[span], cfg.baseline_s)
        seen = np.isfinite(b[0]) & np.isnan(tau[span, j])
        tau[span, j] = np.where(seen, b[0], tau[span, j])
        spd[span, j] = np.where(seen, s[0], spd[span, j])
    fr_rate = 1.0 / float(np.median(np.diff(t))) if k > 1 else 10.0
    act = _imu_active(x[:, :, LIN], fr_rate)
    with np.errstate(invalid="ignore"):
        walking = (spd > cfg.min_speed_mps) & ~(act < cfg.step_std_mps2)
    est = HeadingEstimator(ids, cfg)
    for i in range(k):
        if np.isfinite(tau[i]).any():
            est.update(
                float(t[i]), tau[i], walking[i], x[i, :, QUAT], mag=x[i, :, MAG], grav=x[i, :, GRAV]
            )
            if history is not None:
                history.append((float(t[i]), est.offset_deg, est.std_deg, est.walking_s))
    up = est.posture_up
    off, sd, ws = est.offset_deg, est.std_deg, est.walking_s
    north = camera_north(ids, off, sd, ws, up, known_deg=known_north_deg, config=cfg)
    return HeadingCalibration(ids, off, sd, ws, est.segments(), up, north, cfg, est.axis)


def write_heading_json(
    path: str | Path, calibration: HeadingCalibration | Mapping[str, Any]
) -> Path:
    """Write heading.json atomically (temp file + rename)."""
    from trackfuse.io.atomic import atomic_write_text

    doc = (
        calibration.to_dict() if isinstance(calibration, HeadingCalibration) else dict(calibration)
    )
    return Path(atomic_write_text(Path(path), json.dumps(doc, indent=2) + "\n"))

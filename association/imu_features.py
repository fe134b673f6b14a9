"""Phone motion features from IMU19 samples resampled onto frame times, with no assumption
about how the phone is held (hand, pocket, bag): every feature is either a magnitude or a
projection on the gravity direction, which the phone measures itself.

Inputs are IMU19 rows (trackfuse.channels order) on a time axis: `imu` (..., T, 19), NaN
where missing, with `times` (T,) seconds. Every function is vectorised over the leading
dimensions (phones) and uses trailing windows (frame k looks at frames <= k only), so the
features can be computed online.

Conventions
- Gravity (`grav`) follows Android's TYPE_GRAVITY: the vector points *up* in the phone frame
  (a phone lying face up reads (0, 0, +9.81)). Where `grav` is missing, the low-passed
  accelerometer stands in; where `lin` is missing, acc - grav stands in.
- The orientation quaternion (w, x, y, z) rotates phone-frame vectors into a world frame
  whose z axis points up (Android's rotation vector: east, north, up).
- Yaw is positive counter-clockwise seen from above (right-hand rule about up), matching
  `trackfuse.geometry.ground_motion`'s heading.

Sampling: the step frequency is only observable below the Nyquist rate of the frame rate
(5 Hz at 10 fps); at lower frame rates `step_frequency` aliases and should be weighted low.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.channels import ACC, GRAV, GYR, LIN, N_IMU, QUAT

F64 = NDArray[np.float64]

#: Mean gravity, m/s^2.
G = 9.80665


def _imu(imu: ArrayLike) -> F64:
    a = np.asarray(imu, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != N_IMU:
        raise ValueError(f"imu must have shape (..., T, {N_IMU}), got {a.shape}")
    return a


def rolling_nanmean(x: ArrayLike, window: int) -> F64:
    """Trailing mean over the last `window` samples along the last axis, ignoring NaN.

    Args:
        x: (..., T).
        window: samples (>= 1).
    Returns:
        (..., T): mean of x[..., max(0, k-window+1) : k+1]; NaN where all are NaN.
    """
    if window < 1:
        raise ValueError(f"window must be >= 1 sample, got {window}")
    a = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(a)
    v = np.where(ok, a, 0.0)
    zeros = np.zeros((*a.shape[:-1], 1))
    cs = np.concatenate([zeros, np.cumsum(v, axis=-1)], axis=-1)
    cn = np.concatenate([zeros, np.cumsum(ok, axis=-1)], axis=-1)
    t = a.shape[-1]
    hi = np.arange(1, t + 1)
    lo = np.maximum(hi - window, 0)
    s = cs[..., hi] - cs[..., lo]
    n = cn[..., hi] - cn[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), np.nan)


def up_vector(imu: ArrayLike) -> F64:
    """Unit vector pointing up, in the phone frame: normalised gravity, or the normalised
    accelerometer where gravity is missing. (..., T, 19) -> (..., T, 3), NaN where neither."""
    a = _imu(imu)
    g = a[..., GRAV]
    miss = ~np.isfinite(g).all(axis=-1)
    if miss.any():
        g = np.where(miss[..., None], a[..., ACC], g)
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-6, g / norm, np.nan)


def linear_acceleration(imu: ArrayLike) -> F64:
    """Acceleration without gravity, phone frame, m/s^2: `lin`, or acc - grav where `lin` is
    missing. (..., T, 19) -> (..., T, 3)."""
    a = _imu(imu)
    lin = a[..., LIN]
    miss = ~np.isfinite(lin).all(axis=-1)
    if miss.any():
        lin = np.where(miss[..., None], a[..., ACC] - a[..., GRAV], lin)
    return lin


def gait_energy(imu: ArrayLike, window: int) -> F64:
    """Gait energy: RMS of the linear-acceleration magnitude over a trailing window, m/s^2.

    A walking person's phone reads about 1-4 m/s^2, a standing one about 0.1-0.4, whatever
    the phone's orientation. A longer `window` (frames) is steadier but reacts to starts
    and stops later.

    Args:
        imu: (..., T, 19).
        window: frames (cover at least one step cycle, about 0.6 s).
    Returns:
        (..., T) m/s^2, NaN where the window holds no reading.
    """
    lin = linear_acceleration(imu)
    mag2 = np.sum(lin * lin, axis=-1)
    mag2 = np.where(np.isfinite(lin).all(axis=-1), mag2, np.nan)
    return np.sqrt(rolling_nanmean(mag2, window))


def vertical_acceleration(imu: ArrayLike) -> F64:
    """Linear acceleration projected on up, m/s^2 (the bounce of each step).
    (..., T, 19) -> (..., T)."""
    return np.sum(linear_acceleration(imu) * up_vector(imu), axis=-1)


def step_frequency(imu: ArrayLike, times: ArrayLike, window: int) -> F64:
    """Step frequency (Hz) from the zero crossings of the mean-removed vertical acceleration
    over a trailing window: f = crossings / (2 * duration).

    Standing still gives noise crossings: judge it together with `gait_energy`. A longer
    window resolves the frequency better and reacts later.

    Args:
        imu: (..., T, 19).
        times: (T,) seconds, increasing.
        window: frames (>= 3).
    Returns:
        (..., T) Hz, NaN where fewer than 3 readings are in the window.
    """
    if window < 3:
        raise ValueError(f"step_frequency needs a window of at least 3 frames, got {window}")
    t = np.asarray(times, dtype=np.float64)
    av = vertical_acceleration(imu)
    if t.shape != av.shape[-1:]:
        raise ValueError(f"times must have shape ({av.shape[-1]},), got {t.shape}")
    centred = av - rolling_nanmean(av, window)
    s = np.sign(centred)
    prev = np.concatenate([np.full((*s.shape[:-1], 1), np.nan), s[..., :-1]], axis=-1)
    cross = np.where(np.isfinite(s) & np.isfinite(prev), (s * prev < 0).astype(float), np.nan)
    rate = rolling_nanmean(cross, window - 1)  # crossings per frame interval
    n_ok = rolling_nanmean(np.isfinite(av).astype(float), window) * np.minimum(
        np.arange(1, len(t) + 1), window
    )  # readings in the window
    dt = np.median(np.diff(t)) if len(t) > 1 else np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        f = rate / (2.0 * dt)
    return np.where(n_ok >= 3, f, np.nan)


def yaw_rate(imu: ArrayLike) -> F64:
    """Turn rate about the vertical, rad/s: the gyroscope projected on up (positive
    counter-clockwise seen from above). (..., T, 19) -> (..., T), NaN where missing."""
    a = _imu(imu)
    return np.sum(a[..., GYR] * up_vector(a), axis=-1)


def _unit_quat(q: F64) -> F64:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-6, q / n, np.nan)


def wrap_angle(a: ArrayLike) -> F64:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def heading_change(imu: ArrayLike, lag: int) -> F64:
    """Heading change over the last `lag` frames from the orientation quaternion, radians:
    the twist about world up of q_k * conj(q_{k-lag}) (swing-twist decomposition), so a
    phone tilting in the hand does not count as a turn.

    Args:
        imu: (..., T, 19).
        lag: frames (>= 1).
    Returns:
        (..., T) radians in [-pi, pi), NaN for k < lag or where a quaternion is missing.
    """
    if lag < 1:
        raise ValueError(f"lag must be >= 1 frame, got {lag}")
    q = _unit_quat(_imu(imu)[..., QUAT])
    t = q.shape[-2]
    out = np.full(q.shape[:-1], np.nan)
    if t <= lag:
        return out
    q1 = q[..., lag:, :]
    q0 = q[..., :-lag, :] * np.array([1.0, -1.0, -1.0, -1.0])  # conjugate
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w0, x0, y0, z0 = np.moveaxis(q0, -1, 0)
    # q_rel = q1 * q0^-1 (Hamilton product); only w and z are needed for the twist about z.
    w = w1 * w0 - x1 * x0 - y1 * y0 - z1 * z0
    z = w1 * z0 + x1 * y0 - y1 * x0 + z1 * w0
    out[..., lag:] = wrap_angle(2.0 * np.arctan2(z, w))
    return out


def integrated_yaw(imu: ArrayLike, times: ArrayLike, lag: int) -> F64:
    """Heading change over the last `lag` frames from the gyroscope (`yaw_rate` integrated
    with the trapezoid rule), radians; the fallback where quaternions are missing.
    (..., T, 19) -> (..., T), NaN for k < lag or where a rate is missing."""
    if lag < 1:
        raise ValueError(f"lag must be >= 1 frame, got {lag}")
    t = np.asarray(times, dtype=np.float64)
    r = yaw_rate(imu)
    seg = 0.5 * (r[..., 1:] + r[..., :-1]) * np.diff(t)  # (..., T-1)
    bad = ~np.isfinite(seg)
    zeros = np.zeros((*seg.shape[:-1], 1))
    cs = np.concatenate([zeros, np.cumsum(np.where(bad, 0.0, seg), axis=-1)], axis=-1)
    cb = np.concatenate([zeros, np.cumsum(bad, axis=-1)], axis=-1)
    out = np.full(r.shape, np.nan)
    if r.shape[-1] > lag:
        total = cs[..., lag:] - cs[..., :-lag]
        n_bad = cb[..., lag:] - cb[..., :-lag]
        out[..., lag:] = np.where(n_bad == 0, total, np.nan)
    return out


def phone_heading_change(imu: ArrayLike, times: ArrayLike, lag: int) -> F64:
    """`heading_change` from the quaternion where it is known, else `integrated_yaw`.
    (..., T, 19) -> (..., T) radians."""
    hq = heading_change(imu, lag)
    miss = ~np.isfinite(hq)
    if miss.any():
        hq = np.where(miss, wrap_angle(integrated_yaw(imu, times, lag)), hq)
    return hq

"""Batched constant-velocity Kalman filter over boxes, stateless (ByteTrack / deep_sort style).

State per track (8,): ``[cx, cy, w, h, vcx, vcy, vw, vh]`` in pixels and pixels per second.
Measurement (4,): ``[cx, cy, w, h]`` pixels. Every function takes and returns arrays for N
tracks at once (mean (N, 8), covariance (N, 8, 8)); nothing is modified in place.

Time is in seconds and may be irregular: the transition uses each track's ``dt`` and the
process noise grows linearly with ``dt`` (a continuous white-noise model), so a track that is
predicted over one second accumulates the same uncertainty at 7 fps as at 30 fps.

Two forms of the same filter:
- full: covariance (N, 8, 8), general matrix algebra (`initiate`, `predict`, `update`,
  `project`, `mahalanobis_sq`), also used by the batched smoother (`filter_sequences`,
  `rts_smooth`) behind the KalmanInfiller;
- factored: covariance (N, 3, 4), exact for this model (see the section below); the tracker's
  per-frame path (`initiate_factored`, `predict_factored`, `update_factored`).

Noise levels are fractions of the box size (``[w, h, w, h]`` of the current state), as in
deep_sort: a big, near box moves more pixels than a small, far one.

filterpy is the reference (DESIGN.md): `ReferenceFilter` runs the same model through
`filterpy.kalman.KalmanFilter` one track at a time, and tests hold both forms equal to it
(and the smoother to `filterpy.kalman.rts_smoother`) to 1e-9.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

DIM_X = 8  # [cx, cy, w, h, vcx, vcy, vw, vh]
DIM_Z = 4  # [cx, cy, w, h]
#: (4, 8) measurement matrix: the filter observes the box, not its velocity.
H = np.hstack([np.eye(DIM_Z), np.zeros((DIM_Z, DIM_Z))])
MIN_SIZE_PX = 1.0  # noise scales use max(size, this) so zero-size boxes keep a positive noise


@dataclass(frozen=True, kw_only=True)
class KalmanNoise:
    """Noise levels, each a fraction of the box size ``[w, h, w, h]``.

    Attributes:
        meas_pos: std of a measured centre / size (fraction of the size). Raising it trusts
            detections less: smoother boxes, slower reaction to real motion.
        proc_pos: std of the position random walk per sqrt(second). Raising it lets boxes
            jump; lowering it makes the filter lean on its velocity.
        proc_vel: std of the velocity random walk per sqrt(second) (fraction of the size per
            second). Raising it follows turns and stops faster, but lost tracks' predictions
            spread (and drift) faster.
        init_pos: std of a new track's position (fraction of the size).
        init_vel: std of a new track's unknown velocity (fraction of the size per second).
    """

    meas_pos: float = field(default=0.05, metadata={"min": 1e-6, "max": 10.0})
    proc_pos: float = field(default=0.15, metadata={"min": 0.0, "max": 10.0})
    proc_vel: float = field(default=0.3, metadata={"min": 0.0, "max": 100.0})
    init_pos: float = field(default=0.1, metadata={"min": 1e-6, "max": 10.0})
    init_vel: float = field(default=1.0, metadata={"min": 1e-6, "max": 100.0})

    def __post_init__(self) -> None:
        for name, spec in self.__dataclass_fields__.items():
            value = getattr(self, name)
            if not np.isfinite(value) or not spec.metadata["min"] <= value <= spec.metadata["max"]:
                raise ValueError(
                    f"KalmanNoise.{name}={value} outside [{spec.metadata['min']}, "
                    f"{spec.metadata['max']}]"
                )


def _size_scale(boxes: F64) -> F64:
    """(N, 4) [w, h, w, h] of boxes (N, >=4) [cx, cy, w, h, ...], at least MIN_SIZE_PX."""
    wh = np.maximum(np.abs(boxes[:, 2:4]), MIN_SIZE_PX)
    return np.concatenate([wh, wh], axis=1)


def _as_dt(dt: ArrayLike, n: int) -> F64:
    d = np.broadcast_to(np.asarray(dt, dtype=np.float64), (n,))
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError(f"dt must be finite seconds >= 0, got {np.asarray(dt)}")
    return d


def transition_matrix(dt: ArrayLike) -> F64:
    """(N, 8, 8) constant-velocity transitions for dt (N,) seconds: x' = x + dt v."""
    d = np.atleast_1d(np.asarray(dt, dtype=np.float64))
    f = np.broadcast_to(np.eye(DIM_X), (len(d), DIM_X, DIM_X)).copy()
    idx = np.arange(DIM_Z)
    f[:, idx, idx + DIM_Z] = d[:, None]
    return f


def process_noise(mean: ArrayLike, dt: ArrayLike, noise: KalmanNoise) -> F64:
    """(N, 8, 8) diagonal process noise Q for states (N, 8) over dt (N,) seconds.

    Q = diag((proc_pos s)^2, (proc_vel s)^2) * dt with s = [w, h, w, h] of the state before
    the prediction; variance grows linearly with elapsed time.
    """
    m = np.asarray(mean, dtype=np.float64).reshape(-1, DIM_X)
    d = _as_dt(dt, len(m))
    s = _size_scale(m)
    var = np.concatenate([(noise.proc_pos * s) ** 2, (noise.proc_vel * s) ** 2], axis=1)
    q = np.zeros((len(m), DIM_X, DIM_X))
    idx = np.arange(DIM_X)
    q[:, idx, idx] = var * d[:, None]
    return q


def measurement_noise(boxes: ArrayLike, noise: KalmanNoise) -> F64:
    """(N, 4, 4) diagonal measurement noise R for measured boxes (N, 4) [cx, cy, w, h]."""
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    r = np.zeros((len(z), DIM_Z, DIM_Z))
    idx = np.arange(DIM_Z)
    r[:, idx, idx] = (noise.meas_pos * _size_scale(z)) ** 2
    return r


def initiate(boxes: ArrayLike, noise: KalmanNoise) -> tuple[F64, F64]:
    """New tracks from measured boxes (N, 4) [cx, cy, w, h] pixels.

    Returns mean (N, 8) with zero velocity and diagonal covariance (N, 8, 8).
    """
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    n = len(z)
    mean = np.concatenate([z, np.zeros((n, DIM_Z))], axis=1)
    s = _size_scale(z)
    var = np.concatenate([(noise.init_pos * s) ** 2, (noise.init_vel * s) ** 2], axis=1)
    cov = np.zeros((n, DIM_X, DIM_X))
    idx = np.arange(DIM_X)
    cov[:, idx, idx] = var
    return mean, cov


def predict(mean: F64, cov: F64, dt: ArrayLike, noise: KalmanNoise) -> tuple[F64, F64]:
    """Predict N tracks forward by dt (N,) or scalar seconds.

    Args:
        mean: (N, 8) states. cov: (N, 8, 8) covariances.
    Returns:
        mean (N, 8) = F x, cov (N, 8, 8) = F P F' + Q (Q from the state before the step).
    """
    n = len(mean)
    if np.ndim(dt) == 0:
        d = float(dt)
        if not np.isfinite(d) or d < 0:
            raise ValueError(f"dt must be finite seconds >= 0, got {dt}")
        d_row, d_mat = d, d
    else:
        d_arr = _as_dt(dt, n)
        d_row, d_mat = d_arr[:, None], d_arr[:, None, None]
    s = np.abs(mean[:, 2:4])
    np.maximum(s, MIN_SIZE_PX, out=s)
    s2 = np.concatenate([s, s], axis=1) ** 2  # (N, 4) [w, h, w, h]^2
    q = np.concatenate([noise.proc_pos**2 * s2, noise.proc_vel**2 * s2], axis=1) * d_row
    new_mean = mean.copy()
    new_mean[:, :DIM_Z] += d_row * mean[:, DIM_Z:]  # x = F x
    # P = F P F' + Q with F = [[I, dt I], [0, I]]: add dt x the velocity rows, then columns.
    fp = cov.copy()
    fp[:, :DIM_Z] += d_mat * cov[:, DIM_Z:]  # F P
    new_cov = fp.copy()
    new_cov[:, :, :DIM_Z] += d_mat * fp[:, :, DIM_Z:]  # (F P) F'
    new_cov.reshape(n, DIM_X * DIM_X)[:, :: DIM_X + 1] += q  # + Q (diagonal)
    return new_mean, new_cov


def project(mean: F64, cov: F64, noise: KalmanNoise | None = None) -> tuple[F64, F64]:
    """Measurement-space view: box (N, 4) = H x and its covariance (N, 4, 4) = H P H' (+ R)."""
    z = mean[:, :DIM_Z].copy()
    s = cov[:, :DIM_Z, :DIM_Z].copy()
    if noise is not None:
        s = s + measurement_noise(z, noise)
    return z, s


def update(mean: F64, cov: F64, boxes: ArrayLike, noise: KalmanNoise) -> tuple[F64, F64]:
    """Correct N tracks with their measured boxes (N, 4) [cx, cy, w, h].

    R is taken from the measured box size. Returns mean (N, 8), cov (N, 8, 8).
    """
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    n = len(z)
    if n != len(mean):
        raise ValueError(f"update: {len(mean)} tracks but {n} boxes")
    if n == 0:
        return mean.copy(), cov.copy()
    y = z - mean[:, :DIM_Z]  # y = z - H x
    r = np.abs(z[:, 2:4])
    np.maximum(r, MIN_SIZE_PX, out=r)
    r = (noise.meas_pos * np.concatenate([r, r], axis=1)) ** 2  # diag(R), (N, 4)
    s = cov[:, :DIM_Z, :DIM_Z].copy()
    s.reshape(n, DIM_Z * DIM_Z)[:, :: DIM_Z + 1] += r  # S = H P H' + R
    pht = cov[:, :, :DIM_Z]  # P H'   (N, 8, 4)
    gain = pht @ np.linalg.inv(s)  # K = P H' S^-1   (N, 8, 4)
    new_mean = mean + (gain @ y[:, :, None])[:, :, 0]  # x = x + K y
    # P = P - K S K' (equal to filterpy's Joseph form for the optimal gain; kept symmetric).
    new_cov = cov - gain @ np.swapaxes(pht, 1, 2)
    new_cov = 0.5 * (new_cov + np.swapaxes(new_cov, 1, 2))
    return new_mean, new_cov


def mahalanobis_sq(mean: F64, cov: F64, boxes: ArrayLike, noise: KalmanNoise) -> F64:
    """(N, M) squared Mahalanobis distances of boxes (M, 4) [cx, cy, w, h] to N tracks.

    Chi-square with 4 degrees of freedom: 9.4877 is the 95 % gate (deep_sort's table).
    """
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    if len(mean) == 0 or len(z) == 0:
        return np.zeros((len(mean), len(z)))
    proj, s = project(mean, cov, noise)
    chol = np.linalg.cholesky(s)  # (N, 4, 4)
    d = z[None, :, :] - proj[:, None, :]  # (N, M, 4)
    sol = np.linalg.solve(chol, np.swapaxes(d, 1, 2))  # (N, 4, M)
    return (sol**2).sum(axis=1)


# -- the factored form (the tracker's hot path) ---------------------------------------------
#
# F, Q, R and the initial P are all block-diagonal over the four (position, velocity) pairs
# (cx, vcx), (cy, vcy), (w, vw), (h, vh), so P stays block-diagonal: each coordinate is an
# independent 2-state filter. The factored covariance stores exactly those blocks as
# (N, 3, 4) = [var_pos, cov_pos_vel, var_vel] per coordinate — no approximation, and about
# ten (N, 4) array operations per step instead of batched 8x8 matrix products and inverses.
# `full_covariance` expands it to (N, 8, 8); tests hold both forms equal to filterpy.


def initiate_factored(boxes: ArrayLike, noise: KalmanNoise) -> tuple[F64, F64]:
    """New tracks from boxes (N, 4) [cx, cy, w, h]: mean (N, 8), factored cov (N, 3, 4)."""
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    n = len(z)
    mean = np.concatenate([z, np.zeros((n, DIM_Z))], axis=1)
    s2 = _size_scale(z) ** 2
    cov = np.zeros((n, 3, DIM_Z))
    cov[:, 0] = noise.init_pos**2 * s2
    cov[:, 2] = noise.init_vel**2 * s2
    return mean, cov


_SIZE4 = np.array([2, 3, 2, 3])  # [w, h, w, h] columns of a state or box
_TWICE = np.array([0, 1, 2, 3, 0, 1, 2, 3])  # a (N, 4) array repeated to (N, 8)
_GAIN12 = np.r_[0:4, 0:4, 4:8]  # columns of [k_pos | k_vel] that multiply ...
_COV12 = np.r_[0:4, 4:8, 4:8]  # ... [pxx | pxv | pxv] in the (N, 12) covariance
_VEL = np.zeros((DIM_X, DIM_X))
_VEL[np.arange(DIM_Z) + DIM_Z, np.arange(DIM_Z)] = 1.0  # x' = x @ (I + dt _VEL): pos += dt vel


@functools.lru_cache(maxsize=64)
def _factored_step(dt: float, proc_pos: float, proc_vel: float) -> tuple[F64, F64, F64]:
    """(F (8, 8) acting on row states, A (3, 3), q (1, 3, 1)) for one dt: regular frame
    rates reuse them every frame."""
    f = np.eye(DIM_X) + dt * _VEL
    a = np.array([[1.0, 2.0 * dt, dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    q = np.array([proc_pos**2 * dt, 0.0, proc_vel**2 * dt]).reshape(1, 3, 1)
    for arr in (f, a, q):
        arr.flags.writeable = False
    return f, a, q


def predict_factored(mean: F64, cov: F64, dt: float, noise: KalmanNoise) -> tuple[F64, F64]:
    """`predict` for factored covariances (N, 3, 4), one dt (seconds) for all tracks.

    Per coordinate, [pxx, pxv, pvv]' = A [pxx, pxv, pvv] + [qp, 0, qv] s^2 with
    A = [[1, 2 dt, dt^2], [0, 1, dt], [0, 0, 1]]: the blocks of F P F' + Q.
    """
    d = float(dt)
    if not d >= 0 or d == np.inf:  # also rejects NaN
        raise ValueError(f"dt must be finite seconds >= 0, got {dt}")
    return predict_factored_unchecked(mean, cov, d, noise)


def predict_factored_unchecked(
    mean: F64, cov: F64, dt: float, noise: KalmanNoise
) -> tuple[F64, F64]:
    """`predict_factored` without the dt check, for a caller that has checked dt (a finite
    float >= 0) itself: the tracker's per-frame step, where each skipped check is a
    measurable share of the ~50 us a frame costs at a few boxes. Same arithmetic."""
    f, a, q = _factored_step(dt, noise.proc_pos, noise.proc_vel)
    s2 = mean.take(_SIZE4, axis=1)  # (N, 4) [w, h, w, h] before the step
    s2 *= s2
    np.maximum(s2, MIN_SIZE_PX**2, out=s2)
    new_mean = mean @ f  # x = F x
    new_cov = a @ cov  # F P F'
    new_cov += q * s2[:, None, :]  # + Q
    return new_mean, new_cov


def update_factored(mean: F64, cov: F64, boxes: ArrayLike, noise: KalmanNoise) -> tuple[F64, F64]:
    """`update` for factored covariances (N, 3, 4) with measured boxes (N, 4).

    Works on the covariance viewed as (N, 12) = [pxx | pxv | pvv] (2-D operations are
    cheaper than 3-D broadcasts for the few tracks of a frame).
    """
    z = np.asarray(boxes, dtype=np.float64).reshape(-1, DIM_Z)
    if len(z) != len(mean):
        raise ValueError(f"update: {len(mean)} tracks but {len(z)} boxes")
    return update_factored_unchecked(mean, cov, z, noise)


def update_factored_unchecked(mean: F64, cov: F64, z: F64, noise: KalmanNoise) -> tuple[F64, F64]:
    """`update_factored` for a caller that passes z as a float64 (N, 4) array (it may be a
    column slice) aligned with mean (N, 8): no conversion or check. Same arithmetic."""
    n = len(z)
    c = cov.reshape(n, 3 * DIM_Z)
    s_inv = z.take(_SIZE4, axis=1)
    s_inv *= s_inv
    np.maximum(s_inv, MIN_SIZE_PX**2, out=s_inv)
    s_inv *= noise.meas_pos**2  # diag(R)
    s_inv += c[:, :DIM_Z]  # S = H P H' + R (diagonal)
    np.reciprocal(s_inv, out=s_inv)
    gain = c[:, : 2 * DIM_Z] * s_inv.take(_TWICE, axis=1)  # K = P H' S^-1: [k_pos | k_vel]
    y = z - mean[:, :DIM_Z]  # y = z - H x
    new_mean = mean + gain * y.take(_TWICE, axis=1)  # x = x + K y
    # P = P - K H P: [pxx - kx pxx | pxv - kx pxv | pvv - kv pxv].
    new_cov = c - gain.take(_GAIN12, axis=1) * c.take(_COV12, axis=1)
    return new_mean, new_cov.reshape(n, 3, DIM_Z)


def full_covariance(cov: F64) -> F64:
    """Factored covariances (N, 3, 4) -> full (N, 8, 8) in the state order."""
    n = len(cov)
    full = np.zeros((n, DIM_X, DIM_X))
    i = np.arange(DIM_Z)
    full[:, i, i] = cov[:, 0]
    full[:, i, i + DIM_Z] = cov[:, 1]
    full[:, i + DIM_Z, i] = cov[:, 1]
    full[:, i + DIM_Z, i + DIM_Z] = cov[:, 2]
    return full


def position_std(cov: F64) -> F64:
    """(N, 4) standard deviation of [cx, cy, w, h] from factored covariances (N, 3, 4)."""
    return np.sqrt(cov[:, 0])


# -- smoothing -------------------------------------------------------------------------------


def filter_sequences(
    boxes: ArrayLike, observed: ArrayLike, times: ArrayLike, noise: KalmanNoise
) -> tuple[F64, F64, F64, F64]:
    """Forward-filter B box sequences of T frames at once (hidden frames are predicted only).

    Args:
        boxes: (B, T, 4) [cx, cy, w, h]; ignored where `observed` is False (may be NaN).
        observed: (B, T) bool. Each sequence is initiated at its first observed frame;
            frames before it keep NaN means.
        times: (B, T) seconds, non-decreasing along T.
        noise: the model's noise levels.

    Returns:
        means (B, T, 8), covs (B, T, 8, 8) after each frame's update, and the transitions
        Fs (B, T, 8, 8) and process noises Qs (B, T, 8, 8) that led into each frame (identity
        and zero at frame 0 / before initiation), as `rts_smoother` wants them.
    """
    z = np.asarray(boxes, dtype=np.float64)
    obs = np.asarray(observed, dtype=bool)
    tt = np.asarray(times, dtype=np.float64)
    b, t = obs.shape
    if z.shape != (b, t, DIM_Z) or tt.shape != (b, t):
        raise ValueError(f"boxes (B, T, 4), observed and times (B, T): got {z.shape}, {tt.shape}")
    means = np.full((b, t, DIM_X), np.nan)
    covs = np.full((b, t, DIM_X, DIM_X), np.nan)
    fs = np.broadcast_to(np.eye(DIM_X), (b, t, DIM_X, DIM_X)).copy()
    qs = np.zeros((b, t, DIM_X, DIM_X))
    started = np.zeros(b, dtype=bool)
    mean = np.zeros((b, DIM_X))
    cov = np.broadcast_to(np.eye(DIM_X), (b, DIM_X, DIM_X)).copy()
    for k in range(t):
        run = started.copy()
        if k > 0 and run.any():
            dt = tt[run, k] - tt[run, k - 1]
            fs[run, k] = transition_matrix(dt)
            qs[run, k] = process_noise(mean[run], dt, noise)
            mean[run], cov[run] = predict(mean[run], cov[run], dt, noise)
        upd = run & obs[:, k]
        if upd.any():
            mean[upd], cov[upd] = update(mean[upd], cov[upd], z[upd, k], noise)
        new = ~started & obs[:, k]
        if new.any():
            mean[new], cov[new] = initiate(z[new, k], noise)
            started |= new
        means[started, k] = mean[started]
        covs[started, k] = cov[started]
    return means, covs, fs, qs


def rts_smooth(means: F64, covs: F64, fs: F64, qs: F64) -> tuple[F64, F64]:
    """Rauch-Tung-Striebel smoother over B sequences at once (filterpy's `rts_smoother`).

    Args:
        means (B, T, 8), covs (B, T, 8, 8): the filter's outputs (NaN before initiation).
        fs, qs (B, T, 8, 8): transition and process noise leading into each frame.

    Returns:
        smoothed means (B, T, 8) and covariances (B, T, 8, 8); NaN frames stay NaN.
    """
    x = means.copy()
    p = covs.copy()
    t = x.shape[1]
    for k in range(t - 2, -1, -1):
        ok = np.isfinite(x[:, k, 0])
        if not ok.any():
            continue
        f = fs[ok, k + 1]
        pk = p[ok, k]
        pp = f @ pk @ np.swapaxes(f, 1, 2) + qs[ok, k + 1]  # Pp = F P F' + Q
        # K = P F' Pp^-1, solved as Pp K' = F P.
        gain = np.linalg.solve(pp, f @ pk).swapaxes(1, 2)
        innov = x[ok, k + 1] - np.einsum("nij,nj->ni", f, x[ok, k])
        x[ok, k] = x[ok, k] + np.einsum("nij,nj->ni", gain, innov)  # x = x + K (x' - F x)
        p[ok, k] = pk + gain @ (p[ok, k + 1] - pp) @ np.swapaxes(gain, 1, 2)  # P += K(P'-Pp)K'
    return x, p


# -- the filterpy reference --------------------------------------------------------------------


class ReferenceFilter:
    """One track through `filterpy.kalman.KalmanFilter`, with the model above (for tests).

    Slow (one Python object per track); the tracker uses the batched functions.
    """

    def __init__(self, box: ArrayLike, noise: KalmanNoise) -> None:
        from filterpy.kalman import KalmanFilter

        self.noise = noise
        self.kf = KalmanFilter(dim_x=DIM_X, dim_z=DIM_Z)
        mean, cov = initiate(np.asarray(box, dtype=np.float64)[None], noise)
        self.kf.x = mean[0][:, None].copy()
        self.kf.P = cov[0].copy()
        self.kf.H = H.copy()

    @property
    def mean(self) -> F64:
        return self.kf.x[:, 0].copy()

    @property
    def cov(self) -> F64:
        return np.asarray(self.kf.P, dtype=np.float64).copy()

    def predict(self, dt: float) -> None:
        f = transition_matrix([dt])[0]
        q = process_noise(self.kf.x[:, 0][None], [dt], self.noise)[0]
        self.kf.predict(F=f, Q=q)

    def update(self, box: ArrayLike) -> None:
        z = np.asarray(box, dtype=np.float64).reshape(DIM_Z, 1)  # a column: filterpy 2.0.0
        r = measurement_noise(z[:, 0][None], self.noise)[0]
        self.kf.update(z, R=r, H=H)

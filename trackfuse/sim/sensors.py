"""Phone sensor models: IMU19 at 50 Hz, Wi-Fi FTM ranging at about 3 Hz, RSSI.

Everything is a function of a ground-plane trajectory (times (T,) s, positions (T, 2) m) and a
receiver position, so the same models synthesise phones for simulated people and for real
pedestrian trajectories (e.g. MOT17 ground truth lifted to the ground plane):

    sig = synthesize_phone(times, positions_xy, receiver_xy, rng, SensorConfig())
    sig.imu_t, sig.imu, sig.wifi_t, sig.ftm_range, sig.ftm_std, sig.rssi

World frame: x east, y north, z up (ENU, as Android's rotation vector). Phone (device) frame:
Android's: x to the right of the screen, y to its top, z out of the screen.

IMU model
- The trajectory is resampled to the IMU rate and smoothed (Gaussian, `smooth_s`); speed and
  heading come from its velocity. Below `walk_speed_mps` the person stands: no gait, heading
  held.
- Gait: while walking, body-frame accelerations oscillate at the step frequency (per phone
  1.8-2.0 Hz, rising slightly with speed): vertical `gait_vertical_mps2`, forward
  `gait_forward_mps2`, and lateral sway at half the step frequency; amplitudes scale with
  speed. Nothing oscillates while paused.
- Orientation: R_world<-phone(t) = Rz(heading) . R_sway(t) . R_hold, where R_hold is a
  per-phone holding pose (in the hand with a random tilt, in a trouser pocket, or random in a
  bag) and R_sway a small rocking at the gait frequency. Turns therefore appear as gyroscope
  rate about the phone's axes (the body yaw rate rotated into the phone frame).
- Sensors in the phone frame: gravity = R^T [0, 0, 9.81]; linear acceleration = R^T
  (trajectory acceleration + gait); accelerometer = gravity + linear + bias + noise;
  gyroscope = body angular rate from consecutive orientations + bias + noise; magnetometer =
  R^T earth_field + hard-iron bias + noise; quaternion (w, x, y, z) = the orientation with a
  slowly wandering heading error (as a phone's fusion filter has), sign-continuous in time.
  Both are relative to the phones' north, which is the world's +y turned by
  `north_offset_deg` (counter-clockwise seen from above; default 0: the world's north).

Wi-Fi model (receiver at the camera, measurements at `ftm_rate_hz` with timing jitter)
- The FTM error model is `ftm_model` (`FTM_MODEL_NAMES`), default "correlated":
  - "calibrated-iid", "correlated", "uncalibrated-correlated", "uncalibrated-harsh": the
    models of `trackfuse.sim.ftm_error` (`FTM_MODELS`), fitted to real Android RTT readings
    and shared with the real-trajectory corpus: a slowly varying multipath bias (0.5 m, 1.4 s
    correlation time) plus white noise (0.25 m), NLOS episodes lasting seconds (starting 10x
    more often while an occluder blocks the line of sight), about 1 % outliers, dropouts and
    outages, a reported std that is not the real spread (2.5x the white noise), and for the
    uncalibrated models a constant per-phone offset (1.5-2.5 m, or 1-3.5 m). `ftm_error` (an
    `FtmErrorConfig`) replaces the named model's parameters. The legacy model's random draws
    are still made, so one seed gives the same IMU, RSSI and clock under every model: only
    the FTM readings (and which of them are dropped) differ.
  - "legacy" (the simulator's model before issue 14, byte-identical output for a seed):
    FTM range = true 3-D range (receiver height vs phone height) + N(0, ftm_sigma_m) + a
    positive non-line-of-sight bias (exponential, mean `ftm_nlos_bias_m`) with probability
    `ftm_nlos_prob`, or `ftm_nlos_prob_blocked` while an occluder blocks the line of sight,
    independently per reading. Readings drop out independently (`ftm_dropout_prob`) and in
    outages (`ftm_outage_prob` per reading, mean `ftm_outage_s`); ftm_std is ftm_sigma_m
    times the spread of a burst of `ftm_burst_size` one-shot measurements (chi
    distribution), inflated 1.5-3x for NLOS. These fields (`LEGACY_FTM_FIELDS`) apply to
    "legacy" only; setting one under another model is refused.
  A dropped reading is an absent row.
- RSSI = rssi_at_1m_dbm - 10 n log10(d / 1 m) + shadowing (Gaussian, `rssi_shadowing_db`,
  correlated in time over `rssi_shadow_corr_s`) - `rssi_nlos_loss_db` when the line of sight
  is blocked; integer dBm, as phones report it.

Clock: each phone's clock is off by e ~ U(-clock_offset_max_s, +clock_offset_max_s); its
timestamps are written as true time + e + jitter. `PhoneSignals.clock_offset_s` = -e is the
correction in trackfuse.io.phones' convention (camera time = file t + clock_offset).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from trackfuse.channels import N_IMU
from trackfuse.config import Config, bounded
from trackfuse.sim.ftm_error import FTM_MODELS, FtmErrorConfig, ftm_error

F64 = NDArray[np.float64]
GRAVITY_MPS2 = 9.81
HOLDINGS: tuple[str, ...] = ("hand", "pocket", "bag")
#: The simulator's FTM error models: "legacy" (the iid model of this module) and the fitted
#: models of trackfuse.sim.ftm_error.
FTM_MODEL_NAMES: tuple[str, ...] = ("legacy", *FTM_MODELS)
DEFAULT_FTM_MODEL = "correlated"
#: SensorConfig fields that parameterise the "legacy" FTM model only.
LEGACY_FTM_FIELDS: tuple[str, ...] = (
    "ftm_sigma_m",
    "ftm_burst_size",
    "ftm_nlos_prob",
    "ftm_nlos_prob_blocked",
    "ftm_nlos_bias_m",
    "ftm_dropout_prob",
    "ftm_outage_prob",
    "ftm_outage_s",
)


@dataclass(frozen=True, kw_only=True)
class SensorConfig(Config):
    """Phone sensor model parameters (units in the names; bounds checked on construction)."""

    imu_rate_hz: float = bounded(50.0, 5.0, 500.0)
    smooth_s: float = bounded(0.2, 0.0, 5.0)
    walk_speed_mps: float = bounded(0.25, 0.0, 2.0)
    step_freq_hz: tuple[float, float] = (1.8, 2.0)
    gait_vertical_mps2: float = bounded(2.0, 0.0, 20.0)
    gait_forward_mps2: float = bounded(1.0, 0.0, 20.0)
    gait_lateral_mps2: float = bounded(0.5, 0.0, 20.0)
    sway_deg: float = bounded(3.0, 0.0, 45.0)
    holding_probs: tuple[float, float, float] = (0.5, 0.3, 0.2)  # hand, pocket, bag
    acc_noise_mps2: float = bounded(0.06, 0.0, 5.0)
    acc_bias_mps2: float = bounded(0.05, 0.0, 5.0)
    gyr_noise_rps: float = bounded(0.008, 0.0, 1.0)
    gyr_bias_rps: float = bounded(0.005, 0.0, 1.0)
    mag_noise_ut: float = bounded(0.4, 0.0, 50.0)
    mag_bias_ut: float = bounded(4.0, 0.0, 100.0)
    grav_noise_mps2: float = bounded(0.02, 0.0, 5.0)
    heading_error_deg: float = bounded(3.0, 0.0, 90.0)
    earth_field_ut: tuple[float, float, float] = (0.0, 22.0, -40.0)
    # the phones' (magnetic) north: world +y turned by this angle about up; magnetometer and
    # orientation quaternion are relative to it, every other channel is unchanged
    north_offset_deg: float = bounded(0.0, -360.0, 360.0)
    phone_height_m: float = bounded(1.1, 0.0, 3.0)
    receiver_height_m: float = bounded(1.5, 0.0, 50.0)
    ftm_rate_hz: float = bounded(3.0, 0.1, 100.0)
    # the FTM error model (FTM_MODEL_NAMES); ftm_error: custom parameters for a fitted model
    ftm_model: str = DEFAULT_FTM_MODEL
    ftm_error: FtmErrorConfig | None = None
    ftm_sigma_m: float = bounded(1.0, 0.0, 20.0)
    ftm_burst_size: int = bounded(8, 2, 64, integer=True)
    ftm_nlos_prob: float = bounded(0.05, 0.0, 1.0)
    ftm_nlos_prob_blocked: float = bounded(0.5, 0.0, 1.0)
    ftm_nlos_bias_m: float = bounded(2.5, 0.0, 50.0)
    ftm_dropout_prob: float = bounded(0.05, 0.0, 1.0)
    ftm_outage_prob: float = bounded(0.01, 0.0, 1.0)
    ftm_outage_s: float = bounded(2.0, 0.0, 600.0)
    rssi_at_1m_dbm: float = bounded(-40.0, -120.0, 0.0)
    rssi_path_loss_exp: float = bounded(2.5, 1.0, 6.0)
    rssi_shadowing_db: float = bounded(4.0, 0.0, 30.0)
    rssi_shadow_corr_s: float = bounded(3.0, 0.01, 600.0)
    rssi_nlos_loss_db: float = bounded(6.0, 0.0, 60.0)
    clock_offset_max_s: float = bounded(0.1, 0.0, 5.0)
    timestamp_jitter_s: float = bounded(0.002, 0.0, 0.5)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        lo, hi = self.step_freq_hz
        if not 0.3 <= lo <= hi <= 4.0:
            raise ValueError(
                f"SensorConfig.step_freq_hz must be 0.3 <= lo <= hi <= 4, got {self.step_freq_hz}"
            )
        p = np.asarray(self.holding_probs, dtype=float)
        if p.shape != (3,) or (p < 0).any() or not np.isclose(p.sum(), 1.0):
            raise ValueError(
                f"SensorConfig.holding_probs must be 3 probabilities summing to 1, got {self.holding_probs}"
            )
        if self.ftm_model not in FTM_MODEL_NAMES:
            raise ValueError(
                f"SensorConfig.ftm_model={self.ftm_model!r} is not an FTM model; "
                f"choose from {list(FTM_MODEL_NAMES)}"
            )
        if self.ftm_error is not None and not isinstance(self.ftm_error, FtmErrorConfig):
            raise ValueError(
                f"SensorConfig.ftm_error must be an FtmErrorConfig or None, got {self.ftm_error!r}"
            )
        if self.ftm_model == "legacy":
            if self.ftm_error is not None:
                raise ValueError("SensorConfig.ftm_error applies to the fitted FTM models, "
                                 "not ftm_model='legacy'")  # fmt: skip
            return
        changed = [f.name for f in dataclasses.fields(self) if f.name in LEGACY_FTM_FIELDS
                   and getattr(self, f.name) != f.default]  # fmt: skip
        if changed:
            raise ValueError(
                f"SensorConfig fields {', '.join(changed)} apply to ftm_model='legacy' only "
                f"(ftm_model={self.ftm_model!r} takes its FTM error from "
                "trackfuse.sim.ftm_error; set ftm_error=FtmErrorConfig(...) instead), "
                "or pass ftm_model='legacy'"
            )

    def ftm_error_config(self) -> FtmErrorConfig | None:
        """The FtmErrorConfig of the chosen FTM model (`ftm_error` if set); None for "legacy"."""
        if self.ftm_model == "legacy":
            return None
        return self.ftm_error if self.ftm_error is not None else FTM_MODELS[self.ftm_model]


@dataclass(frozen=True, eq=False)
class PhoneSignals:
    """What one phone reports, plus the truth behind it.

    Attributes:
        imu_t: (M,) written timestamps, seconds (true time + clock error + jitter).
        imu: (M, 19) IMU19 in trackfuse.channels.IMU_CHANNELS order.
        wifi_t: (K,) written timestamps of the Wi-Fi readings that were not dropped.
        ftm_range, ftm_std: (K,) metres; rssi: (K,) dBm.
        clock_offset_s: correction, camera time = written t + clock_offset_s.
        true_range: (K,) true receiver-phone range, metres; nlos: (K,) an NLOS bias applied
            (legacy: per reading; fitted models: inside an NLOS episode).
        step_freq_hz: the phone's base step frequency; holding: "hand" | "pocket" | "bag".
        walking: (M,) bool, whether the person walked at each IMU sample.
    """

    imu_t: F64
    imu: F64
    wifi_t: F64
    ftm_range: F64
    ftm_std: F64
    rssi: F64
    clock_offset_s: float
    true_range: F64
    nlos: NDArray[np.bool_]
    step_freq_hz: float
    holding: str
    walking: NDArray[np.bool_]

    def __iter__(self) -> Iterator[F64]:
        """Unpack as (imu_t, imu, wifi_t, ftm_range, ftm_std, rssi)."""
        return iter((self.imu_t, self.imu, self.wifi_t, self.ftm_range, self.ftm_std, self.rssi))


@dataclass(frozen=True, eq=False)
class Kinematics:
    """A trajectory resampled to a uniform rate: times (M,) s, position (M, 2) m, velocity and
    acceleration (M, 2), speed (M,) m/s, heading (M,) rad (unwrapped, held while standing),
    walking (M,) bool."""

    times: F64
    position: F64
    velocity: F64
    acceleration: F64
    speed: F64
    heading: F64
    walking: NDArray[np.bool_]


def _check_trajectory(times: ArrayLike, positions_xy: ArrayLike) -> tuple[F64, F64]:
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    p = np.asarray(positions_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape != (len(t), 2):
        raise ValueError(
            f"positions_xy must have shape ({len(t)}, 2) to match times, got {p.shape}"
        )
    if len(t) < 2:
        raise ValueError(f"a trajectory needs at least 2 samples, got {len(t)}")
    if not (np.isfinite(t).all() and np.isfinite(p).all()):
        raise ValueError("times and positions_xy must be finite (drop or interpolate gaps first)")
    if (np.diff(t) <= 0).any():
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(
            f"times must be strictly increasing; times[{i + 1}] = {t[i + 1]} <= {t[i]}"
        )
    return t, p


def _hold_fill(x: F64, good: NDArray[np.bool_], default: float) -> F64:
    """Forward-fill `x` where not `good` (backward-fill before the first good sample)."""
    if not good.any():
        return np.full_like(x, default)
    idx = np.where(good, np.arange(len(x)), 0)
    idx = np.maximum.accumulate(idx)
    first = int(np.flatnonzero(good)[0])
    idx[:first] = first
    return x[idx]


def trajectory_kinematics(
    times: ArrayLike, positions_xy: ArrayLike, config: SensorConfig = SensorConfig()
) -> Kinematics:
    """Resample a ground-plane trajectory to the IMU rate and differentiate it.

    Args:
        times: (T,) seconds, strictly increasing (need not be uniform).
        positions_xy: (T, 2) metres.
        config: `imu_rate_hz`, `smooth_s` (larger smooths noisy tracks such as boxes lifted to
            the ground, at the cost of blunting quick turns), `walk_speed_mps`.
    """
    t, p = _check_trajectory(times, positions_xy)
    dt = 1.0 / config.imu_rate_hz
    tt = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1) * dt
    pos = np.stack([np.interp(tt, t, p[:, 0]), np.interp(tt, t, p[:, 1])], -1)
    if config.smooth_s > 0 and len(tt) > 1:
        pos = gaussian_filter1d(pos, config.smooth_s / dt, axis=0, mode="nearest")
    if len(tt) > 1:
        vel = np.gradient(pos, dt, axis=0)
        acc = np.gradient(vel, dt, axis=0)
    else:
        vel = np.zeros_like(pos)
        acc = np.zeros_like(pos)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    walking = speed > config.walk_speed_mps
    raw = np.arctan2(vel[:, 1], vel[:, 0])
    # Hold the heading while standing, then unwrap so turns are continuous.
    c = _hold_fill(np.cos(raw), walking, 1.0)
    s = _hold_fill(np.sin(raw), walking, 0.0)
    heading = np.unwrap(np.arctan2(s, c))
    if len(tt) > 1:
        heading = gaussian_filter1d(heading, 0.1 / dt, mode="nearest")
    return Kinematics(tt, pos, vel, acc, speed, heading, walking)


def _rz(angle: F64) -> Rotation:
    return Rotation.from_euler("z", np.asarray(angle, dtype=np.float64).reshape(-1, 1))


def holding_rotation(rng: np.random.Generator, config: SensorConfig) -> tuple[str, Rotation]:
    """Draw a holding pose: (name, R_body<-phone). Body frame: x forward, y left, z up."""
    kind = HOLDINGS[int(rng.choice(3, p=np.asarray(config.holding_probs)))]
    if kind == "hand":
        # Screen up, top forward, tilted towards the user by 20-60 degrees.
        base = Rotation.from_matrix(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
        tilt = Rotation.from_euler(
            "xyz", np.radians([rng.uniform(20, 60), rng.uniform(-10, 10), rng.uniform(-15, 15)])
        )
        return kind, base * tilt
    if kind == "pocket":
        # Top down, screen facing forward or backward, then up to 20 degrees off.
        fwd = 1.0 if rng.random() < 0.5 else -1.0
        y = np.array([0.0, 0.0, -1.0])
        z = np.array([fwd, 0.0, 0.0])
        x = np.cross(y, z)
        base = Rotation.from_matrix(np.stack([x, y, z], axis=1))
        return kind, base * Rotation.from_rotvec(rng.uniform(-1, 1, 3) * np.radians(20))
    q = rng.normal(size=4)
    return kind, Rotation.from_quat(q / np.linalg.norm(q))


def _ar1(rng: np.random.Generator, t: F64, sigma: float, corr_s: float) -> F64:
    """Zero-mean Gaussian process with std `sigma` and correlation exp(-dt / corr_s) at times t."""
    out = np.empty(len(t))
    if len(t) == 0:
        return out
    eps = rng.normal(size=len(t))
    rho = np.exp(-np.diff(t, prepend=t[0]) / corr_s)
    out[0] = sigma * eps[0]
    for k in range(1, len(t)):  # irregular times; K is small (one value per reading)
        out[k] = rho[k] * out[k - 1] + np.sqrt(1 - rho[k] ** 2) * sigma * eps[k]
    return out


def _ar1_uniform(rng: np.random.Generator, n: int, dt: float, sigma: float, corr_s: float) -> F64:
    """AR(1) on a uniform grid, vectorised with scipy.signal.lfilter."""
    from scipy.signal import lfilter

    rho = np.exp(-dt / corr_s)
    eps = rng.normal(size=n) * sigma * np.sqrt(1 - rho**2)
    eps[0] = rng.normal() * sigma
    return lfilter([1.0], [1.0, -rho], eps)


def _imu(kin: Kinematics, rng: np.random.Generator, config: SensorConfig) -> tuple[F64, float, str]:
    m = len(kin.times)
    dt = 1.0 / config.imu_rate_hz
    f_base = float(rng.uniform(*config.step_freq_hz))
    holding, r_hold = holding_rotation(rng, config)
    # Gait intensity: 0 standing, about 1 at 1.2 m/s; smoothed so starts and stops ramp.
    intensity = np.where(kin.walking, np.clip(kin.speed / 1.2, 0.0, 1.3), 0.0)
    if m > 1:
        intensity = gaussian_filter1d(intensity, 0.15 / dt, mode="nearest")
    freq = f_base * np.clip(0.85 + 0.15 * kin.speed / 1.2, 0.8, 1.15)
    phase = rng.uniform(0, 2 * np.pi) + np.cumsum(2 * np.pi * freq * dt * (intensity > 0.05))
    # Body-frame gait acceleration: forward, left, up.
    gait_body = intensity[:, None] * np.stack(
        [
            config.gait_forward_mps2 * np.sin(phase),
            config.gait_lateral_mps2 * np.sin(phase / 2),
            config.gait_vertical_mps2 * np.cos(phase),
        ],
        -1,
    )
    body = _rz(kin.heading)
    lin_world = np.concatenate([kin.acceleration, np.zeros((m, 1))], -1) + body.apply(gait_body)
    sway_amp = np.radians(config.sway_deg) * (4.0 if holding == "pocket" else 1.0)
    sway = Rotation.from_euler(
        "xy",
        np.stack(
            [sway_amp * intensity * np.sin(phase / 2), 0.6 * sway_amp * intensity * np.sin(phase)],
            -1,
        ),
    )
    r_world = body * sway * r_hold  # phone -> world, (M,)
    grav = r_world.apply([0.0, 0.0, GRAVITY_MPS2], inverse=True)
    lin = r_world.apply(lin_world, inverse=True)
    if m > 1:
        omega = (r_world[:-1].inv() * r_world[1:]).as_rotvec() / dt  # phone frame, rad/s
        omega = np.concatenate([omega, omega[-1:]], 0)
    else:
        omega = np.zeros((1, 3))
    # phone -> the phones' reference frame (east, north, up of a north turned by the offset)
    r_ref = r_world
    if config.north_offset_deg != 0.0:
        r_ref = _rz(np.full(m, -np.radians(config.north_offset_deg))) * r_world
    mag = r_ref.apply(np.asarray(config.earth_field_ut, dtype=float), inverse=True)
    acc_bias = rng.normal(0, config.acc_bias_mps2, 3)
    gyr_bias = rng.normal(0, config.gyr_bias_rps, 3)
    mag_bias = rng.normal(0, config.mag_bias_ut, 3)
    acc = grav + lin + acc_bias + rng.normal(0, config.acc_noise_mps2, (m, 3))
    gyr = omega + gyr_bias + rng.normal(0, config.gyr_noise_rps, (m, 3))
    mag = mag + mag_bias + rng.normal(0, config.mag_noise_ut, (m, 3))
    grav_out = grav + rng.normal(0, config.grav_noise_mps2, (m, 3))
    lin_out = lin + rng.normal(0, config.acc_noise_mps2, (m, 3))
    yaw_err = _ar1_uniform(rng, m, dt, np.radians(config.heading_error_deg), 10.0)
    quat_xyzw = (_rz(yaw_err) * r_ref).as_quat()
    quat = quat_xyzw[:, [3, 0, 1, 2]]
    # Sign continuity: flip where consecutive quaternions point to opposite hemispheres.
    flips = np.concatenate([[quat[0, 0] < 0], (quat[1:] * quat[:-1]).sum(-1) < 0])
    quat = quat * np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)[:, None]
    values = np.concatenate([acc, gyr, mag, grav_out, lin_out, quat], axis=1)
    assert values.shape == (m, N_IMU)
    return values, f_base, holding


def synthesize_phone(
    times: ArrayLike,
    positions_xy: ArrayLike,
    receiver_xy: ArrayLike,
    rng: np.random.Generator,
    config: SensorConfig = SensorConfig(),
    *,
    los_blocked: ArrayLike | None = None,
    receiver_height_m: float | None = None,
) -> PhoneSignals:
    """Synthesise one phone's IMU and Wi-Fi readings for a person's ground-plane trajectory.

    Args:
        times: (T,) seconds on the camera clock, strictly increasing (any rate; frame times
            of a real sequence work).
        positions_xy: (T, 2) ground-plane positions of the person, metres.
        receiver_xy: (2,) fixed receiver (the camera's access point) or (T, 2) a moving one,
            metres.
        rng: the random generator (all randomness comes from it; a fitted FTM model draws
            from `rng.spawn(1)[0]`).
        config: the sensor model (FTM error: `config.ftm_model`, module docstring).
        los_blocked: optional (T,) bool, line of sight receiver -> phone blocked (raises the
            NLOS probability, or the NLOS episode rate of a fitted FTM model, and the RSSI
            loss); default never blocked.
        receiver_height_m: overrides config.receiver_height_m (e.g. the camera height).

    Returns:
        PhoneSignals (unpacks as imu_t, imu, wifi_t, ftm_range, ftm_std, rssi).

    Raises:
        ValueError: shapes that disagree, non-finite input, times not increasing.
    """
    t, p = _check_trajectory(times, positions_xy)
    recv = np.asarray(receiver_xy, dtype=np.float64)
    if recv.shape == (2,):
        recv = np.broadcast_to(recv, p.shape)
    if recv.shape != p.shape or not np.isfinite(recv).all():
        raise ValueError(
            f"receiver_xy must be finite with shape (2,) or {p.shape}, got {recv.shape}"
        )
    blocked = (
        np.zeros(len(t), bool) if los_blocked is None else np.asarray(los_blocked, bool).reshape(-1)
    )
    if len(blocked) != len(t):
        raise ValueError(f"los_blocked must have shape ({len(t)},), got {blocked.shape}")
    h_recv = config.receiver_height_m if receiver_height_m is None else float(receiver_height_m)

    kin = trajectory_kinematics(t, p, config)
    imu, f_base, holding = _imu(kin, rng, config)

    # Wi-Fi readings: regular period from a random phase, with timing jitter.
    period = 1.0 / config.ftm_rate_hz
    n_w = int(np.floor((t[-1] - t[0]) / period)) + 1
    wt = t[0] + rng.uniform(0, period) + np.arange(n_w) * period + rng.normal(0, 0.1 * period, n_w)
    wt = np.sort(wt[(wt >= t[0]) & (wt <= t[-1])])
    dxy = np.stack([np.interp(wt, t, p[:, j] - recv[:, j]) for j in range(2)], -1)
    true_range = np.sqrt((dxy**2).sum(-1) + (h_recv - config.phone_height_m) ** 2)
    blk = np.interp(wt, t, blocked.astype(float)) >= 0.5
    nlos = rng.random(len(wt)) < np.where(blk, config.ftm_nlos_prob_blocked, config.ftm_nlos_prob)
    bias = np.where(nlos, rng.exponential(config.ftm_nlos_bias_m, len(wt)), 0.0)
    ftm = np.maximum(true_range + rng.normal(0, config.ftm_sigma_m, len(wt)) + bias, 0.0)
    dof = config.ftm_burst_size - 1
    std = config.ftm_sigma_m * np.sqrt(rng.chisquare(dof, len(wt)) / dof)
    std = std * np.where(nlos, rng.uniform(1.5, 3.0, len(wt)), 1.0)
    shadow = _ar1(rng, wt, config.rssi_shadowing_db, config.rssi_shadow_corr_s)
    rssi = (
        config.rssi_at_1m_dbm
        - 10 * config.rssi_path_loss_exp * np.log10(np.maximum(true_range, 0.5))
        + shadow
        - np.where(blk, config.rssi_nlos_loss_db, 0.0)
    )
    rssi = np.clip(np.round(rssi), -100, -1)
    # Dropouts: independent losses plus outages of exponential length.
    keep = rng.random(len(wt)) >= config.ftm_dropout_prob
    starts = rng.random(len(wt)) < config.ftm_outage_prob
    lengths = rng.exponential(config.ftm_outage_s, len(wt))
    outage_end = -np.inf
    for k in np.flatnonzero(starts):  # a handful per scene
        if wt[k] >= outage_end:
            outage_end = wt[k] + lengths[k]
            keep &= ~((wt >= wt[k]) & (wt < outage_end))
    ftm_cfg = config.ftm_error_config()
    if ftm_cfg is not None:
        # A fitted model replaces the legacy readings; its randomness comes from a child
        # generator, so the draws above and below (IMU, RSSI, clock) are the same for every
        # model, and so is the caller's generator afterwards.
        fe = ftm_error(wt, true_range, rng.spawn(1)[0], ftm_cfg, blocked=blk)
        ftm, std, nlos, keep = fe.range_m, fe.std_m, fe.nlos > 0, fe.keep

    # Clock: written t = true t + e + jitter; the correction is -e.
    err = float(rng.uniform(-config.clock_offset_max_s, config.clock_offset_max_s))
    dt = 1.0 / config.imu_rate_hz  # jitter is clipped to 0.4 dt: it never reorders samples
    jit = np.clip(rng.normal(0, config.timestamp_jitter_s, len(kin.times)), -0.4 * dt, 0.4 * dt)
    imu_t = np.round(kin.times + err + jit, 4)
    wifi_t = np.round(wt + err + rng.normal(0, config.timestamp_jitter_s, len(wt)), 4)
    return PhoneSignals(
        imu_t=imu_t,
        imu=imu,
        wifi_t=wifi_t[keep],
        ftm_range=np.round(ftm[keep], 3),
        ftm_std=np.round(std[keep], 3),
        rssi=rssi[keep],
        clock_offset_s=-err,
        true_range=true_range[keep],
        nlos=nlos[keep],
        step_freq_hz=f_base,
        holding=holding,
        walking=kin.walking,
    )

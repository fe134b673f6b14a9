"""An FTM (Wi-Fi round-trip-time) ranging error model fitted to real Android readings, and a
camera depth error that grows with distance: the sensor models of the real-trajectory corpus
(`trackfuse.experiments.realtraj`) and, by default, of the simulator
(`trackfuse.sim.sensors.SensorConfig.ftm_model`, default "correlated"; its older iid model is
"legacy").

FTM range = true range + offset + multipath(t) + nlos(t) + white + outliers, where
- offset: a constant of the phone (Android phones need a per-device calibration that most
  never get): uniform in `offset_m` (calibrated phones: about 0);
- multipath(t): a slowly varying bias, an Ornstein-Uhlenbeck process in seconds with std
  `multipath_std_m` and correlation time `multipath_corr_s` (1.4 s: lag-1 autocorrelation
  exp(-0.1 / 1.4) = 0.93 at 10 Hz, half-life 1.4 ln 2 = 0.97 s, as measured on Vi-Fi);
- nlos(t): episodes that start at `nlos_rate_hz` per second (more while the person is
  occluded: `nlos_rate_blocked_hz`), last exponential(`nlos_mean_s`) seconds and add a positive
  bias, exponential with mean `nlos_bias_m`, for the episode;
- white: N(0, `white_std_m`) per reading;
- outliers: with probability `outlier_prob` a reading is off by +-U(1, 2) m (90 %) or up to
  +40 m (10 %, gross);
- readings drop out (`dropout_prob`) and in outages (`outage_prob` per reading starts one,
  mean `outage_s`); a reading the phone reports has std = `reported_std_ratio` x white_std_m
  x a burst spread (chi, `burst_size` - 1 degrees of freedom), independent of the actual
  error (the real readings show no positive correlation).

Fitted on ../shared/data/real-ftm (`fit_real_ftm`; two static Android phones at 0.5-5 m in
line of sight, 2547 readings; statistics per (device, distance), then pooled):
- offset: POCO F2 Pro median 1.94 m (per-distance medians 1.80-2.05), Mi 10T Pro 2.21 m
  (1.93-2.39): a device constant of about 1.8-2.4 m, so `offset_m` = (1.5, 2.5) uncalibrated;
  the per-distance spread of the median around the device constant (0.09-0.18 m) is a
  static multipath bias (absorbed by `multipath_std_m` here);
- white noise: pooled robust std (1.4826 x MAD around each (device, distance) median)
  0.224 m (per group 0.18-0.32 m; 0.21-0.52 m over the five orientations at 0.5 m):
  `white_std_m` = 0.25;
- outliers: 1.1 % of readings more than 1 m from their group's median (18 of 29 within
  1-2.2 m, 6 gross ones of 15.8-39.4 m): `outlier_prob` = 0.011;
- reported std: median 0.60 m (10-90 % 0.26-0.75 m), 2.66 x the robust spread, correlation
  with |error| -0.24: `reported_std_ratio` = 2.5;
- lag-1 autocorrelation at rest 0.0-0.35 (white noise dominates when nothing moves); the
  walking, crowded case's 0.93 (Vi-Fi) is the multipath process.

Named models (`FTM_MODELS`, `ftm_model(name)`): "calibrated-iid" (white noise and outliers
only, offset 0), "correlated" (calibrated phones, multipath 0.5 m / 1.4 s, NLOS episodes),
"uncalibrated-correlated" (the same with offsets of 1.5-2.5 m), "uncalibrated-harsh" (offsets
of 1-3.5 m, multipath 0.8 m, more NLOS and outages).

    err = ftm_error(wifi_times, true_range, rng, ftm_model("uncalibrated-correlated"))
    sig = with_ftm_error(signals, rng, config)      # a PhoneSignals with the new readings
    d = noisy_depth(true_depth, rng, DepthErrorConfig())
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse.config import Config, bounded

F64 = NDArray[np.float64]

__all__ = [
    "FTM_MODELS",
    "DepthErrorConfig",
    "FtmError",
    "FtmErrorConfig",
    "fit_real_ftm",
    "ftm_error",
    "ftm_model",
    "noisy_depth",
    "with_ftm_error",
]


@dataclass(frozen=True, kw_only=True)
class FtmErrorConfig(Config):
    """FTM ranging error (see the module docstring; units in the names)."""

    offset_m: tuple[float, float] = (0.0, 0.0)
    multipath_std_m: float = bounded(0.5, 0.0, 20.0, "std of the correlated bias, m")
    multipath_corr_s: float = bounded(1.4, 0.01, 600.0, "correlation time of the bias, s")
    white_std_m: float = bounded(0.25, 0.0, 20.0, "white noise per reading, m")
    nlos_rate_hz: float = bounded(0.02, 0.0, 10.0, "NLOS episodes per second")
    nlos_rate_blocked_hz: float = bounded(0.2, 0.0, 10.0, "NLOS episodes/s while occluded")
    nlos_mean_s: float = bounded(3.0, 0.0, 600.0, "mean NLOS episode length, s")
    nlos_bias_m: float = bounded(1.5, 0.0, 50.0, "mean NLOS lengthening, m")
    outlier_prob: float = bounded(0.011, 0.0, 1.0, "probability of an outlier reading")
    dropout_prob: float = bounded(0.03, 0.0, 1.0, "independent reading loss")
    outage_prob: float = bounded(0.005, 0.0, 1.0, "probability a reading starts an outage")
    outage_s: float = bounded(3.0, 0.0, 600.0, "mean outage, s")
    reported_std_ratio: float = bounded(2.5, 0.0, 100.0, "reported std / white_std_m")
    burst_size: int = bounded(7, 2, 64, "one-shot measurements per reading", integer=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        lo, hi = self.offset_m
        if not -5.0 <= lo <= hi <= 20.0:
            raise ValueError(
                f"FtmErrorConfig.offset_m must be -5 <= lo <= hi <= 20, got {self.offset_m}"
            )


#: The named FTM models of the real-trajectory corpus.
FTM_MODELS: dict[str, FtmErrorConfig] = {
    "calibrated-iid": FtmErrorConfig(
        multipath_std_m=0.0, nlos_rate_hz=0.0, nlos_rate_blocked_hz=0.0
    ),
    "correlated": FtmErrorConfig(),
    "uncalibrated-correlated": FtmErrorConfig(offset_m=(1.5, 2.5)),
    "uncalibrated-harsh": FtmErrorConfig(
        offset_m=(1.0, 3.5),
        multipath_std_m=0.8,
        nlos_rate_hz=0.05,
        nlos_rate_blocked_hz=0.4,
        outlier_prob=0.02,
        outage_prob=0.01,
    ),
}


def ftm_model(name: str) -> FtmErrorConfig:
    """One of `FTM_MODELS` by name.

    Raises:
        KeyError: an unknown name (the message lists the known ones).
    """
    try:
        return FTM_MODELS[name]
    except KeyError:
        raise KeyError(f"unknown FTM model {name!r}; known: {sorted(FTM_MODELS)}") from None


@dataclass(frozen=True, eq=False)
class FtmError:
    """The readings of one phone: range, reported std (K,), which survive (keep, (K,) bool),
    and the parts of the error (offset, multipath, nlos, outlier, white; metres)."""

    range_m: F64
    std_m: F64
    keep: NDArray[np.bool_]
    offset_m: float
    multipath: F64
    nlos: F64
    outlier: F64
    white: F64


def _ou(rng: np.random.Generator, t: F64, sigma: float, corr_s: float) -> F64:
    """Stationary Ornstein-Uhlenbeck samples (std sigma, correlation exp(-dt / corr_s)) at
    increasing times t (K,)."""
    out = np.zeros(len(t))
    if len(t) == 0 or sigma == 0.0:
        return out
    dt = np.diff(t, prepend=t[0])
    rho = np.exp(-np.maximum(dt, 0.0) / corr_s)
    eps = rng.normal(size=len(t)) * sigma * np.sqrt(1.0 - rho**2)
    out[0] = rng.normal() * sigma
    for k in range(1, len(t)):  # irregular times; a few readings per second
        out[k] = rho[k] * out[k - 1] + eps[k]
    return out


def _episodes(rng: np.random.Generator, t: F64, rate: F64, mean_s: float, size_m: float) -> F64:
    """Positive bias from episodes starting at `rate` (K,) per second at times t (K,), each
    lasting exponential(mean_s) and adding exponential(size_m) metres."""
    out = np.zeros(len(t))
    if len(t) < 2 or mean_s == 0.0 or size_m == 0.0 or not (rate > 0).any():
        return out
    dt = np.diff(t, prepend=t[0])
    starts = rng.random(len(t)) < 1.0 - np.exp(-rate * dt)
    for k in np.flatnonzero(starts):  # a handful per phone
        end = t[k] + rng.exponential(mean_s)
        out[(t >= t[k]) & (t < end)] += rng.exponential(size_m)
    return out


def ftm_error(
    times: ArrayLike,
    true_range: ArrayLike,
    rng: np.random.Generator,
    config: FtmErrorConfig | None = None,
    *,
    blocked: ArrayLike | None = None,
) -> FtmError:
    """FTM readings of one phone at reading times (K,) s with true ranges (K,) m.

    Args:
        blocked: optional (K,) bool, the person is occluded (NLOS episodes start at
            `nlos_rate_blocked_hz` then).
    Returns:
        FtmError; range_m >= 0 (rounded to mm), std_m > 0.
    """
    cfg = config or FtmErrorConfig()
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    r = np.asarray(true_range, dtype=np.float64).reshape(-1)
    if r.shape != t.shape:
        raise ValueError(f"true_range must have shape {t.shape}, got {r.shape}")
    if len(t) > 1 and (np.diff(t) < 0).any():
        raise ValueError("times must be non-decreasing")
    k = len(t)
    blk = np.zeros(k, bool) if blocked is None else np.asarray(blocked, bool).reshape(-1)
    if blk.shape != (k,):
        raise ValueError(f"blocked must have shape ({k},), got {blk.shape}")
    lo, hi = cfg.offset_m
    offset = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
    multi = _ou(rng, t, cfg.multipath_std_m, cfg.multipath_corr_s)
    rate = np.where(blk, cfg.nlos_rate_blocked_hz, cfg.nlos_rate_hz)
    nlos = _episodes(rng, t, rate, cfg.nlos_mean_s, cfg.nlos_bias_m)
    white = rng.normal(0.0, cfg.white_std_m, k)
    is_out = rng.random(k) < cfg.outlier_prob
    gross = rng.random(k) < 0.1
    size = np.where(gross, rng.uniform(5.0, 40.0, k), rng.uniform(1.0, 2.2, k))
    sign = np.where(gross | (rng.random(k) < 0.5), 1.0, -1.0)
    outlier = np.where(is_out, sign * size, 0.0)
    rng_m = np.maximum(r + offset + multi + nlos + white + outlier, 0.0)
    dof = cfg.burst_size - 1
    std = cfg.reported_std_ratio * max(cfg.white_std_m, 0.05) * np.sqrt(rng.chisquare(dof, k) / dof)
    keep = rng.random(k) >= cfg.dropout_prob
    starts = rng.random(k) < cfg.outage_prob
    end = -np.inf
    for j in np.flatnonzero(starts):
        if t[j] >= end:
            end = t[j] + rng.exponential(cfg.outage_s)
            keep &= ~((t >= t[j]) & (t < end))
    return FtmError(
        range_m=np.round(rng_m, 3),
        std_m=np.round(np.maximum(std, 0.01), 3),
        keep=keep,
        offset_m=offset,
        multipath=multi,
        nlos=nlos,
        outlier=outlier,
        white=white,
    )


def with_ftm_error(
    signals: object,
    rng: np.random.Generator,
    config: FtmErrorConfig | None = None,
    *,
    blocked: ArrayLike | None = None,
) -> object:
    """A `trackfuse.sim.sensors.PhoneSignals` whose FTM readings are replaced by this model's
    (from its `true_range` at its reading times; dropped readings are removed from every Wi-Fi
    channel). The timestamps keep the phone's clock offset. Synthesise the input with the
    simulator's `SensorConfig(ftm_model="legacy")` and zero FTM noise, NLOS and dropout, so
    only this model applies (the simulator can also apply a model itself:
    `SensorConfig.ftm_model`)."""
    t_true = np.asarray(signals.wifi_t, dtype=np.float64) + float(signals.clock_offset_s)
    order = np.argsort(t_true, kind="stable")
    err = ftm_error(t_true[order], np.asarray(signals.true_range)[order], rng, config,
                    blocked=None if blocked is None else np.asarray(blocked)[order])  # fmt: skip
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    keep = err.keep[inv]
    return dataclasses.replace(
        signals,
        wifi_t=np.asarray(signals.wifi_t)[keep],
        ftm_range=err.range_m[inv][keep],
        ftm_std=err.std_m[inv][keep],
        rssi=np.asarray(signals.rssi)[keep],
        true_range=np.asarray(signals.true_range)[keep],
        nlos=(err.nlos[inv] > 0)[keep],
    )


@dataclass(frozen=True, kw_only=True)
class DepthErrorConfig(Config):
    """Camera depth error: depth x exp(N(0, rel_std)) with rel_std = `rel_std` +
    `rel_std_per_m` x depth (monocular depth from box height worsens with distance: fewer
    pixels per person), clipped to [0.2, 200] m."""

    rel_std: float = bounded(0.04, 0.0, 2.0, "relative depth std at 0 m")
    rel_std_per_m: float = bounded(0.005, 0.0, 1.0, "growth of the relative std per metre")


def noisy_depth(
    depth: ArrayLike, rng: np.random.Generator, config: DepthErrorConfig | None = None
) -> F64:
    """Depth (N,) m with the error of `DepthErrorConfig` (NaN stays NaN)."""
    cfg = config or DepthErrorConfig()
    d = np.asarray(depth, dtype=np.float64)
    s = cfg.rel_std + cfg.rel_std_per_m * np.nan_to_num(d, nan=0.0)
    return np.clip(d * np.exp(s * rng.normal(size=d.shape)), 0.2, 200.0)


def fit_real_ftm(folder: str | Path) -> dict[str, float]:
    """The statistics behind the fitted numbers of the module docstring, from the real RTT
    readings in `folder` (shared/data/real-ftm: 01_rtt-*.csv).

    Returns: offset_<device> (median error, m), white_std_m (pooled robust std around each
    (device, distance) median), outlier_prob (> 1 m from it), reported_std_median_m,
    reported_std_ratio (median reported std / white_std_m), n (readings).
    """
    import csv

    groups: dict[tuple[str, int], list[tuple[float, float]]] = {}
    for f in sorted(Path(folder).glob("01_rtt-*.csv")):
        with open(f, newline="") as fh:
            for row in csv.DictReader(fh):
                if int(row["Status"]) != 0:
                    continue
                e = (float(row["Distance (mm)"]) - float(row["Real Distance (mm)"])) / 1000
                key = (row["Device"], int(row["Real Distance (mm)"]))
                groups.setdefault(key, []).append((e, float(row["Std Dev (mm)"]) / 1000))
    if not groups:
        raise FileNotFoundError(f"no 01_rtt-*.csv readings in {folder}")
    out: dict[str, float] = {}
    resid, rep = [], []
    per_dev: dict[str, list[float]] = {}
    for (dev, _), rows in groups.items():
        a = np.asarray(rows)
        med = float(np.median(a[:, 0]))
        per_dev.setdefault(dev, []).extend(a[:, 0].tolist())
        resid.append(a[:, 0] - med)
        rep.append(a[:, 1])
    for dev, e in per_dev.items():
        out[f"offset_{dev}"] = float(np.median(e))
    r, s = np.concatenate(resid), np.concatenate(rep)
    white = float(1.4826 * np.median(np.abs(r)))
    out.update(
        white_std_m=white,
        outlier_prob=float((np.abs(r) > 1.0).mean()),
        reported_std_median_m=float(np.median(s)),
        reported_std_ratio=float(np.median(s) / white),
        n=float(len(r)),
    )
    return out

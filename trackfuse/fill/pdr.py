"""Phone dead-reckoning gap filler ("pdr"): bridges long occlusions along the path that the
phone's gyroscope says the person walked, on the ground plane, behind the `Infiller`
interface (trackfuse.fill.base).

Why: linear interpolation in the image misses people who turn behind a wall; the error is
almost all lateral. The phone measures when and how much its owner turns (the gyroscope
projected on its own gravity direction, whatever the holding pose: hand, pocket, bag), and how
hard they walk (gait energy: a person who stops).

Interpolation (a hidden span with seen frames a before it and b after it):
1. Lift the seen boxes to the ground: the foot point (cx, cy + h/2) through the camera
   (`CameraModel` with `height_m` and `pitch_deg`) gives ground positions G (level frame of
   trackfuse.geometry: x right, z forward, metres; written as complex x + i z
   below) and the person's metric height H and width W.
2. Heading profile from the phone: psi(t) = integral of the yaw rate (gyr . up) over the frame
   times (trapezoid rule). Unit-speed path shape P(t) = integral of m(t) exp(i sg psi(t)) dt,
   with m the gait-energy speed profile (or flat) and sg = sign * gain of the yaw.
3. The two unknowns, initial heading theta0 and speed scale s, in closed form: the path is
   G(t) = G0 + c P(t) with c = s exp(i theta0), fitted two ways: the exact closure through
   the boundary boxes, c = (G_b - G_a) / (P_b - P_a) (s = |G_b - G_a| / |P_b - P_a|, theta0 =
   angle(G_b - G_a) - angle(P_b - P_a)), and a complex linear least-squares fit over the seen
   frames within `fit_baseline_s` before a and after b (each side weighted equally), which
   averages out box noise. Whichever leaves the lower residual on the seen frames is kept
   (the closure with exact boxes, least squares with noisy ones). Each side's residual near
   the gap (`end_decay_s`) is added back, blended linearly in time, so the path meets the
   seen data at both ends.
4. Calibration and checks: the fit is made for the yaw sign +1 and -1, gains `yaw_gains`, and
   the gait and flat speed profiles (the sign of the yaw, its scale and whether gait tracks
   speed are all calibrated per gap by the seen frames); the best fit is kept. The same fits
   with a straight ground line (P = t) are the reference: the phone path is used only when
   it fits the seen frames about as well or better (`fit_margin`) and its residual is what
   box noise explains (`noise_margin`); linear interpolation is kept instead when the phone
   is missing or implausible (rates over `max_yaw_rate_rps`, turns over `max_turn_rad`), no
   candidate explains the seen frames (a unit or axis convention no sign and gain fixes,
   another person's phone), the gap is short (`min_gap_s`), the speed is implausible, or
   the geometry is degenerate (no camera height, boxes at or above the horizon, further
   than `max_range_m`).
5. Back to the image: the foot point gives cx and the box bottom, the head point (H above the
   ground, H interpolated in time between the two sides' median heights) gives the top, so
   the box height follows the depth (h ~ 1/depth); the width is W * fx / depth; the depth is
   the camera-frame depth of the body centre, scaled by the seen boxes' measured / geometric
   depth ratio.

Extrapolation (hidden frames after the last seen frame): the least-squares fit over the seen
frames of the last `fit_baseline_s` (the latest weighted most, `tail_decay_s`), continued
from the last seen box: the velocity at the end of the
history, turning with the integrated yaw, its speed following gait energy (capped). The yaw
sign comes from a fit over the window's whole seen history (the sign whose path fits it
clearly better, where the phone turned there by `min_turn_for_sign_rad`); without such a
turn the yaw is not used (`uncalibrated_yaw_sign` 0: a straight ground-plane extrapolation at
the gait-modulated speed), because a wrong sign is worse than none. Before the first seen
frame the same dead reckoning runs backwards in time (the window is mirrored in time, not
held): a person walking into view was walking before. Both reach at most
`max_extrapolate_s`; rows the fit cannot serve keep linear extrapolation.

Spread (InfillResult.spread): a ground-position standard deviation in metres that grows with
the time since the nearest seen frame, sigma = rate * (t - t_a)(t_b - t)/(t_b - t_a) across a
bridge and sigma = rate * |t - t_end| past an end (rates per method: `spread_mps`), converted
to pixels with the person's pixels per metre (h / person height) and to size by sigma / depth.

Frames the camera saw are returned unchanged; windows without a seen frame stay NaN; padding
frames (valid False) are NaN. Everything works in seconds (irregular frame times allowed) and
is vectorised over the batch: all gaps of all windows, and all candidates, are fitted in
one set of array operations (only filling holes in the phone signals loops, over the rows
that have them).

Phone channels: `InfillBatch.phone` (B, T, C) in trackfuse.channels.PHONE_CHANNELS order
(IMU19 first); only the gyroscope, gravity (or accelerometer) and linear acceleration are read.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse.association.imu_features import rolling_nanmean, vertical_acceleration, yaw_rate
from trackfuse.channels import N_IMU
from trackfuse.config import bounded, check_bounds
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult, neighbours
from trackfuse.fill.classic import KalmanInfiller, LinearInfiller
from trackfuse.geometry import CameraModel, foot_to_ground, ground_to_image, height_above_ground
from trackfuse.heading import bearing_from_features
from trackfuse.numeric import row_nanmedian

__all__ = ["PhoneBridgeInfiller"]

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]

#: Camera-frame depth below which a point counts as behind the camera (metres).

# Method codes in `PhoneBridgeInfiller.last_methods`-style diagnostics (see `fill_with_methods`).
SEEN, NONE, LINEAR, BRIDGE, EXTRAPOLATE, HEADING = 0, -1, 1, 2, 3, 4


def _cumtrapz(f: F64, t: F64) -> F64:
    """Cumulative trapezoid integral along axis 1 of f (..., L[, C]) over t (..., L); 0 at 0."""
    dt = np.clip(np.diff(t, axis=1), 0.0, None)
    if f.ndim == t.ndim + 1:
        dt = dt[..., None]
    seg = 0.5 * (f[:, 1:] + f[:, :-1]) * dt
    zeros = np.zeros_like(f[:, :1])
    return np.concatenate([zeros, np.cumsum(seg, axis=1)], axis=1)


def _fill_rows(x: F64, times: F64, usable: B8, edge: str) -> F64:
    """Fill the unusable entries of x (B, T) along time: interior holes linearly in time, the
    ends held ("hold") or set to 0 ("zero"). Rows with nothing usable stay NaN."""
    out = np.where(usable, x, np.nan)
    for i in np.flatnonzero(~np.isfinite(out).all(axis=1)):  # rows with holes: a few
        ok = np.isfinite(out[i])
        if not ok.any():
            continue
        tt, t_ok = times[i], times[i][ok]
        filled = np.interp(tt, t_ok, out[i, ok])  # holds the end values
        if edge == "zero":
            filled = np.where((tt < t_ok[0]) | (tt > t_ok[-1]), 0.0, filled)
        out[i] = filled
    return out


def _put(
    out: NDArray, method: NDArray, rows: NDArray, idx: NDArray, sel: NDArray, boxes: NDArray,
    reverse_len: int | None, code: int,
) -> None:  # fmt: skip
    """Write boxes[sel] into out (B, T, ...) at the selected (row, column) pairs of rows (R,)
    x idx (..., C) and mark them `code` in method; columns counted from the end of a window of
    `reverse_len` frames when given (a backward pass)."""
    rr = np.broadcast_to(rows[:, None], sel.shape)[sel]
    cc = np.broadcast_to(idx, sel.shape)[sel]
    if reverse_len is not None:
        cc = reverse_len - 1 - cc
    out[rr, cc] = boxes[sel]
    method[rr, cc] = code


@dataclass(frozen=True, kw_only=True)
class PhoneBridgeInfiller(Infiller):
    """Ground-plane gap filler steered by the phone's gyroscope (see the module docs).

    Attributes:
        camera: the camera model with `height_m` and `pitch_deg`; None (or no height): every
            span falls back to `LinearInfiller` (with extrapolation).
        max_gap_s: spans whose surrounding observations are further apart than this stay NaN
            (as in the other fillers). Raising it bridges longer occlusions, with larger error.
        min_gap_s: spans shorter than this (between the observations around them) are filled
            linearly: a turn hidden for under half a second moves a person at most a few
            centimetres off the straight line.
        extrapolate: fill hidden frames before the first / after the last seen frame.
        max_extrapolate_s: how far past an end the dead reckoning reaches; longer covers more
            of an occluded walk and places wronger boxes the longer it runs.
        fit_baseline_s: seconds of seen frames on each side of a gap (and before the last seen
            frame, for extrapolation) that the path is fitted to. Longer averages out more box
            noise and asks the phone model (gyroscope drift, gait-speed proportionality) to
            hold for longer.
        end_decay_s: the residual added back at each end of a bridge is the side's residual
            weighted by exp(-|t - t_end| / end_decay_s): small follows the boundary box (exact
            with exact boxes, noisy with noisy ones), large the whole side's mean.
        tail_decay_s: extrapolation fits weight the seen frames by exp((t - t_last) /
            tail_decay_s): small follows the latest motion, large averages more noise.
        min_fit_frames: seen frames (with a ground position) a fit needs; fewer fall back.
        yaw_gains: yaw gains tried (with both signs): a gyroscope scale error or a yaw that
            the gravity projection under-reads. More values fit noise more easily.
        fit_margin: (relative, metres): the phone path is used when its RMS residual is at
            most (1 + relative) * the straight line's + metres. Larger trusts the phone more
            (and lets a wrong phone through more often); negative demands a clear win.
        noise_margin: (factor, metres): the phone path's RMS residual must be at most
            factor * the box noise (estimated from the seen positions' second differences)
            + metres. Lower rejects more wrong phones and more right ones on noisy tracks.
        min_turn_for_sign_rad: extrapolation only: the phone must turn this much over the
            window's seen history (max - min of psi) before its sign is calibrated there.
        gait_speed: also try a speed profile from gait energy (stops, slow turns); the fit
            keeps it where it explains the seen frames better than a flat one.
        gait_window_s: the centred window of the gait energy RMS; longer is steadier and
            blurs stops.
        stand_energy_mps2: vertical-bounce RMS at or below this counts as standing (speed 0);
            the speed profile is proportional to the energy above it (a walking phone reads
            about 1-2 m/s^2, a standing one under 0.1).
        max_speed_mps: a fitted path faster than this anywhere is rejected; extrapolation
            speeds are capped at it.
        max_missing_frac: the fraction of a gap's frames without a usable yaw rate above
            which the phone counts as missing there.
        max_yaw_rate_rps: a frame yaw rate above this (rad/s) makes the phone implausible
            for the gaps around it (and for extrapolating its window): people pivot on the
            spot at up to about 8 rad/s (the simulator's starts reach that), a gyroscope in
            degrees per second reads tens during any turn. Lower rejects phones that see
            quick real turns.
        max_median_yaw_rate_rps: a window whose median |yaw rate| exceeds this (rad/s) has
            no usable phone: walking people turn briefly, so the median of a person is near
            0 (about 0.1 rad/s of sway and noise), while a gyroscope in degrees per second
            reads several.
        max_turn_rad: a gap over which the phone's heading spans more than this (max - min of
            the integrated yaw, radians; default 270 degrees) is filled linearly: such a
            phone is more likely wrong (units, axes) than its owner circling behind a wall.
        max_range_m: seen foot points further from the camera than this are not used (near
            the horizon a pixel is metres of ground).
        uncalibrated_yaw_sign: extrapolation only: the yaw sign used where the window's seen
            history holds no turn to calibrate on. 0: ignore the yaw there; 1: trust the
            Android convention (gravity up, rates counter-clockwise).
        spread_mps: ground standard deviation growth (metres per second away from the nearest
            seen frame) for (phone bridge, phone extrapolation, linear fallback). Larger makes
            the tracker trust filled boxes less; the defaults err wide (spread above the
            simulated error), because the simulated phones are cleaner than real ones
            (measured: docs/results.md).
        person_height_m: a typical person height, to convert metres to pixels for the spread.
        heading_speed_mps: dead reckoning along a calibrated heading (`fill_with_heading`)
            walks at this speed while the phone's gait energy says its owner walks (0 while
            standing; constant without gait data): one seen box gives no speed.
        heading_max_s: how far past an end `fill_with_heading` reaches (seconds).
        heading_spread_mps: its ground standard deviation growth, metres per second.
        fallback: what fills the spans the phone cannot (no phone matched, a failed check):
            "linear" (interpolation, and extrapolation up to `max_extrapolate_s`) or
            "kalman" (RTS smoothing inside gaps, which follows the speed at both ends; linear
            extrapolation beyond the seen frames). The two score within noise end to end,
            so the simpler linear stays the default (measured: docs/results.md).
    """

    name: str = "pdr"
    camera: CameraModel | None = None
    max_gap_s: float = bounded(10.0, 0.0, 1e6)
    min_gap_s: float = bounded(0.5, 0.0, 1e6)
    extrapolate: bool = True
    max_extrapolate_s: float = bounded(3.0, 0.0, 1e6)
    fit_baseline_s: float = bounded(2.0, 0.0, 600.0)
    end_decay_s: float = bounded(0.3, 0.0, 1e9)
    tail_decay_s: float = bounded(1.0, 0.0, 1e9)
    min_fit_frames: int = bounded(4, 2, 1e6)
    yaw_gains: tuple[float, ...] = (0.8, 1.0, 1.25)
    fit_margin: tuple[float, float] = (0.1, 0.05)
    noise_margin: tuple[float, float] = (2.0, 0.15)
    min_turn_for_sign_rad: float = bounded(0.5, 0.0, 100.0)
    gait_speed: bool = True
    gait_window_s: float = bounded(0.6, 0.0, 10.0)
    stand_energy_mps2: float = bounded(0.2, 0.0, 100.0)
    max_speed_mps: float = bounded(3.0, 0.0, 100.0)
    max_missing_frac: float = bounded(0.3, 0.0, 1.0)
    max_yaw_rate_rps: float = bounded(12.0, 0.0, 1e6)
    max_median_yaw_rate_rps: float = bounded(1.0, 0.0, 1e6)
    max_turn_rad: float = bounded(4.7, 0.0, 1e6)
    max_range_m: float = bounded(60.0, 0.0, 1e6)
    uncalibrated_yaw_sign: int = 0
    spread_mps: tuple[float, float, float] = (0.1, 0.15, 0.3)
    person_height_m: float = bounded(1.7, 0.1, 3.0)
    heading_speed_mps: float = bounded(1.3, 0.0, 10.0)
    heading_max_s: float = bounded(10.0, 0.0, 1e6)
    heading_spread_mps: float = bounded(0.3, 0.0, 100.0)
    fallback: str = "linear"

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.fallback not in ("linear", "kalman"):
            raise ValueError(
                f"PhoneBridgeInfiller.fallback must be 'linear' or 'kalman', got {self.fallback!r}"
            )
        if not self.yaw_gains or not all(0.0 < g < 1e3 for g in self.yaw_gains):
            raise ValueError(
                f"PhoneBridgeInfiller.yaw_gains must be positive, got {self.yaw_gains}"
            )
        if self.uncalibrated_yaw_sign not in (-1, 0, 1):
            raise ValueError("PhoneBridgeInfiller.uncalibrated_yaw_sign must be -1, 0 or 1")
        if self.camera is not None and not isinstance(self.camera, CameraModel):
            raise TypeError(f"camera must be a CameraModel, got {type(self.camera).__name__}")

    # ---------------------------------------------------------------------------------- API
    def fill(self, batch: InfillBatch) -> InfillResult:
        """Fill (B, T, 5) layouts and spreads; seen frames are kept (spread 0). A phone array
        with the bearing columns (trackfuse.channels.BEARING_PHONE_CHANNELS, 24 channels:
        a heading calibration is known) goes through `fill_with_heading`."""
        bearing = bearing_from_features(batch.phone)
        if bearing is not None and np.isfinite(bearing).any():
            out, spread, _ = self.fill_with_heading(batch, bearing)
        else:
            out, spread, _ = self.fill_with_methods(batch)
        return InfillResult(out, spread)

    def fill_with_methods(self, batch: InfillBatch) -> tuple[F64, F64, NDArray[np.int8]]:
        """`fill`, plus (B, T) int8 per frame: 0 seen, 1 linear, 2 phone bridge, 3 phone
        extrapolation, -1 left NaN (for diagnostics and benchmarks)."""
        linear = LinearInfiller(
            max_gap_s=self.max_gap_s,
            extrapolate=self.extrapolate,
            max_extrapolate_s=self.max_extrapolate_s,
        )
        out = np.array(linear.fill(batch).layouts, dtype=np.float64)
        if self.fallback == "kalman":  # RTS smoothing inside gaps; linear extrapolation beyond
            ks = np.asarray(KalmanInfiller(max_gap_s=self.max_gap_s).fill(batch).layouts)
            inner = np.isfinite(ks[..., :4]).all(axis=2) & ~batch.mask
            out[inner] = ks[inner]
        seen = batch.mask & batch.valid & np.isfinite(batch.layouts[..., :4]).all(axis=2)
        hidden = batch.valid & ~seen
        method = np.where(seen, SEEN, NONE).astype(np.int8)
        method[hidden & np.isfinite(out[..., :4]).all(axis=2)] = LINEAR
        out[~batch.valid] = np.nan
        eff = _seconds_from_seen(batch.times, seen)  # for the spread
        cam = self.camera
        if cam is not None and cam.height_m is not None and batch.phone is not None:
            st = self._prepare(batch, seen, cam)
            if st is not None:
                self._bridges(batch, st, cam, out, method)
                if self.extrapolate:
                    self._extrapolate(batch, st, cam, out, method, reverse=False)
                    self._extrapolate(batch, st, cam, out, method, reverse=True)
        spread = self._spread(out, method, eff)
        return out, spread, method

    def fill_with_heading(
        self, batch: InfillBatch, bearing_deg: NDArray[np.float64]
    ) -> tuple[F64, F64, NDArray[np.int8]]:
        """`fill_with_methods`, then dead reckoning along a calibrated heading for the hidden
        frames past a window's ends that the phone's own fit could not fill (method linear or
        none there: e.g. a single seen box, which gives no direction of walking): from the
        nearest seen box, along `bearing_deg`, at `heading_speed_mps` while the gait energy
        says walking, up to `heading_max_s`; method code HEADING (4).

        Args:
            batch: as `fill`.
            bearing_deg: (B, T) direction of walking on the camera's ground plane, degrees
                clockwise from the optical axis (trackfuse.heading: the phone's compass
                heading minus its calibrated offset, `HeadingCalibration.direction`), NaN
                where unknown (those frames keep the other fill).
        Returns:
            layouts (B, T, 5), spread (B, T, 5), method (B, T) int8.
        """
        bear = np.asarray(bearing_deg, np.float64)
        if bear.shape != batch.shape:
            raise ValueError(f"bearing_deg must have shape {batch.shape}, got {bear.shape}")
        out, spread, method = self.fill_with_methods(batch)
        cam = self.camera
        if cam is None or cam.height_m is None or not np.isfinite(bear).any():
            return out, spread, method
        seen = batch.mask & batch.valid & np.isfinite(batch.layouts[..., :4]).all(axis=2)
        geo = _ground_geometry(batch.layouts, seen, cam, self.max_range_m)
        walking = np.ones(batch.shape)
        if batch.phone is not None and batch.phone.shape[2] >= N_IMU:
            dts = np.diff(batch.times, axis=1)
            dt = float(np.median(dts[dts > 0])) if (dts > 0).any() else 0.1
            win = max(1, int(round(self.gait_window_s / dt)))
            bounce = vertical_acceleration(batch.phone[..., :N_IMU]) ** 2
            energy = np.sqrt(rolling_nanmean(bounce, win))
            walking = np.where(np.isfinite(energy), energy > self.stand_energy_mps2, 1.0)
        b_rad = np.radians(bear)
        vel = self.heading_speed_mps * walking * (np.sin(b_rad) + 1j * np.cos(b_rad))  # x + i z
        tt = batch.times
        for reverse in (False, True):
            fl = (lambda x: x[:, ::-1]) if reverse else (lambda x: x)
            ok_g, g = fl(geo["ok"]), fl(geo["g"])
            t_f = -fl(tt) if reverse else tt
            v = fl(vel) * (-1.0 if reverse else 1.0)  # walking backwards in time
            m, valid = fl(method), fl(batch.valid)
            bt, tlen = g.shape
            idx = np.arange(tlen)[None]
            # from the last seen box, only past it (never into a gap before a seen frame), and
            # only where that box has a ground position
            last = np.where(fl(seen), idx, -1).max(axis=1)
            has = last >= 0
            has[has] = ok_g[np.flatnonzero(has), last[has]]
            rows = np.flatnonzero(has)
            if not len(rows):
                continue
            la = last[rows]
            ts = t_f[rows] - t_f[rows, la][:, None]
            dts = np.diff(t_f[rows], axis=1)
            vv = np.where(np.isfinite(v[rows, 1:]), v[rows, 1:], np.nan)
            step = np.where(idx[:, 1:] > la[:, None], vv * dts, 0.0)
            path = g[rows, la][:, None] + np.concatenate(
                [np.zeros((len(rows), 1), complex), np.cumsum(step, axis=1)], axis=1
            )
            size = [np.broadcast_to(fl(geo[n])[rows, la][:, None], path.shape)
                    for n in ("height", "width", "ratio")]  # fmt: skip
            boxes = self._project(path.real, path.imag, *size, cam)
            sel = (
                valid[rows] & (idx > la[:, None]) & np.isin(m[rows], (LINEAR, NONE))
                & (ts <= self.heading_max_s + 1e-9) & np.isfinite(boxes).all(-1)
            )  # fmt: skip
            if not sel.any():
                continue
            _put(out, method, rows, idx, sel, boxes, tlen if reverse else None, HEADING)
        eff = _seconds_from_seen(tt, seen)
        spread = self._spread(out, method, eff)
        return out, spread, method

    # ------------------------------------------------------------------------- preparation
    def _prepare(self, batch: InfillBatch, seen: B8, cam: CameraModel) -> dict | None:
        """Per-frame ground geometry and phone signals, (B, T) arrays."""
        lay, tt = batch.layouts, batch.times
        phone = np.asarray(batch.phone, np.float64)
        if phone.shape[2] < N_IMU:
            return None
        imu = phone[..., :N_IMU]
        # 1. Ground geometry of the seen boxes: foot point, metric height and width.
        gg = _ground_geometry(lay, seen, cam, self.max_range_m)
        geo, height, width, ratio = gg["ok"], gg["height"], gg["width"], gg["ratio"]
        # 2. Phone: yaw rate about up (rad/s) and the gait speed profile.
        rate = yaw_rate(imu)
        rate_bad = batch.valid & (np.abs(np.nan_to_num(rate)) > self.max_yaw_rate_rps)
        # A window whose typical (median) yaw rate is high: a person walks straight most of
        # the time, so this is a gyroscope in other units, not a person.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # rows without any rate
            typical = row_nanmedian(np.where(batch.valid, np.abs(rate), np.nan))
        rate_bad |= batch.valid & (typical > self.max_median_yaw_rate_rps)[:, None]
        rate_ok = np.isfinite(rate) & batch.valid & ~rate_bad
        if not rate_ok.any():
            return None
        rate_f = _fill_rows(rate, tt, rate_ok, edge="zero")
        rate_f = np.where(np.isfinite(rate_f) & batch.valid, rate_f, 0.0)
        psi = _cumtrapz(rate_f, tt)  # (B, T) radians, 0 at frame 0
        speed_prof = np.ones(batch.shape)
        if self.gait_speed:
            # The bounce of each step: vertical linear acceleration. The horizontal part is
            # left out: turning (v * yaw rate) and starting/stopping would read as faster.
            mag2 = vertical_acceleration(imu) ** 2
            dts = np.diff(tt, axis=1)
            dts = dts[dts > 0]
            dt = float(np.median(dts)) if dts.size else 0.1
            win = max(1, int(round(self.gait_window_s / dt)))
            trailing = np.sqrt(rolling_nanmean(mag2, win))
            centre = np.minimum(np.arange(mag2.shape[1]) + win // 2, mag2.shape[1] - 1)
            energy = trailing[:, centre]  # centred window (the last frames: shorter)
            e_ok = np.isfinite(energy) & batch.valid
            prof = np.maximum(energy - self.stand_energy_mps2, 0.0)
            prof = _fill_rows(prof, tt, e_ok, edge="hold")
            # Rows without gait data keep a constant profile.
            speed_prof = np.where(np.isfinite(prof), prof, 1.0)
        return {
            "seen": seen, "geo": geo, "g": gg["g"], "height": height, "width": width,
            "ratio": ratio, "rate_ok": rate_ok, "rate_bad": rate_bad, "psi": psi, "prof": speed_prof,
        }  # fmt: skip

    def _candidates(self, prof: F64, signs: tuple[float, ...]) -> tuple[list, F64]:
        """Yaw factors sg = sign * gain and speed profiles to try: (list of (sg, profile
        index)), and the profiles stacked (n_profiles, ...) (gait energy, flat)."""
        profiles = np.stack([prof, np.ones_like(prof)] if self.gait_speed else [prof])
        gains = [1.0] if all(s == 0 for s in signs) else list(self.yaw_gains)
        cands = [(s * g, k) for k in range(len(profiles)) for s in signs for g in gains]
        cands = list(dict.fromkeys(cands))  # sign 0 repeats for every gain
        return cands, profiles

    # ----------------------------------------------------------------------------- bridges
    def _bridges(
        self, batch: InfillBatch, st: dict, cam: CameraModel, out: F64, method: NDArray
    ) -> None:
        seen, tt = st["seen"], batch.times
        b, t = seen.shape
        prev, nxt = neighbours(seen)
        hidden = batch.valid & ~seen
        inner = hidden & (prev >= 0) & (nxt < t)
        if not inner.any():
            return
        # 1. One entry per gap: (row, a, b) with a, b the seen frames around it.
        key = np.unique((np.arange(b)[:, None] * t + prev)[inner])
        rows, a_idx = key // t, key % t
        b_idx = nxt[rows, a_idx + 1]
        t_a, t_b = tt[rows, a_idx], tt[rows, b_idx]
        dur = t_b - t_a
        # 2. Local segments a0..b1 (the fit baselines around the gap) as (G, L) arrays.
        r2 = rows[:, None]
        valid_t = np.where(batch.valid, tt, np.inf)
        a0 = np.argmax(valid_t[rows] >= (t_a - self.fit_baseline_s - 1e-9)[:, None], axis=1)
        b1 = (
            t
            - 1
            - np.argmax(
                (
                    np.where(batch.valid, tt, -np.inf)[rows]
                    <= (t_b + self.fit_baseline_s + 1e-9)[:, None]
                )[:, ::-1],
                axis=1,
            )
        )
        seg_len = int((b1 - a0).max()) + 1
        idx = np.minimum(a0[:, None] + np.arange(seg_len), b1[:, None])  # (G, L)
        ts = tt[r2, idx] - t_a[:, None]  # seconds from a
        use = st["geo"][r2, idx] & (np.arange(seg_len)[None] <= (b1 - a0)[:, None])
        before = use & (idx <= a_idx[:, None])
        after = use & (idx >= b_idx[:, None])
        n_b, n_a = before.sum(1), after.sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            weight = before / np.maximum(n_b, 1)[:, None] + after / np.maximum(n_a, 1)[:, None]
            t_from = np.where(before, -ts, ts - dur[:, None])  # seconds from the gap's end
        g_seen = np.where(use, st["g"][r2, idx], 0.0)
        in_gap = (idx > a_idx[:, None]) & (idx < b_idx[:, None])
        in_ab = (idx >= a_idx[:, None]) & (idx <= b_idx[:, None])
        psi = st["psi"][r2, idx]
        psi = psi - psi[:, :1]
        # 3. Phone checks.
        missing = np.where(in_gap, ~st["rate_ok"][r2, idx], False).sum(axis=1)
        phone_ok = missing / np.maximum(in_gap.sum(axis=1), 1) <= self.max_missing_frac
        phone_ok &= ~st["rate_bad"][r2, idx].any(axis=1)  # implausible rates: wrong units?
        psi_in = np.where(in_ab, psi, np.nan)
        phone_ok &= np.nanmax(psi_in, axis=1) - np.nanmin(psi_in, axis=1) <= self.max_turn_rad
        ok = phone_ok & (n_b >= 1) & (n_a >= 1) & (n_b + n_a >= self.min_fit_frames)
        ok &= st["geo"][rows, a_idx] & st["geo"][rows, b_idx]
        ok &= (dur >= self.min_gap_s) & (dur <= self.max_gap_s)
        if not ok.any():
            return
        # 4. Fit G = G0 + c P for every candidate (sign, gain, profile), two ways: least
        # squares over both sides, and the exact closure through the boundary boxes,
        # c = (G_b - G_a) / (P_b - P_a). The one with the lowest side residual wins: the
        # closure with exact boxes, least squares with noisy ones. The straight line too.
        cands, profiles = self._candidates(st["prof"][r2, idx], (1.0, -1.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            prof_n = profiles / profiles.mean(axis=2, keepdims=True)  # mean 1: s in m/s
        prof_n = np.where(np.isfinite(prof_n), prof_n, 1.0)
        shape = np.stack([_cumtrapz(prof_n[k] * np.exp(1j * sg * psi), ts) for sg, k in cands])
        shape = np.concatenate([shape, ts.astype(complex)[None]])  # last: P = t, the line
        g_ = np.arange(len(rows))
        la, lb = a_idx - a0, b_idx - a0  # local indices of the boundary frames
        g0_l, c_l, rms_l = _fit(shape, g_seen[None], weight[None])
        p_a, p_b = shape[:, g_, la], shape[:, g_, lb]
        with np.errstate(invalid="ignore", divide="ignore"):  # P_b = P_a: no closure
            c_x = (g_seen[g_, lb] - g_seen[g_, la])[None] / (p_b - p_a)
            g0_x = g_seen[g_, la][None] - c_x * p_a
            res_x = g_seen[None] - (g0_x[..., None] + c_x[..., None] * shape)
            rms_x = np.sqrt((weight[None] * np.abs(res_x) ** 2).sum(-1) / weight.sum(-1)[None])
        g0 = np.concatenate([g0_l, g0_x])
        c = np.concatenate([c_l, c_x])
        rms = np.concatenate([rms_l, rms_x])
        n_k = len(cands) + 1
        is_line = (np.arange(2 * n_k) % n_k) == n_k - 1
        prof_k = [k for _, k in cands] + [0]
        with np.errstate(invalid="ignore"):
            peak = np.stack([np.where(in_ab, prof_n[k], 0.0).max(1) for k in prof_k] * 2)
            vmax = np.abs(c) * np.where(is_line[:, None], 1.0, peak)
        rms = np.where(vmax <= self.max_speed_mps, rms, np.inf)
        rms = np.where(np.isfinite(rms), rms, np.inf)
        rms_line = rms[is_line].min(axis=0)
        phone_rms = np.where(is_line[:, None], np.inf, rms)
        best = np.argmin(phone_rms, axis=0)  # (G,)
        rms_best = phone_rms[best, g_]
        rel, abs_m = self.fit_margin
        ok &= np.isfinite(rms_best) & (rms_best <= (1.0 + rel) * rms_line + abs_m)
        if not ok.any():
            return
        shape = np.concatenate([shape, shape])
        with np.errstate(invalid="ignore", divide="ignore"):
            end = np.exp(-np.maximum(t_from, 0.0) / max(self.end_decay_s, 1e-9))
            w = np.clip(ts / dur[:, None], 0.0, 1.0)

        def path_of(k: NDArray[np.int64]) -> NDArray:
            """5. The fitted path of candidate k per gap, plus each side's residual near the
            gap (weights exp(-|t - t_boundary| / end_decay_s): about the boundary box's own
            with exact boxes, an average with noisy ones) blended linearly across it."""
            fit = g0[k, g_][:, None] + c[k, g_][:, None] * shape[k, g_]
            res = np.where(use, g_seen - fit, 0.0)
            eb, ea = end * before, end * after
            with np.errstate(invalid="ignore", divide="ignore"):
                r_b = (res * eb).sum(1) / np.maximum(eb.sum(1), 1e-12)
                r_a = (res * ea).sum(1) / np.maximum(ea.sum(1), 1e-12)
            return fit + (1.0 - w) * r_b[:, None] + w * r_a[:, None]

        path = path_of(best)
        # The residual must also be what box noise explains: the noise is estimated from the
        # second differences of consecutive seen positions, E|d2|^2 = 6 E|noise|^2 (smooth
        # walking adds little at frame rate). A path that is merely less wrong than a line
        # (a gain or axis error on a turning person) leaves more.
        trip = use[:, 1:-1] & use[:, :-2] & use[:, 2:]
        d2 = g_seen[:, 2:] - 2.0 * g_seen[:, 1:-1] + g_seen[:, :-2]
        with np.errstate(invalid="ignore", divide="ignore"):
            noise = np.sqrt((np.abs(d2) ** 2 * trip).sum(1) / np.maximum(trip.sum(1), 1) / 6.0)
        factor, floor = self.noise_margin
        ok &= (trip.sum(1) < 3) | (rms_best <= factor * noise + floor)

        # Metric size and depth ratio: median of each side, interpolated in time.
        def side_lerp(name: str) -> F64:
            v = st[name][r2, idx]
            vb = row_nanmedian(np.where(before, v, np.nan))[:, None]
            va = row_nanmedian(np.where(after, v, np.nan))[:, None]
            return vb + w * (va - vb)

        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN medians of failed gaps
            size = [side_lerp(n) for n in ("height", "width", "ratio")]
        boxes = self._project(path.real, path.imag, *size, cam)
        ok &= (np.isfinite(boxes).all(axis=-1) | ~in_gap).all(axis=1)
        sel = in_gap & ok[:, None]
        if not sel.any():
            return
        rr, cc = np.broadcast_to(r2, idx.shape)[sel], idx[sel]
        out[rr, cc] = boxes[sel]
        method[rr, cc] = BRIDGE

    def _project(
        self, px: F64, pz: F64, height: F64, width: F64, ratio: F64, cam: CameraModel
    ) -> F64:
        """Ground positions + metric size -> (..., 5) layouts [cx, cy, w, h, depth]."""
        u, v_foot, _ = ground_to_image(px, pz, np.zeros_like(px), cam)
        _, v_head, _ = ground_to_image(px, pz, height, cam)
        _, _, zmid = ground_to_image(px, pz, height / 2.0, cam)
        h = v_foot - v_head
        w = width * cam.fx / zmid
        lay = np.stack([u, v_foot - h / 2.0, w, h, zmid * ratio], -1)
        lay[~(h > 0)] = np.nan
        return lay

    # ------------------------------------------------------------------------ extrapolation
    def _extrapolate(
        self,
        batch: InfillBatch,
        st: dict,
        cam: CameraModel,
        out: F64,
        method: NDArray,
        *,
        reverse: bool,
    ) -> None:
        """Dead reckoning past the last seen frame (reverse: before the first, in mirrored
        time: the heading of each frame turns by psi whichever way time runs, mirrored motion
        only adds pi to every heading, which the fit absorbs; so psi is flipped, not negated)."""
        flip = (lambda x: x[:, ::-1]) if reverse else (lambda x: x)
        seen, valid, geo = flip(st["seen"]), flip(batch.valid), flip(st["geo"])
        tt = -flip(batch.times) if reverse else batch.times
        psi, prof, g_all = flip(st["psi"]), flip(st["prof"]), flip(st["g"])
        b, t = seen.shape
        idx = np.arange(t)[None]
        last = np.where(seen, idx, -1).max(axis=1)
        phone_ok = st["rate_ok"].any(axis=1) & ~st["rate_bad"].any(axis=1)
        rows = np.flatnonzero((last >= 0) & (last < t - 1) & phone_ok)
        if not len(rows):
            return
        la = last[rows]
        t_l = tt[rows, la]
        ahead = valid[rows] & (idx > la[:, None]) & ~seen[rows]
        ahead &= (tt[rows] - t_l[:, None]) <= self.max_extrapolate_s + 1e-9
        if not ahead.any():
            return
        ts = np.where(valid[rows], tt[rows] - t_l[:, None], 0.0)  # seconds from the last seen
        use = geo[rows] & (idx <= la[:, None])
        recent = use & (ts >= -self.fit_baseline_s - 1e-9)
        n_rec = recent.sum(1)
        # The latest frames count most: w = exp(t / tail_decay_s) (t <= 0 before the end).
        w_rec = recent * np.exp(np.minimum(ts, 0.0) / max(self.tail_decay_s, 1e-9))
        psi_r = psi[rows] - psi[rows, la][:, None]
        sign = self._history_sign(psi_r, prof[rows], ts, g_all[rows], use)
        # Fit G = G0 + c P over the recent frames, with the calibrated sign (0: no yaw), for
        # the gait and the flat profile.
        shapes, fits = [], []
        profiles = [prof[rows]] + ([np.ones_like(psi_r)] if self.gait_speed else [])
        for p in profiles:
            with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # rows without recent frames
                pn = p / np.nanmean(np.where(recent, p, np.nan), axis=1, keepdims=True)
            pn = np.where(np.isfinite(pn), pn, 1.0)
            shape = _cumtrapz(pn * np.exp(1j * sign[:, None] * psi_r), ts)
            g0, c, rms = _fit(shape, np.where(recent, g_all[rows], 0.0), w_rec)
            shapes.append((shape, pn))
            fits.append((g0, c, rms))
        rms_all = np.stack([f[2] for f in fits])
        pick = np.argmin(np.where(np.isfinite(rms_all), rms_all, np.inf), axis=0)
        r_ = np.arange(len(rows))
        shape = np.stack([s[0] for s in shapes])[pick, r_]
        pn = np.stack([s[1] for s in shapes])[pick, r_]
        g0 = np.stack([f[0] for f in fits])[pick, r_]
        c = np.stack([f[1] for f in fits])[pick, r_]
        # Velocity along the fitted path, its speed capped: at most twice the recent mean
        # speed + 0.5 m/s and max_speed_mps (a profile near 0 in the history must not blow
        # the speed up after it).
        span = np.maximum(-np.min(np.where(recent, ts, 0.0), axis=1), 1e-9)
        g_first = np.take_along_axis(g_all[rows], np.argmax(recent, axis=1)[:, None], axis=1)[:, 0]
        v_mean = np.abs(g_all[rows, la] - g_first) / span
        cap = np.minimum(2.0 * v_mean + 0.5, self.max_speed_mps)
        d_shape = np.diff(shape, axis=1)
        dts = np.diff(ts, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            vel = c[:, None] * d_shape / np.where(dts > 0, dts, 1.0)
            speed = np.abs(vel)
            vel = np.where(speed > cap[:, None], vel * cap[:, None] / np.maximum(speed, 1e-12), vel)
        step = np.where(idx[:, 1:] > la[:, None], vel * dts, 0.0)
        start = g0 + c * shape[r_, la]
        res_l = g_all[rows, la] - start  # continue from the last seen box
        path = (
            start[:, None]
            + res_l[:, None]
            + np.concatenate([np.zeros((len(rows), 1), complex), np.cumsum(step, axis=1)], axis=1)
        )
        # Metric size and depth ratio held at their medians over the recent frames.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # rows without recent frames
            size = [
                np.broadcast_to(
                    row_nanmedian(np.where(recent, flip(st[n])[rows], np.nan))[:, None],
                    path.shape,
                )
                for n in ("height", "width", "ratio")
            ]
        boxes = self._project(path.real, path.imag, *size, cam)
        ok = (n_rec >= max(3, self.min_fit_frames - 1)) & geo[rows, la] & np.isfinite(c)
        sel = ahead & ok[:, None] & np.isfinite(boxes).all(-1)
        if not sel.any():
            return
        _put(out, method, rows, idx, sel, boxes, t if reverse else None, EXTRAPOLATE)

    def _history_sign(self, psi: F64, prof: F64, ts: F64, g: NDArray, use: B8) -> F64:
        """Yaw sign per row from the window's whole seen history: the path G0 + c P fitted
        with sign +1, -1 and 0 (no yaw); a signed fit that leaves at most 0.7 times the
        residual of the unsigned one wins where the phone turned by
        `min_turn_for_sign_rad` over the history; else `uncalibrated_yaw_sign`.
        (R, T) arrays -> (R,)."""
        sign = np.full(len(psi), float(self.uncalibrated_yaw_sign))
        seen_psi = np.where(use, psi, -np.inf)
        span = seen_psi.max(axis=1) + np.where(use, -psi, -np.inf).max(axis=1)  # max - min
        turned = (span >= self.min_turn_for_sign_rad) & (use.sum(1) >= self.min_fit_frames)
        if not turned.any():
            return sign
        k = np.flatnonzero(turned)
        pn = prof[k] if self.gait_speed else np.ones_like(psi[k])
        with np.errstate(invalid="ignore", divide="ignore"):
            pn = pn / (pn * use[k]).sum(1, keepdims=True) * use[k].sum(1, keepdims=True)
        pn = np.where(np.isfinite(pn), pn, 1.0)
        shapes = np.stack(
            [_cumtrapz(pn * np.exp(1j * s * psi[k]), ts[k]) for s in (1.0, -1.0, 0.0)]
        )
        _, _, rms = _fit(shapes, np.where(use[k], g[k], 0.0)[None], use[k].astype(float)[None])
        best = np.argmin(rms[:2], axis=0)
        clear = rms[best, np.arange(len(k))] <= 0.7 * rms[2]
        sign[k[clear]] = np.where(best[clear] == 0, 1.0, -1.0)
        return sign

    # ------------------------------------------------------------------------------ spread
    def _spread(self, out: F64, method: NDArray, eff: F64) -> F64:
        rate = np.select(
            [method == BRIDGE, method == EXTRAPOLATE, method == LINEAR, method == HEADING],
            [*self.spread_mps, self.heading_spread_mps],
            default=np.nan,
        )
        sigma_m = rate * eff
        h, w, depth = out[..., 3], out[..., 2], out[..., 4]
        px_per_m = h / self.person_height_m
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(
                np.isfinite(depth) & (depth > 0),
                sigma_m / depth,
                0.25 * sigma_m * px_per_m / np.maximum(h, 1e-9),
            )
        spread = np.stack([sigma_m * px_per_m, sigma_m * px_per_m, w * rel, h * rel, sigma_m], -1)
        spread[method == SEEN] = 0.0
        spread[method == NONE] = np.nan
        return spread


def _ground_geometry(lay: F64, seen: B8, cam: CameraModel, max_range_m: float) -> dict:
    """Ground geometry of boxes (B, T, 5): foot positions g (B, T) complex x + i z metres,
    metric height and width, measured/geometric depth ratio, and ok (B, T): seen with all of
    them known, within `max_range_m`."""
    foot_v = lay[..., 1] + lay[..., 3] / 2.0
    gx, gz, _ = foot_to_ground(lay[..., 0], foot_v, cam)
    height = height_above_ground(lay[..., 1] - lay[..., 3] / 2.0, gz, cam)
    _, _, zmid = ground_to_image(gx, gz, height / 2.0, cam)
    width = lay[..., 2] * zmid / cam.fx
    ok = seen & np.isfinite(gx) & np.isfinite(gz) & np.isfinite(zmid) & (height > 0)
    ok &= np.hypot(gx, gz) <= max_range_m
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.isfinite(lay[..., 4]) & (lay[..., 4] > 0), lay[..., 4] / zmid, 1.0)
    return {"g": gx + 1j * gz, "height": height, "width": width, "ratio": ratio, "ok": ok}


def _fit(shape: NDArray, g: NDArray, weight: F64) -> tuple[NDArray, NDArray, F64]:
    """Weighted complex least squares g ~ g0 + c * shape along the last axis (batched).

    The closed form of the similarity fit: c = sum w conj(P - Pm)(G - Gm) / sum w |P - Pm|^2
    (c = s exp(i theta0): speed scale and initial heading), g0 = Gm - c Pm.

    Args:
        shape: (..., L) complex path shapes P; g: (..., L) complex ground positions (metres,
            x + i z); weight: (..., L) >= 0 (0: not used).
    Returns:
        g0 (...) complex, c (...) complex, rms (...) metres (weighted RMS residual); NaN
        where the weights are all 0 or the shape does not move.
    """
    w = np.broadcast_to(weight, np.broadcast_shapes(shape.shape, g.shape, np.shape(weight)))
    sw = w.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        pm = (w * shape).sum(-1) / sw
        gm = (w * g).sum(-1) / sw
        dp = shape - pm[..., None]
        den = (w * np.abs(dp) ** 2).sum(-1)
        c = np.where(den > 1e-12, (w * np.conj(dp) * (g - gm[..., None])).sum(-1) / den, np.nan)
        g0 = gm - c * pm
        res = g - (g0[..., None] + c[..., None] * shape)
        rms = np.sqrt((w * np.abs(res) ** 2).sum(-1) / sw)
    return g0, c, rms


def _seconds_from_seen(times: F64, seen: B8) -> F64:
    """Effective seconds from the seen frames, (B, T): (t - t_a)(t_b - t)/(t_b - t_a) between
    two seen frames a, b (the bridge's spread profile), |t - t_end| past the ends, 0 where
    there is no seen frame."""
    _, t = seen.shape
    prev, nxt = neighbours(seen)
    has_p, has_n = prev >= 0, nxt < t
    tp = np.take_along_axis(times, np.clip(prev, 0, t - 1), axis=1)
    tn = np.take_along_axis(times, np.clip(nxt, 0, t - 1), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        both = np.where(tn > tp, (times - tp) * (tn - times) / (tn - tp), 0.0)
    one = np.abs(np.where(has_p, times - tp, tn - times))
    return np.where(has_p & has_n, both, np.where(has_p | has_n, one, 0.0))

"""Trained predictors behind the one `Infiller` interface (trackfuse.fill.base).

`PredictorInfiller` wraps any checkpoint: LTrajDiff and MID are sampled with DDIM (default 5
steps) or DDPM through `LTrajDiff.sample` (which adds the residual base back when the
checkpoint's config has `residual` on), the regression baselines run one forward pass. All windows of a call go through
the network together (in chunks of `batch_size`), never one window at a time.

Behaviour at the edges (documented, tested):
- a window with no seen frame: NaN layouts (no anchor) for models with the visual input;
  the "w/o visual" ablation predicts it from the phone alone;
- a frame is "seen" for the model only when `mask` and `valid` are True and its layout is finite
  (a seen box with NaN depth conditions nothing; its box is kept in the output, its depth is
  predicted);
- `phone` None: every reading counts as missing (normalised 0); a phone array with all 22
  PHONE_CHANNELS is narrowed to the checkpoint's channel set; any other channel count raises;
- windows shorter than the model's T are padded with hidden frames and cropped back; longer
  ones raise ValueError (cut them into windows of T frames);
- another frame rate (median interval off the checkpoint's by more than RATE_TOLERANCE, 5 %:
  12.5 Hz is not 10 Hz): each window is put on the model's time grid (`_to_grid`: a grid
  frame on or between two seen input frames is seen, its layout linear in time; phone
  features averaged over the input frames nearest each grid frame, interpolated where none
  is), filled there and interpolated back onto its own times; a window spanning more than
  the model's (T - 1) / rate seconds raises ValueError (`SpanWindowInfiller` with
  `frame_rate_hz` cuts tracks into windows of that many seconds).
Seen frames come back exactly as given; spread (samples > 1) is the per-frame standard
deviation over the samples (0 on seen frames).

PDR base (checkpoints with `base_kind="pdr"`): the residual base is the phone-dead-reckoning
fill of the window (trackfuse.predictor.pdr_base), which needs the scene's camera (`camera`)
and the phone's IMU channels; without a camera the internal base is used (a warning, once per
filler), without a phone or with a window the filler cannot serve, per window / frame.
`fill_with_cameras` takes one camera per window (windows of several scenes in one call).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from trackfuse.channels import BEARING_CHANNELS, BEARING_PHONE_CHANNELS, PHONE_CHANNELS
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.predictor.checkpoint import Checkpoint, load_checkpoint
from trackfuse.predictor.pdr_base import PDR_COMPONENTS, full_phone, pdr_base_raw, to_model_space
from trackfuse.predictor.scheduler import DDIMScheduler, DDPMScheduler

#: relative difference of the median frame interval from the model's beyond which windows
#: are resampled onto the model's rate (jitter and 29.97 vs 30 Hz stay below it; 12.5 or
#: 9 Hz, fed as 10 Hz, would scale every velocity the model sees by 20-25 %)
RATE_TOLERANCE = 0.05
_EPS = 1e-6


def _to_grid(
    batch: InfillBatch, rate_hz: float, base: np.ndarray | None = None
) -> tuple[InfillBatch, np.ndarray | None, np.ndarray, np.ndarray]:
    """Windows of any frame rate on a `rate_hz` grid from each window's first valid frame.

    A grid frame on an input frame takes it; one between two input frames is seen only when
    both are (the person was seen across it; its layout linear in time), else hidden (to
    fill). Phone features: the mean of the finite values of the input frames nearest to the
    grid frame (several when the input is faster), else linear between the two input frames
    around it (the nearer one where only one is finite). `base` (B, T, 5) is put on the
    grid like the layouts wherever it is finite. Grid frames run to the first one at or
    after the window's last input frame, so every input frame lies between two.

    Returns:
        (grid batch (B, G, ...), grid base or None, u (B, T) input frames' positions on the
        grid in grid frames (NaN where invalid), n_cells (B,) grid frames per window).
    """
    b, t = batch.shape
    dt = 1.0 / float(rate_hz)
    seen = batch.mask & batch.valid & np.isfinite(batch.layouts).all(axis=2)
    u_all = np.full((b, t), np.nan)
    n_cells = np.zeros(b, np.int64)
    for i in range(b):
        v = np.flatnonzero(batch.valid[i])
        if len(v) == 0:
            continue
        u = (batch.times[i, v] - batch.times[i, v[0]]) / dt
        near = np.rint(u)
        u = np.where(np.abs(u - near) <= _EPS, near, u)
        u_all[i, v] = u
        n_cells[i] = int(np.ceil(u.max() - _EPS)) + 1
    g = max(1, int(n_cells.max(initial=0)))
    n_ch = batch.phone.shape[2] if batch.phone is not None else 0
    g_lay = np.full((b, g, 5), np.nan)
    g_seen = np.zeros((b, g), bool)
    g_valid = np.zeros((b, g), bool)
    g_times = np.zeros((b, g))
    g_phone = np.full((b, g, n_ch), np.nan) if n_ch else None
    g_base = None if base is None else np.full((b, g, 5), np.nan)
    for i in range(b):
        v = np.flatnonzero(batch.valid[i])
        n = int(n_cells[i])
        g_times[i] = batch.times[i, v[0]] + dt * np.arange(g) if len(v) else 0.0
        if n == 0:
            continue
        u = u_all[i, v]
        order = np.argsort(u, kind="stable")
        v, u = v[order], u[order]
        k = np.arange(n, dtype=np.float64)
        a = np.clip(np.searchsorted(u, k + _EPS, side="right") - 1, 0, len(v) - 1)
        c = np.minimum(a + 1, len(v) - 1)
        exact = np.abs(u[a] - k) <= _EPS
        span = u[c] - u[a]
        w = np.where(span > 0, np.clip((k - u[a]) / np.where(span > 0, span, 1.0), 0, 1), 0.0)
        inside = k <= u[-1] + _EPS
        sa, sc = seen[i, v[a]], seen[i, v[c]]
        cell_seen = np.where(exact, sa, sa & sc & inside)
        g_seen[i, :n] = cell_seen
        g_valid[i, :n] = True
        lay = _lerp(batch.layouts[i, v[a]], batch.layouts[i, v[c]], w, exact)
        g_lay[i, :n] = np.where(cell_seen[:, None], lay, np.nan)
        if g_base is not None:
            g_base[i, :n] = _lerp(base[i, v[a]], base[i, v[c]], w, exact)  # type: ignore[index]
        if g_phone is not None:
            ph = batch.phone[i, v]  # type: ignore[index]
            cell = np.clip(np.floor(u + 0.5 + _EPS).astype(np.int64), 0, n - 1)
            fin = np.isfinite(ph)
            sums = np.zeros((n, n_ch))
            cnt = np.zeros((n, n_ch))
            np.add.at(sums, cell, np.where(fin, ph, 0.0))
            np.add.at(cnt, cell, fin)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(cnt > 0, sums / np.maximum(cnt, 1), np.nan)
            has = np.zeros(n, bool)
            has[cell] = True
            between = _lerp(ph[a], ph[c], w, exact)
            g_phone[i, :n] = np.where(has[:, None], mean, between)
    grid = InfillBatch(g_lay, g_seen, g_times, g_valid, g_phone, batch.image_size)
    return grid, g_base, u_all, n_cells


def _lerp(x: np.ndarray, y: np.ndarray, w: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """(N, C) rows from x to y at weights w (N,), x itself where `exact`; per component,
    where only one of the two is finite, that one."""
    ww = w[:, None]
    both = (1 - ww) * x + ww * y
    one = np.where(np.isfinite(x), x, y)
    out = np.where(np.isfinite(x) & np.isfinite(y), both, one)
    return np.where(exact[:, None], x, out)


def _from_grid(g: np.ndarray, u: np.ndarray, n_cells: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Grid values (B, G, C) back at the input frames' grid positions u (B, T): linear
    between the two grid frames around each (the finite one where only one is); NaN where
    invalid."""
    b, t = u.shape
    rows = np.arange(b)[:, None]
    top = np.maximum(n_cells - 1, 0)[:, None]
    uu = np.nan_to_num(u, nan=0.0)
    lo = np.clip(np.floor(uu + _EPS).astype(np.int64), 0, top)
    hi = np.minimum(lo + 1, top)
    w = np.clip(uu - lo, 0.0, 1.0)
    exact = w <= _EPS
    a, c = g[rows, lo], g[rows, hi]
    ww = w[..., None]
    both = (1 - ww) * a + ww * c
    one = np.where(np.isfinite(a), a, c)
    out = np.where(np.isfinite(a) & np.isfinite(c), both, one)
    out = np.where(exact[..., None], a, out)
    out[~valid] = np.nan
    return out


class PredictorInfiller(Infiller):
    """Fill gaps with a trained predictor checkpoint.

    Args:
        checkpoint: a loaded Checkpoint, or a path (None: the shipped LTrajDiff weights).
        sampler: "ddim" or "ddpm" (diffusion models only).
        steps: DDIM steps. Default 5: with the shipped (residual over the PDR base,
            y_0-predicting) checkpoint fewer steps were both faster and more accurate; more
            steps cost time linearly and add sample variance (measured: docs/results.md).
        samples: samples per window; > 1 gives their mean and the per-frame spread.
        eta: DDIM noise (0: deterministic).
        write_back: write the seen frames back after every reverse step (inpainting).
        seed: the sampler's noise seed (the same seed gives the same layouts).
        batch_size: windows per forward pass (times `samples`).
        threads: torch threads while filling (default 1: small batches gain nothing from more,
            and oversubscribed cores make them slower; 0 leaves torch's setting).
        camera: the scene's `trackfuse.io.datasets.CameraModel` (camera.json, with height_m and
            pitch_deg), for checkpoints whose residual base is the PDR fill (`base_kind`
            "pdr"); None: such a checkpoint uses its internal base (and warns once). Ignored
            by other checkpoints.
        x_T: start of the reverse process, "noise" (sampling) or "zero" (x_T = 0 and no
            write-back noise: deterministic with DDIM eta 0, an approximation of the
            conditional mean, which is what MSE rewards; `sample_loop`); "auto" (default):
            "zero" for one sample, "noise" for several (whose mean and spread need the
            noise). One sample from zero is more accurate than one from noise; the mean of
            several noise samples is about as accurate as zero (measured: docs/results.md).
    """

    def __init__(
        self,
        checkpoint: Checkpoint | str | Path | None = None,
        *,
        sampler: str = "ddim",
        steps: int = 5,
        samples: int = 1,
        eta: float = 0.0,
        write_back: bool = True,
        seed: int = 0,
        batch_size: int = 256,
        device: str = "cpu",
        threads: int = 1,
        camera: object | None = None,
        x_T: str = "auto",
    ) -> None:
        ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        if sampler not in ("ddim", "ddpm"):
            raise ValueError(f"sampler must be 'ddim' or 'ddpm', got {sampler!r}")
        self.ckpt = ckpt
        self.model = ckpt.model.to(device).eval()
        self.norm = ckpt.normalizer
        self.cfg = ckpt.config
        self.device = torch.device(device)
        self.name = ckpt.name
        self.samples, self.seed, self.batch_size, self.threads = samples, seed, batch_size, threads
        self.write_back = write_back
        if x_T not in ("auto", "noise", "zero"):
            raise ValueError(f"x_T must be 'auto', 'noise' or 'zero', got {x_T!r}")
        if x_T == "auto":
            x_T = "zero" if samples == 1 else "noise"
        self.camera, self.x_T = camera, x_T
        self.pdr_base = bool(getattr(self.model, "pdr_base", False))
        self._warned_camera = False
        self._cameras: Sequence | None = None  # per window, set by fill_with_cameras
        self._given_base: np.ndarray | None = None  # (B, T, 5) raw, set by fill_with_base
        self.diffusion = getattr(self.model, "kind", "") == "diffusion"
        if self.diffusion:
            k = self.cfg.diffusion_steps
            if sampler == "ddpm":
                self.scheduler: DDPMScheduler = DDPMScheduler(
                    k, schedule=self.cfg.schedule, prediction_type=self.cfg.prediction_type
                )
            else:
                self.scheduler = DDIMScheduler(
                    k, schedule=self.cfg.schedule, eta=eta, prediction_type=self.cfg.prediction_type
                )
                self.scheduler.set_timesteps(steps)

    # ------------------------------------------------------------------------- checks
    def _phone(self, batch: InfillBatch, t_model: int) -> np.ndarray:
        """The checkpoint's phone channels of `batch`, padded to t_model frames: a batch with
        exactly the checkpoint's C channels is taken as it is; one with the 22 PHONE_CHANNELS
        or the 24 BEARING_PHONE_CHANNELS is selected by name (a bearing channel the batch does
        not have is NaN: no calibration)."""
        b, t = batch.shape
        c = len(self.norm.channels)
        if batch.phone is None:
            phone = np.full((b, t, c), np.nan)
        elif batch.phone.shape[2] == c:
            phone = batch.phone
        elif batch.phone.shape[2] in (len(PHONE_CHANNELS), len(BEARING_PHONE_CHANNELS)):
            names = BEARING_PHONE_CHANNELS[: batch.phone.shape[2]]
            missing = [ch for ch in self.norm.channels if ch not in names]
            if any(ch not in BEARING_CHANNELS for ch in missing):
                raise ValueError(f"phone lacks channels {missing} of this checkpoint ({self.name})")
            cols = [names.index(ch) if ch in names else -1 for ch in self.norm.channels]
            phone = batch.phone[:, :, [max(j, 0) for j in cols]].copy()
            phone[:, :, [i for i, j in enumerate(cols) if j < 0]] = np.nan
        else:
            raise ValueError(
                f"phone has {batch.phone.shape[2]} channels; this checkpoint ({self.name}) was "
                f"trained on {c}: {self.norm.channels} (or give all {len(PHONE_CHANNELS)} "
                f"PHONE_CHANNELS, or the {len(BEARING_PHONE_CHANNELS)} BEARING_PHONE_CHANNELS)"
            )
        return np.pad(phone, ((0, 0), (0, t_model - t), (0, 0)), constant_values=np.nan)

    def _rate_matches(self, batch: InfillBatch) -> bool:
        """True when the median frame interval is within RATE_TOLERANCE of the model's."""
        dt = np.diff(np.where(batch.valid, batch.times, np.nan), axis=1)
        dt = dt[np.isfinite(dt) & (dt > 0)]
        if len(dt) == 0:
            return True
        model_dt = 1.0 / self.ckpt.window.frame_rate_hz
        return abs(float(np.median(dt)) - model_dt) <= RATE_TOLERANCE * model_dt

    def _fill_resampled(self, batch: InfillBatch, base: np.ndarray | None = None) -> InfillResult:
        """Fill windows at another frame rate: put each window on the model's time grid
        (`_to_grid`), fill there (with `base` put on the grid too), and interpolate the grid
        back onto the input times (linear in time)."""
        grid, g_base, u, n_cells = _to_grid(batch, self.ckpt.window.frame_rate_hz, base)
        if grid.shape[1] > self.cfg.length:
            rate = self.ckpt.window.frame_rate_hz
            raise ValueError(
                f"windows span {grid.shape[1]} frames at the model's {rate:g} Hz "
                f"({(grid.shape[1] - 1) / rate:.2f} s), more than its {self.cfg.length} "
                f"({(self.cfg.length - 1) / rate:.2f} s); cut them (SpanWindowInfiller with "
                "frame_rate_hz cuts tracks into windows of that many seconds)"
            )
        if g_base is not None:
            self._given_base = g_base
        try:
            res = self.fill(grid)
        finally:
            self._given_base = None
        out = _from_grid(np.asarray(res.layouts, np.float64), u, n_cells, batch.valid)
        keep = batch.mask[..., None] & np.isfinite(batch.layouts)
        out = np.where(keep, batch.layouts, out)
        out[~batch.valid] = np.nan
        spread = None
        if res.spread is not None:
            sp = _from_grid(np.asarray(res.spread, np.float64), u, n_cells, batch.valid)
            spread = np.where(keep, 0.0, sp)
            spread[~batch.valid] = np.nan
        return InfillResult(out, spread)

    # ------------------------------------------------------------------------- filling
    def fill_with_cameras(self, batch: InfillBatch, cameras: Sequence) -> InfillResult:
        """`fill` with one camera per window (None: none), e.g. windows of several scenes."""
        if len(cameras) != batch.shape[0]:
            raise ValueError(f"{len(cameras)} cameras for {batch.shape[0]} windows")
        self._cameras = list(cameras)
        try:
            return self.fill(batch)
        finally:
            self._cameras = None

    def fill_with_base(self, batch: InfillBatch, base: np.ndarray) -> InfillResult:
        """`fill` with the PDR base taken from `base` (B, T, 5) raw layouts (pixels / metres)
        where it is finite, e.g. the phone-dead-reckoning fill of the whole track, which
        sees more seen frames around a gap than the window does; the window's own PDR
        fill elsewhere. Only the PDR components (cx, cy, h) are read, and only by PDR-base
        checkpoints (otherwise this is `fill`); windows at another frame rate get the base
        put on the model's grid with them."""
        base = np.asarray(base, np.float64)
        if base.shape != batch.layouts.shape:
            raise ValueError(f"base of shape {base.shape} for windows of {batch.layouts.shape}")
        if not self._rate_matches(batch):
            return self._fill_resampled(batch, base)
        self._given_base = base
        try:
            return self.fill(batch)
        finally:
            self._given_base = None

    def _base_raw(self, batch: InfillBatch, seen: np.ndarray, t_model: int) -> np.ndarray | None:
        """(B, T_model, 5) raw PDR base (NaN where unavailable), or None (not a PDR-base
        checkpoint, no camera, no IMU channel)."""
        if not (self.pdr_base and self.diffusion):
            return None
        cams = self._cameras if self._cameras is not None else [self.camera] * batch.shape[0]
        if all(c is None for c in cams):
            if not self._warned_camera:
                warnings.warn(
                    f"{self.name} checkpoint {self.ckpt.path}: its residual base is the PDR fill "
                    "(base_kind 'pdr'), which needs the scene's camera; none given, so the "
                    "internal (linear / velocity) base is used",
                    stacklevel=4,
                )
                self._warned_camera = True
            return None
        if batch.phone is None:
            return None
        # the base reads the bearing only where the checkpoint learned with it (its channels)
        phone = full_phone(self._phone(batch, batch.shape[1]), self.norm.channels)
        if phone is None:
            return None
        raw = pdr_base_raw(batch.layouts, seen, batch.times, phone, cams, valid=batch.valid,
                           image_size=batch.image_size)  # fmt: skip
        if self._given_base is not None:
            comp = list(PDR_COMPONENTS)
            given = self._given_base[..., comp]
            ok = np.isfinite(given) & ~seen[..., None] & batch.valid[..., None]
            raw[..., comp] = np.where(ok, given, raw[..., comp])
        return np.pad(raw, ((0, 0), (0, t_model - batch.shape[1]), (0, 0)),
                      constant_values=np.nan)  # fmt: skip

    @torch.inference_mode()
    def fill(self, batch: InfillBatch) -> InfillResult:
        b, t = batch.shape
        t_model = self.cfg.length
        if not self._rate_matches(batch):
            return self._fill_resampled(batch)
        if t > t_model:
            raise ValueError(
                f"windows of {t} frames are longer than the model's {t_model}; cut them"
            )
        finite = np.isfinite(batch.layouts).all(axis=2)
        seen = batch.mask & batch.valid & finite  # (B, T)
        lay = np.where(seen[..., None], batch.layouts, 0.0)
        pad = ((0, 0), (0, t_model - t))
        lay = np.pad(lay, (*pad, (0, 0)))
        seen_m = np.pad(seen, pad)
        phone = self._phone(batch, t_model)
        base = self._base_raw(batch, seen, t_model)
        mean = np.full((b, t_model, 5), np.nan)
        spread = np.zeros((b, t_model, 5)) if (self.samples > 1 and self.diffusion) else None
        old_threads = torch.get_num_threads()
        if self.threads:
            torch.set_num_threads(self.threads)
        try:
            gen = torch.Generator().manual_seed(self.seed)
            for i in range(0, b, self.batch_size):
                sl = slice(i, min(i + self.batch_size, b))
                m, s = self._fill_chunk(lay[sl], seen_m[sl], phone[sl], gen,
                                        None if base is None else base[sl])  # fmt: skip
                mean[sl] = m
                if spread is not None:
                    spread[sl] = s
        finally:
            torch.set_num_threads(old_threads)
        mean, spread = mean[:, :t], (spread[:, :t] if spread is not None else None)
        if self.cfg.use_visual:
            none = ~seen.any(axis=1)
            mean[none] = np.nan
            if spread is not None:
                spread[none] = np.nan
        # seen frames come back as given (finite components), padding frames NaN
        keep = batch.mask[..., None] & np.isfinite(batch.layouts)
        mean = np.where(keep, batch.layouts, mean)
        if spread is not None:
            spread = np.where(keep, 0.0, spread)
        mean[~batch.valid] = np.nan
        if spread is not None:
            spread[~batch.valid] = np.nan
        return InfillResult(mean, spread)

    def _fill_chunk(
        self,
        lay: np.ndarray,
        seen: np.ndarray,
        phone: np.ndarray,
        gen: torch.Generator,
        base_raw: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        dev = self.device
        lay_t = torch.as_tensor(lay, dtype=torch.float32, device=dev)
        mask = torch.as_tensor(seen, device=dev)
        ph = torch.as_tensor(phone, dtype=torch.float32, device=dev)
        prep = self.norm.prepare(lay_t, mask, ph, absolute=not self.cfg.use_visual)
        x = torch.nan_to_num(prep.x)
        n, t = mask.shape
        k = self.samples
        if self.diffusion:  # base + residual (or x itself), (n, k, T, 5)
            base = None if base_raw is None else to_model_space(self.norm, base_raw, prep.anchor)
            size = None if prep.absolute else self.model.size_factor(prep.anchor)
            y = self.model.sample(x, mask, prep.phone, self.scheduler, samples=k,
                                  write_back=self.write_back, generator=gen, base=base,
                                  x_T=self.x_T, size=size)  # fmt: skip
        else:
            y = self.model.predict(x, mask, prep.phone, context=prep.context,
                                   group=torch.zeros(n, dtype=torch.long, device=dev))[:, None]  # fmt: skip
        out = self.norm.output(y.mean(dim=1), prep)  # (n, T, 5) pixels / metres
        spread = None
        if k > 1 and y.shape[1] > 1:
            spread = self.norm.spread_from_model(y.std(dim=1), absolute=prep.absolute).cpu().numpy()
        out = out.cpu().numpy().astype(np.float64)
        out[..., 2:] = np.maximum(out[..., 2:], 1e-3)  # sizes and depth stay positive
        return out, spread


class LTrajDiffInfiller(PredictorInfiller):
    """The LTrajDiff filler (DDIM, 5 steps by default); refuses a checkpoint of another model."""

    name = "ltrajdiff"

    def __init__(self, checkpoint: Checkpoint | str | Path | None = None, **kwargs) -> None:  # noqa: ANN003
        super().__init__(checkpoint, **kwargs)
        if self.ckpt.name != "ltrajdiff":
            raise ValueError(
                f"{self.ckpt.path}: holds {self.ckpt.name!r}, not an LTrajDiff checkpoint"
            )

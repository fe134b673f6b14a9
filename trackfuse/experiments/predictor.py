"""`trackfuse experiments predictor`: the paper's protocol on the simulated corpus.

    trackfuse experiments predictor --out DIR [--quick] [--train D --val D --test D] [--vifi D]
                                    [--random-north] [--heading]
                                    [--ray [ADDRESS] [--ray-cpus-per-job N]]

Writes DIR/predictor.md (tables), DIR/predictor.json (every number), DIR/examples.png (example
predictions). Each trained model is cached as DIR/models/<model>-<variant>-seed<k>.pt and each
evaluation as DIR/results/<key>.json, so an interrupted protocol continues where it stopped
(an interrupted training resumes from its checkpoint) and can be completed across runs. With
--ray the trainings run first as Ray tasks, on a local Ray or a cluster
(trackfuse.experiments.cluster; pip install 'trackfuse[cluster]'), with the same results as
without it for the same seeds; the tables are then evaluated here.

Tables (metrics on the hidden frames of the test windows; the seen frames are returned as
given, so all-frame numbers add nothing):
1. random obstruction (RMS masks, r ~ U(0,1), fixed seed, the same masks for every model):
   every baseline and LTrajDiff, mean +- std over the training seeds; the references linear,
   Kalman and, where the test windows have cameras, PDR (phone dead reckoning,
   trackfuse.fill.pdr, with each scene's camera);
2. extremely short input: 10 of 50 and 1 of 50 frames seen (random positions, fixed seed);
3. module ablation (w/o RMS, MFM, TAM, LEM, and w/o residual: diffusion over x_0 itself;
   w/o PDR base: the residual over the internal base; w/o size scale);
4. modality ablation (w/o mobile, w/o visual);
5. sampler: DDPM with every training step against DDIM with 5/10/20/50 steps: accuracy and
   milliseconds per batch of 32 windows on this machine; and the time to fill all hidden
   spans of 32 tracks with the default filler.
Units: MSE-T is the mean over hidden frames of the squared error summed over the five layout
components, in pixels^2 for cx, cy, w, h and metres^2 for depth (trackfuse.metrics.trajectory
with no scaling); IoU-D unclamped, and clamped at 0.1 as the paper's code did.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from trackfuse.channels import BEARING_PHONE_CHANNELS
from trackfuse.experiments.cluster import (
    RaySettings,
    TrainingJob,
    require_ray,
    run_jobs_on_ray,
    run_training_job,
)
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.fill.classic import KalmanInfiller, LinearInfiller
from trackfuse.io.atomic import atomic_write_text
from trackfuse.metrics.trajectory import iou_d, mse_t
from trackfuse.predictor.checkpoint import DIFFUSION_MODELS, load_checkpoint, read_payload
from trackfuse.predictor.infiller import PredictorInfiller
from trackfuse.predictor.model import random_mask
from trackfuse.predictor.pdr_base import BASE_FILLER, PDR_COMPONENTS
from trackfuse.predictor.train import TrainConfig
from trackfuse.predictor.windows import WindowConfig, Windows, load_windows, synthetic_windows

TABLE1_MODELS = (
    "linear",
    "kalman",
    "pdr",  # only where the test windows have cameras (`has_cameras`)
    "lstm",
    "xtranslator",
    "transformer",
    "unet",
    "mid",
    "hivt",
    "ltrajdiff",
)
TABLE2_MODELS = ("linear", "kalman", "pdr", "unet", "transformer", "hivt", "mid", "ltrajdiff")
ABLATIONS = {
    "w/o RMS": {"use_rms": False},
    "w/o MFM": {"use_mfm": False},
    "w/o TAM": {"use_tam": False},
    "w/o LEM": {"use_lem": False},
    # not in the paper: the diffusion over x_0 itself instead of the residual to the
    # interpolated / extrapolated base (the formulation of checkpoints before `residual`)
    "w/o residual": {"residual": False},
    # not in the paper: the residual over the model's own linear / velocity base instead of
    # the phone-dead-reckoning fill (base_kind "pdr", where the windows have cameras), and
    # without the box-size scaling of the residual (size_scale_px)
    "w/o PDR base": {"base_kind": "internal"},
    "w/o size scale": {"size_scale_px": 0.0},
    # not in the paper: without the residual's scaling by the distance from the nearest seen
    # frame (gap_scale_frames)
    "w/o gap scale": {"gap_scale_frames": 0.0},
}


class WithFallback(Infiller):
    """`primary`, with the frames it leaves NaN filled by `fallback` (so every model is scored
    on the same frames)."""

    def __init__(self, primary: Infiller, fallback: Infiller) -> None:
        self.primary, self.fallback = primary, fallback
        self.name = primary.name

    def fill(self, batch: InfillBatch) -> InfillResult:
        a = self.primary.fill(batch)
        lay = a.layouts
        if np.isnan(lay).any():
            lay = np.where(np.isnan(lay), self.fallback.fill(batch).layouts, lay)
        return InfillResult(lay, a.spread)


def _linear() -> Infiller:
    return LinearInfiller(max_gap_s=1e6, extrapolate=True, max_extrapolate_s=1e6)


class WithCameras(Infiller):
    """`inner` with fixed per-window cameras bound (for timing and plots of fillers that take
    them, `fill_with_cameras`; others are called as they are)."""

    def __init__(self, inner: Infiller, cameras: list) -> None:
        self.inner, self.cameras = inner, list(cameras)
        self.name = getattr(inner, "name", "filler")

    def fill(self, batch: InfillBatch) -> InfillResult:
        if hasattr(self.inner, "fill_with_cameras"):
            return self.inner.fill_with_cameras(batch, self.cameras)
        return self.inner.fill(batch)


class PdrReference(Infiller):
    """The phone-dead-reckoning filler alone (trackfuse.fill.pdr.PhoneBridgeInfiller, default
    settings, or `filler_kwargs`), one per scene camera (`fill_with_cameras`; plain `fill` has
    no camera and so fills linearly); the frames it leaves NaN (past its 3 s extrapolation)
    come from `_linear`, and so do the layout components not in `components` (None: all)."""

    name = "pdr"

    def __init__(
        self, filler_kwargs: dict | None = None, components: tuple[int, ...] | None = None
    ) -> None:
        self.filler_kwargs = dict(filler_kwargs or {})
        self.components = components

    def fill(self, batch: InfillBatch) -> InfillResult:
        return self.fill_with_cameras(batch, [None] * batch.shape[0])

    def fill_with_cameras(self, batch: InfillBatch, cameras: list) -> InfillResult:
        from trackfuse.fill.pdr import PhoneBridgeInfiller

        out = np.full(batch.layouts.shape, np.nan)
        groups: dict[int, tuple[object, list[int]]] = {}
        for i, cam in enumerate(cameras):
            groups.setdefault(id(cam), (cam, []))[1].append(i)
        for cam, rows in groups.values():
            idx = np.asarray(rows)
            sub = InfillBatch(batch.layouts[idx], batch.mask[idx], batch.times[idx],
                              batch.valid[idx], None if batch.phone is None else batch.phone[idx],
                              batch.image_size)  # fmt: skip
            pdr = PhoneBridgeInfiller(camera=cam, **self.filler_kwargs)
            out[idx] = WithFallback(pdr, _linear()).fill(sub).layouts
        if self.components is not None:
            lin = _linear().fill(batch).layouts
            drop = [j for j in range(5) if j not in self.components]
            out[..., drop] = lin[..., drop]
        return InfillResult(out)


# training-free references (trackfuse.fill.classic), with no gap or extrapolation limit; depth
# where they leave it NaN (no seen depth on one side) and Kalman's ends come from `_linear`;
# "pdr" needs each window's camera (`evaluate` passes Windows.cameras)
REFERENCE = {
    "linear": lambda: WithFallback(_linear(), _linear()),
    "kalman": lambda: WithFallback(KalmanInfiller(max_gap_s=1e6), _linear()),
    "pdr": lambda: PdrReference(),
    # LTrajDiff's residual base (trackfuse.predictor.pdr_base): the PDR fill without its
    # extrapolation limit for cx, cy and h, linear for w and depth (the internal base's
    # interpolation; its velocity extrapolation is not reproduced here)
    "pdr-base": lambda: PdrReference(BASE_FILLER, PDR_COMPONENTS),
}
#: the value of a bare `--ray`: start a local Ray
LOCAL_RAY = "local"
MODALITIES = {"w/o mobile": {"use_mobile": False}, "w/o visual": {"use_visual": False}}


@dataclass(frozen=True, kw_only=True)
class Protocol:
    """Sizes of one run of the protocol (the --quick one is small enough for the test suite)."""

    seeds: int = 3
    epochs: int = 40
    patience: int = 6
    batch_size: int = 256
    d_model: int = 64
    max_minutes: float = 0.0
    eval_windows: int = 2000
    sampler_windows: int = 128
    samples: int = 1
    ddim_steps: int = 5
    diffusion_steps: int = 1000

    @classmethod
    def quick(cls) -> Protocol:
        return cls(seeds=1, epochs=1, patience=2, batch_size=64, d_model=16, eval_windows=32,
                   sampler_windows=32, diffusion_steps=100)  # fmt: skip


# ----------------------------------------------------------------------------- evaluation
def fixed_masks(n: int, length: int, kind: str, seed: int = 2023) -> np.ndarray:
    """(n, T) evaluation masks: "random" (RMS), or "k_of_T" with k frames seen at random positions."""
    gen = torch.Generator().manual_seed(seed)
    if kind == "random":
        return random_mask(n, length, generator=gen).numpy()
    k = int(kind.split("_of_")[0])
    ranks = torch.rand(n, length, generator=gen).argsort(dim=1).argsort(dim=1)
    return (ranks < k).numpy()


def evaluate(infiller: Infiller, windows: Windows, mask: np.ndarray) -> dict:
    """Metrics of `infiller` on the hidden frames of `windows` under `mask` (n, T); a filler
    with `fill_with_cameras` (PredictorInfiller, PdrReference) gets each window's camera."""
    batch = InfillBatch(windows.layouts, mask, windows.times, np.ones_like(mask), windows.phone,
                        image_size=tuple(windows.image_size[0]) if len(windows) else None)  # fmt: skip
    t0 = time.perf_counter()
    if hasattr(infiller, "fill_with_cameras"):  # each window with its scene's camera
        pred = infiller.fill_with_cameras(batch, windows.row_cameras()).layouts
    else:
        pred = infiller.fill(batch).layouts
    seconds = time.perf_counter() - t0
    hidden = ~mask
    ok = hidden & np.isfinite(pred).all(axis=2)
    true = windows.layouts
    return {
        "mse_t": mse_t(pred, true, ok),
        "mse_box_px2": mse_t(pred, true, ok, dims=slice(0, 4)),
        "depth_rmse_m": float(np.sqrt(mse_t(pred, true, ok, dims=slice(4, 5)))),
        "iou_d": iou_d(pred, true, ok),
        "iou_d_clamped": iou_d(pred, true, ok, clamped=True),
        "hidden_frames": int(hidden.sum()),
        "unfilled_frames": int((hidden & ~ok).sum()),
        "seconds": seconds,
    }


def _mean_std(rows: list[dict], key: str) -> tuple[float, float]:
    vals = np.array([r[key] for r in rows], float)
    return float(vals.mean()), float(vals.std(ddof=0)) if len(vals) > 1 else 0.0


_TRAIN_STATES: dict[tuple, dict] = {}


def train_progress(path: Path) -> dict:
    """How far the training stored in checkpoint `path` got: {"epoch", "bad_epochs",
    "history"} (read once per version of the file: its inode, size and modification time)."""
    st = Path(path).stat()
    key = (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _TRAIN_STATES:
        ts = read_payload(path).get("train_state") or {}
        _TRAIN_STATES[key] = {"epoch": int(ts.get("epoch", 0)),
                              "bad_epochs": int(ts.get("bad_epochs", 0)),
                              "history": json.loads(ts.get("history", "[]"))}  # fmt: skip
    return _TRAIN_STATES[key]


def model_stamp(path: Path) -> str:
    """What identifies one state of a cached model: its epochs and training seconds."""
    ts = train_progress(path)
    history = ts["history"]
    return f"epoch {ts['epoch']}, {history[-1]['seconds'] if history else 0} s"


# ----------------------------------------------------------------------------- runner
class Runner:
    def __init__(self, out: Path, protocol: Protocol, train_w: Windows, val_w: Windows, test_w: Windows,
                 *, progress: bool = True, threads: int = 1) -> None:  # fmt: skip
        self.out, self.p = out, protocol
        self.train_w, self.val_w, self.test_w = train_w, val_w, test_w
        self.progress, self.threads = progress, threads
        (out / "models").mkdir(parents=True, exist_ok=True)
        (out / "results").mkdir(parents=True, exist_ok=True)

    def log(self, msg: str) -> None:
        if self.progress:
            print(msg, file=sys.stderr, flush=True)

    def model_path(self, name: str, variant: str, seed: int) -> Path:
        return self.out / "models" / f"{name}-{variant}-seed{seed}.pt"

    def training_job(
        self, name: str, variant: str, overrides: dict, seed: int
    ) -> TrainingJob | None:
        """The job that trains (or resumes) model `name` / `variant` / `seed` into its cached
        checkpoint; None when the cached one has finished (its epochs, patience or budget)."""
        path = self.model_path(name, variant, seed)
        cfg = TrainConfig(epochs=self.p.epochs, patience=self.p.patience, batch_size=self.p.batch_size,
                          seed=seed, max_minutes=self.p.max_minutes, group_batches=name == "hivt")  # fmt: skip
        resume = False
        if path.is_file():
            ts = train_progress(path)
            history = ts["history"]
            done = ts["epoch"] >= cfg.epochs or ts["bad_epochs"] >= cfg.patience
            if done or (
                cfg.max_minutes and history and history[-1]["seconds"] > 60 * cfg.max_minutes
            ):
                return None
            resume = True
        overrides = {"d_model": self.p.d_model, "d_ff": 2 * self.p.d_model, **overrides}
        if name in DIFFUSION_MODELS:
            overrides.setdefault("diffusion_steps", self.p.diffusion_steps)
        return TrainingJob(name=name, variant=variant, seed=seed, model_overrides=overrides, cfg=cfg,
                           path=path, resume=resume, threads=max(1, self.threads),
                           data_description={"protocol": "trackfuse experiments predictor",
                                             "variant": variant})  # fmt: skip

    def trained(self, name: str, variant: str, overrides: dict, seed: int) -> Path:
        """Train (or reuse / resume the cached) model and return its checkpoint path."""
        job = self.training_job(name, variant, overrides, seed)
        if job is not None:
            self.log(f"training {job.label}{' (resuming)' if job.resume else ''}")
            run_training_job(job, self.train_w, self.val_w, progress=self.progress)
        return self.model_path(name, variant, seed)

    def infiller(self, name: str, path: Path | None, **kw) -> Infiller:  # noqa: ANN003
        if name in REFERENCE:
            return REFERENCE[name]()
        kw = {"steps": self.p.ddim_steps, "samples": self.p.samples, "threads": self.threads, **kw}
        return PredictorInfiller(load_checkpoint(path), **kw)

    def result(self, key: str, fn, model: Path | None = None) -> dict:  # noqa: ANN001
        """Cached evaluation; with `model`, recomputed when that checkpoint has trained on
        since (a longer --max-minutes resumes cached models)."""
        f = self.out / "results" / f"{key.replace('/', '_').replace(' ', '_')}.json"
        stamp = None if model is None else model_stamp(model)
        if f.is_file():
            r = json.loads(f.read_text())
            if r.pop("model_stamp", None) == stamp:
                return r
        r = fn()
        atomic_write_text(f, json.dumps({**r, "model_stamp": stamp}, indent=1))
        return r

    def eval_model(
        self, name: str, variant: str, overrides: dict, seed: int, masks: dict[str, np.ndarray]
    ) -> dict:
        path = None if name in REFERENCE else self.trained(name, variant, overrides, seed)
        out = {}
        filler = None
        for mk, mask in masks.items():

            def run(mask=mask):  # noqa: ANN001, ANN202
                nonlocal filler
                filler = filler or self.infiller(name, path)
                return evaluate(filler, self.test_w, mask)

            out[mk] = self.result(f"{name}-{variant}-seed{seed}-{mk}", run, path)
        return out


def variant_name(label: str) -> str:
    """The checkpoint name of an ablation row: "w/o PDR base" -> "no-PDRbase"."""
    return label.replace("w/o ", "no-").replace(" ", "")


def protocol_trainings(protocol: Protocol) -> list[tuple[str, str, dict, int]]:
    """Every training the tables need, as (model, variant, model overrides, seed), in the
    order `run_protocol` meets them: Table 1's learned models for each seed, then the module
    and modality ablations of LTrajDiff (seed 0). The sampler table, the fill timing and the
    example plot reuse LTrajDiff and the Transformer of Table 1, seed 0."""
    jobs = [(name, "full", {}, s) for name in TABLE1_MODELS if name not in REFERENCE
            for s in range(protocol.seeds)]  # fmt: skip
    for variants in (ABLATIONS, MODALITIES):
        jobs += [("ltrajdiff", variant_name(label), dict(ov), 0) for label, ov in variants.items()]
    return jobs


def run_protocol(out: Path, protocol: Protocol, train_w: Windows, val_w: Windows, test_w: Windows,
                 *, progress: bool = True, threads: int = 1,
                 ray: RaySettings | None = None) -> dict:  # fmt: skip
    """Run every table; returns the JSON-able summary (also written under `out`).

    With `ray`, every training that is not cached yet runs first as a Ray task
    (trackfuse.experiments.cluster.run_jobs_on_ray, `ray.cpus_per_job` torch threads each),
    then the tables are evaluated here from the cached checkpoints. For the same seeds and
    `ray.cpus_per_job == threads` the weights, and so every number but the timings, are
    bit-identical to the sequential run's (on the same kind of CPU, with an epoch budget:
    `max_minutes` stops by the clock).
    """
    torch.set_num_threads(max(1, threads))
    if len(test_w) > protocol.eval_windows:
        sel = np.random.default_rng(0).choice(len(test_w), protocol.eval_windows, replace=False)
        test_w = test_w[np.sort(sel)]
    r = Runner(out, protocol, train_w, val_w, test_w, progress=progress, threads=threads)
    if ray is not None:
        jobs = [j for spec in protocol_trainings(protocol) if (j := r.training_job(*spec))]
        r.log(f"{len(jobs)} of {len(protocol_trainings(protocol))} trainings to run on Ray")
        run_jobs_on_ray(jobs, train_w, val_w, ray, progress=progress)
    t = test_w.length
    masks = {"random": fixed_masks(len(test_w), t, "random"),
             "10_of_50": fixed_masks(len(test_w), t, f"{max(1, t // 5)}_of_{t}"),
             "1_of_50": fixed_masks(len(test_w), t, f"1_of_{t}")}  # fmt: skip
    summary: dict = {"units": {"mse_t": "px^2 (cx, cy, w, h) + m^2 (depth), hidden frames",
                               "iou_d": "unclamped; iou_d_clamped: both factors floored at 0.1"},
                     "windows": {"train": len(train_w), "val": len(val_w), "test": len(test_w)},
                     "protocol": protocol.__dict__}  # fmt: skip
    # Table 1 and 2 (the PDR reference only where the test windows have cameras)
    skip = set() if has_cameras(test_w) else {"pdr"}
    t1: dict = {}
    for name in (n for n in TABLE1_MODELS if n not in skip):
        seeds = 1 if name in REFERENCE else protocol.seeds
        rows = [r.eval_model(name, "full", {}, s, masks) for s in range(seeds)]
        t1[name] = rows
    summary["table1"] = {n: {k: _mean_std([row["random"] for row in rows], k) for k in
                             ("mse_t", "iou_d", "iou_d_clamped", "depth_rmse_m")} | {"seeds": len(rows)}
                         for n, rows in t1.items()}  # fmt: skip
    summary["table2"] = {n: {mk: {k: t1[n][0][mk][k] for k in ("mse_t", "iou_d", "iou_d_clamped")}
                             for mk in ("10_of_50", "1_of_50")} for n in TABLE2_MODELS
                         if n not in skip}  # fmt: skip
    # Table 3 and 4 (seed 0)
    rand = {"random": masks["random"], "1_of_50": masks["1_of_50"]}
    full = t1["ltrajdiff"][0]
    for table, variants in (("table3", ABLATIONS), ("table4", MODALITIES)):
        rows = {}
        for label, ov in variants.items():
            rows[label] = r.eval_model("ltrajdiff", variant_name(label), ov, 0, rand)
        rows["full"] = {"random": full["random"], "1_of_50": full["1_of_50"]}
        summary[table] = {lab: {mk: {k: v[mk][k] for k in ("mse_t", "iou_d", "iou_d_clamped")} for mk in v}
                          for lab, v in rows.items()}  # fmt: skip
    summary["hard"] = hard_table(r)
    summary["sampler"] = sampler_table(r, masks["random"])
    summary["fill32"] = fill_speed(r)
    summary["targets"] = targets(summary)
    plot_examples(r, masks["random"], out / "examples.png")
    atomic_write_text(out / "predictor.json", json.dumps(summary, indent=1))
    atomic_write_text(out / "predictor.md", markdown(summary))
    return summary


#: the fillers of the hardest-masks table: the references, LTrajDiff's own base, MID and LTrajDiff
HARD_MODELS = ("linear", "kalman", "pdr", "pdr-base", "mid", "ltrajdiff")


def hard_masks(n: int, length: int) -> dict[str, np.ndarray]:
    """(n, T) masks of the hardest cases, the same for every window: "gap": the middle 60 %
    hidden (frames 10-39 of 50, a 3 s occlusion with 1 s seen on each side); "tail": the last
    60 % hidden (the person walked behind a wall and is not seen again in the window: 3 s of
    extrapolation from 2 s seen)."""
    k = max(1, round(0.2 * length))
    gap = np.ones((n, length), bool)
    gap[:, k : length - k] = False
    tail = np.ones((n, length), bool)
    tail[:, 2 * k :] = False
    return {"gap": gap, "tail": tail}


def turning_rows(
    windows: Windows, lo: int, hi: int, *, min_turn_deg: float = 45.0, min_walk_m: float = 0.5
) -> np.ndarray:
    """Indices of the windows whose person turns behind the hidden span [lo, hi): the
    direction of walking over its first and its last third differ by more than `min_turn_deg`,
    with at least `min_walk_m` walked in each (on the ground plane through the scene's camera
    where it has a height, else in the image: foot points in pixels, `min_walk_m` * 20 px)."""
    from trackfuse.heading import track_ground, wrap_deg

    third = max(1, (hi - lo) // 3)
    out = []
    for i, cam in enumerate(windows.row_cameras()):
        lay = windows.layouts[i]
        if cam is not None and getattr(cam, "height_m", None) is not None:
            g, walk = track_ground(lay, cam), min_walk_m
        else:
            g, walk = np.c_[lay[:, 0], lay[:, 1] + lay[:, 3] / 2], 20.0 * min_walk_m
        a, b = g[lo + third] - g[lo], g[hi - 1] - g[hi - 1 - third]
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            continue
        if min(np.hypot(*a), np.hypot(*b)) < walk:
            continue
        turn = wrap_deg(np.degrees(np.arctan2(b[0], b[1]) - np.arctan2(a[0], a[1])))
        if abs(float(turn)) > min_turn_deg:
            out.append(i)
    return np.asarray(out, np.int64)


def hard_table(r: Runner) -> dict:
    """The hardest masks (`hard_masks`, and the gap mask on the windows where the person turns
    behind it, `turning_rows`), seed 0 of each model in HARD_MODELS: what LTrajDiff's residual
    adds over its base ("pdr-base") where the base is weakest."""
    w = r.test_w
    n, t = len(w), w.length
    masks = {**hard_masks(n, t), "1_of_50": fixed_masks(n, t, f"1_of_{t}")}
    k = max(1, round(0.2 * t))
    turns = turning_rows(w, k, t - k)
    cases = {mk: (w, m) for mk, m in masks.items()}
    if len(turns):
        cases["gap_turns"] = (w[turns], masks["gap"][turns])
    skip = set() if has_cameras(w) else {"pdr", "pdr-base"}
    out: dict = {"windows": {mk: len(ww) for mk, (ww, _) in cases.items()}, "rows": {}}
    for name in (m for m in HARD_MODELS if m not in skip):
        out["rows"][name] = _hard_row(r, name, cases)
    return out


def _hard_row(r: Runner, name: str, cases: dict) -> dict:
    path = None if name in REFERENCE else r.trained(name, "full", {}, 0)
    filler: list[Infiller] = []  # built on the first evaluation not in the cache
    row = {}
    for mk, (ww, m) in cases.items():

        def run(ww=ww, m=m):  # noqa: ANN001, ANN202
            if not filler:
                filler.append(r.infiller(name, path))
            return evaluate(filler[0], ww, m)

        # the 1-of-50 mask is Table 2's (same masks): its cached evaluation is reused
        key = f"{name}-full-seed0-1_of_50" if mk == "1_of_50" else f"hard-{name}-seed0-{mk}"
        res = r.result(key, run, path)
        row[mk] = {key: res[key] for key in ("mse_t", "iou_d", "depth_rmse_m")}
    return row


def has_cameras(windows: Windows) -> bool:
    """True when some window's scene has a camera with a height (what PDR needs)."""
    return any(getattr(c, "height_m", None) is not None for c in windows.cameras)


def _time_fill(filler: Infiller, batch: InfillBatch, repeats: int = 3) -> float:
    filler.fill(batch)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        filler.fill(batch)
        best = min(best, time.perf_counter() - t0)
    return 1000.0 * best


def sampler_table(r: Runner, mask: np.ndarray) -> dict:
    path = r.trained("ltrajdiff", "full", {}, 0)
    ckpt = load_checkpoint(path)
    n = min(r.p.sampler_windows, len(r.test_w))
    w = r.test_w[np.arange(n)]
    m = mask[:n]
    b32 = np.arange(min(32, n))
    batch32 = InfillBatch(w.layouts[b32], m[b32], w.times[b32], np.ones_like(m[b32]), w.phone[b32])
    cams32 = [w.row_cameras()[i] for i in b32]
    rows = {}
    k = ckpt.config.diffusion_steps
    for label, kw in [(f"DDPM {k}", {"sampler": "ddpm"})] + [
        (f"DDIM {s}", {"steps": s}) for s in (5, 10, 20, 50)
    ]:

        def run(kw=kw):  # noqa: ANN001, ANN202
            filler = PredictorInfiller(ckpt, samples=1, threads=r.threads, **kw)
            res = evaluate(filler, w, m)
            res["ms_per_32"] = _time_fill(WithCameras(filler, cams32), batch32,
                                          repeats=1 if "sampler" in kw else 3)  # fmt: skip
            return res

        rows[label] = r.result(f"sampler-{label.replace(' ', '')}-n{n}", run, path)
    return rows


def fill_speed(r: Runner) -> dict:
    """Default filler on all hidden spans of 32 tracks: one window per track (the tracker's
    batch), each with a random occlusion pattern."""
    path = r.trained("ltrajdiff", "full", {}, 0)
    filler = PredictorInfiller(load_checkpoint(path), threads=r.threads)
    w = r.test_w[np.arange(min(32, len(r.test_w)))]
    m = fixed_masks(len(w), w.length, "random", seed=7)
    batch = InfillBatch(w.layouts, m, w.times, np.ones_like(m), w.phone)
    timed = WithCameras(filler, w.row_cameras())
    return {"tracks": len(w), "ms": _time_fill(timed, batch, repeats=5), "threads": r.threads,
            "steps": filler.scheduler.timesteps.numel(), "samples": filler.samples}  # fmt: skip


def targets(s: dict) -> dict:
    t1 = s["table1"]
    best_mse = min(t1, key=lambda n: t1[n]["mse_t"][0])
    best_iou = max(t1, key=lambda n: t1[n]["iou_d"][0])
    t2 = s["table2"]
    best_short = min(t2, key=lambda n: t2[n]["1_of_50"]["mse_t"])
    ddpm = next(v for k, v in s["sampler"].items() if k.startswith("DDPM"))
    d10 = s["sampler"]["DDIM 10"]
    full3 = s["table3"]["full"]["random"]
    hold = t2.get("linear", {}).get("1_of_50", {}).get("mse_t", float("nan"))
    hard = s.get("hard", {}).get("rows", {})
    base = hard.get("pdr-base") or hard.get("linear") or {}
    ltd = hard.get("ltrajdiff", {})
    return {
        "1_of_50_ltrajdiff_vs_holding": t2["ltrajdiff"]["1_of_50"]["mse_t"] / hold,
        "hard_ltrajdiff_vs_base_mse_t": {mk: ltd[mk]["mse_t"] / v["mse_t"]
                                         for mk, v in base.items() if mk in ltd},
        "table1_best_mse_t": best_mse, "table1_best_iou_d": best_iou, "1_of_50_best_mse_t": best_short,
        "ablations_worse_mse_t": {k: v["random"]["mse_t"] > full3["mse_t"] for k, v in s["table3"].items() if k != "full"},
        "modalities_worse_mse_t": {k: v["random"]["mse_t"] > full3["mse_t"] for k, v in s["table4"].items() if k != "full"},
        "ddim10_vs_ddpm_mse_ratio": d10["mse_t"] / ddpm["mse_t"],
        "ddim10_speedup": ddpm["ms_per_32"] / d10["ms_per_32"],
        "fill32_ms": s["fill32"]["ms"],
    }  # fmt: skip


def markdown(s: dict) -> str:
    f = "{:.4g}".format
    lines = ["# Predictor experiments", "",
             f"Windows: train {s['windows']['train']}, val {s['windows']['val']}, test {s['windows']['test']} "
             f"(T = 50 frames at 10 Hz). Metrics on hidden frames. MSE-T: {s['units']['mse_t']}; "
             f"IoU-D: {s['units']['iou_d']}.", "",
             "## Table 1: random obstruction (mean ± std over seeds)", "",
             "| model | seeds | MSE-T | IoU-D | IoU-D (clamped) | depth RMSE (m) |", "|---|---|---|---|---|---|"]  # fmt: skip
    for n, v in s["table1"].items():
        lines.append(f"| {n} | {v['seeds']} | {f(v['mse_t'][0])} ± {f(v['mse_t'][1])} | {f(v['iou_d'][0])} ± "
                     f"{f(v['iou_d'][1])} | {f(v['iou_d_clamped'][0])} | {f(v['depth_rmse_m'][0])} |")  # fmt: skip
    lines += ["", "## Table 2: extremely short input (seed 0)", "",
              "| model | 10 of 50: MSE-T | IoU-D | 1 of 50: MSE-T | IoU-D |", "|---|---|---|---|---|"]  # fmt: skip
    for n, v in s["table2"].items():
        a, b = v["10_of_50"], v["1_of_50"]
        lines.append(
            f"| {n} | {f(a['mse_t'])} | {f(a['iou_d'])} | {f(b['mse_t'])} | {f(b['iou_d'])} |"
        )
    for title, key in (
        ("Table 3: module ablation", "table3"),
        ("Table 4: modality ablation", "table4"),
    ):
        lines += ["", f"## {title} (seed 0)", "",
                  "| variant | random: MSE-T | IoU-D | IoU-D (clamped) | 1 of 50: MSE-T | IoU-D |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for n, v in s[key].items():
            a, b = v["random"], v["1_of_50"]
            lines.append(f"| {n} | {f(a['mse_t'])} | {f(a['iou_d'])} | {f(a['iou_d_clamped'])} | "
                         f"{f(b['mse_t'])} | {f(b['iou_d'])} |")  # fmt: skip
    hard = s.get("hard")
    if hard and hard["rows"]:
        cases = list(hard["windows"])
        lines += ["", "## Table 6: the hardest masks (seed 0): MSE-T / IoU-D", "",
                  "gap: frames 10-39 of 50 hidden (3 s); tail: the last 30 hidden (3 s of "
                  "extrapolation); 1_of_50: one frame seen; gap_turns: the gap mask on the windows "
                  "whose person turns by more than 45 degrees behind it. pdr-base: LTrajDiff's "
                  "residual base (PDR for cx, cy, h; linear for w, depth).", "",
                  "| model | " + " | ".join(f"{c} ({hard['windows'][c]} windows)" for c in cases) + " |",
                  "|---|" + "---|" * len(cases)]  # fmt: skip
        for n, row in hard["rows"].items():
            cells = [f"{f(row[c]['mse_t'])} / {f(row[c]['iou_d'])}" for c in cases]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Sampler (LTrajDiff seed 0, random obstruction, 1 sample)",
        "",
        "| sampler | MSE-T | IoU-D | ms per 32 windows |",
        "|---|---|---|---|",
    ]
    for n, v in s["sampler"].items():
        lines.append(f"| {n} | {f(v['mse_t'])} | {f(v['iou_d'])} | {f(v['ms_per_32'])} |")
    fs = s["fill32"]
    lines += ["", f"Default filler (DDIM {fs['steps']} steps, {fs['samples']} sample(s), {fs['threads']} "
              f"thread(s)): all hidden spans of {fs['tracks']} tracks in {fs['ms']:.1f} ms.", "",
              "## Targets", ""]  # fmt: skip
    for k, v in s["targets"].items():
        lines.append(f"- {k}: {v if not isinstance(v, float) else f(v)}")
    return "\n".join(lines) + "\n"


def plot_examples(r: Runner, mask: np.ndarray, path: Path, n: int = 4) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = np.arange(min(n, len(r.test_w)))
    w = r.test_w[idx]
    m = mask[idx]
    batch = InfillBatch(w.layouts, m, w.times, np.ones_like(m), w.phone)
    preds = {"linear": REFERENCE["linear"]().fill(batch).layouts}
    for name in ("transformer", "ltrajdiff"):
        p = r.model_path(name, "full", 0)
        if p.is_file():
            preds[name] = WithCameras(r.infiller(name, p), w.row_cameras()).fill(batch).layouts
    fig, axes = plt.subplots(1, len(idx), figsize=(4 * len(idx), 4), squeeze=False)
    for i, ax in enumerate(axes[0]):
        gt = w.layouts[i]
        ax.plot(gt[:, 0], gt[:, 1], "k-", lw=2, label="ground truth")
        ax.plot(gt[m[i], 0], gt[m[i], 1], "ko", ms=4, label="seen")
        for name, p in preds.items():
            ax.plot(p[i, :, 0], p[i, :, 1], "-", lw=1, label=name)
        ax.invert_yaxis()
        ax.set_title(f"window {i}: {int(m[i].sum())}/{len(m[i])} seen")
        ax.set_xlabel("cx (px)")
        ax.set_ylabel("cy (px)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(path)


# ----------------------------------------------------------------------------- data + CLI
def corpus_windows(
    args: argparse.Namespace, out: Path, quick: bool
) -> tuple[Windows, Windows, Windows]:
    heading = bool(getattr(args, "heading", False))
    cfg = WindowConfig(channels=BEARING_PHONE_CHANNELS) if heading else WindowConfig()
    if args.synthetic:
        n = 6 if quick else 60
        return (synthetic_windows(n, seed=1), synthetic_windows(max(2, n // 6), seed=2),
                synthetic_windows(max(2, n // 6), seed=3))  # fmt: skip
    if args.train and args.test:
        train_w = load_windows(args.train, cfg)
        val_w = load_windows(args.val, cfg) if args.val else None
        test_w = load_windows(args.test, cfg)
    else:
        from trackfuse.sim import simulate_corpus  # the simulator owns the corpus

        sizes = {"train": 2, "val": 1, "test": 1} if quick else {"train": 40, "val": 6, "test": 10}
        frames = 300 if quick else None
        north = bool(getattr(args, "random_north", False))
        root = out / ("corpus-random-north" if north else "corpus")
        parts = {}
        for split, count in sizes.items():
            folder = root / split
            if not folder.is_dir() or not any(folder.glob("*/seqinfo.ini")):
                simulate_corpus(root, split, count, frames=frames, video=False, progress=False,
                                random_north=north)  # fmt: skip
            parts[split] = load_windows(folder, cfg)
        train_w, val_w, test_w = parts["train"], parts["val"], parts["test"]
    if val_w is None:
        from trackfuse.predictor.windows import split_by_scene

        train_w, val_w = split_by_scene(train_w, 0.1, 0)
    return train_w, val_w, test_w


def ray_settings(args: argparse.Namespace) -> RaySettings | None:
    """The --ray options as RaySettings (None without --ray); --ray-cpus-per-job defaults to
    --threads, which keeps the results identical to the sequential run's."""
    address = getattr(args, "ray", None)
    if address is None:
        if getattr(args, "ray_cpus_per_job", 0) or getattr(args, "ray_num_cpus", 0):
            raise ValueError("--ray-cpus-per-job and --ray-num-cpus need --ray")
        return None
    return RaySettings(address=None if address == LOCAL_RAY else address,
                       cpus_per_job=args.ray_cpus_per_job or max(1, args.threads),
                       num_cpus=args.ray_num_cpus or None)  # fmt: skip


def run_command(args: argparse.Namespace) -> int:
    out = Path(args.out)
    protocol = Protocol.quick() if args.quick else Protocol()
    if args.seeds:
        protocol = Protocol(**{**protocol.__dict__, "seeds": args.seeds})
    if args.epochs:
        protocol = Protocol(**{**protocol.__dict__, "epochs": args.epochs})
    for key in ("max_minutes", "d_model", "eval_windows", "batch_size"):
        if getattr(args, key):
            protocol = Protocol(**{**protocol.__dict__, key: getattr(args, key)})
    ray = ray_settings(args)
    if ray is not None:
        try:
            require_ray()  # before the corpus is simulated
        except ImportError as exc:
            print(f"trackfuse experiments: error: {exc}", file=sys.stderr)
            return 1
    train_w, val_w, test_w = corpus_windows(args, out, args.quick)
    kw = {"progress": not args.quiet, "threads": args.threads, "ray": ray}
    s = run_protocol(out, protocol, train_w, val_w, test_w, **kw)
    if args.vifi:
        vifi_cfg = WindowConfig(channels=train_w.channels)
        vifi_w = load_windows(args.vifi, vifi_cfg)
        run_protocol(out / "vifi", protocol, train_w, val_w, vifi_w, **kw)
    print(f"wrote {out / 'predictor.md'} and {out / 'predictor.json'}")
    print(json.dumps(s["targets"], indent=1))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "predictor",
        help="LTrajDiff against the baselines: tables 1-4 and the sampler table",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument(
        "--out", required=True, help="output folder (models and results are cached here)"
    )
    p.add_argument("--quick", action="store_true", help="a small version of the whole protocol")
    p.add_argument(
        "--train", nargs="+", help="training sequence folders (default: simulate a corpus)"
    )
    p.add_argument(
        "--val", nargs="+", help="validation folders (default: held-out training scenes)"
    )
    p.add_argument("--test", nargs="+", help="test sequence folders")
    p.add_argument("--vifi", nargs="+", help="converted Vi-Fi folders: also evaluate there")
    p.add_argument(
        "--synthetic", action="store_true", help="use the toy generator instead of the simulator"
    )
    p.add_argument(
        "--random-north",
        action="store_true",
        help="simulate the corpus with a compass north per scene (simulate-corpus "
        "--random-north; the corpus goes to DIR/corpus-random-north)",
    )
    p.add_argument(
        "--heading",
        action="store_true",
        help="give every model (and the PDR base and reference) the phone's calibrated "
        "direction of walking relative to the camera (the bearing channels, from each "
        "sequence's heading calibration; trackfuse.predictor.windows): what is learned from it "
        "transfers between cameras, unlike the compass",
    )
    p.add_argument("--seeds", type=int, default=0, help="training seeds for Table 1 (default 3)")
    p.add_argument("--epochs", type=int, default=0, help="maximum epochs per model")
    p.add_argument("--max-minutes", type=float, default=0.0, help="training budget per model")
    p.add_argument("--d-model", type=int, default=0, help="model width (default 64; quick 16)")
    p.add_argument("--batch-size", type=int, default=0, help="training batch (default 256)")
    p.add_argument(
        "--eval-windows", type=int, default=0, help="test windows evaluated (default 2000)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL_RAY,
        default=None,
        metavar="ADDRESS",
        help="run the trainings as Ray tasks (pip install 'trackfuse[cluster]'), then evaluate "
        "here: alone, on a local Ray started on this machine; with ADDRESS (HOST:6379, auto, "
        "ray://HOST:10001), on that cluster. Windows go to the workers through Ray's object "
        "store and checkpoints come back into DIR/models, so no shared storage is needed; the "
        "workers need this trackfuse installed. Same seeds and --ray-cpus-per-job equal to "
        "--threads: the same numbers as without --ray (timings aside)",
    )
    p.add_argument(
        "--ray-cpus-per-job",
        type=int,
        default=0,
        metavar="N",
        help="CPUs (and torch threads) per training task (default: --threads)",
    )
    p.add_argument(
        "--ray-num-cpus",
        type=int,
        default=0,
        metavar="N",
        help="CPUs of the local Ray started by a bare --ray (default: all of this machine's)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(handler=run_command)

"""One training loop for LTrajDiff, MID and every learned baseline.

    python -m trackfuse.predictor.train --model ltrajdiff --data corpus/train --out model.pt
    torchrun --nproc_per_node 2 -m trackfuse.predictor.train --model ltrajdiff ...

Per epoch: shuffle (seeded), RMS masks drawn per batch, Adam + exponential decay (the paper's
lr 1e-3, gamma 0.98), validation on fixed masks and fixed noise (so the number is comparable
between epochs), a checkpoint written atomically with the best weights and the full training
state, early stopping after `patience` epochs without improvement. `--resume` continues from
the training state exactly: the same weights come out as from an uninterrupted run.

Distributed: under torchrun (WORLD_SIZE > 1) the model is wrapped in DistributedDataParallel
(gloo on CPU, NCCL on CUDA); every rank draws the same permutation and takes its own slice of
each batch, so the global batch is `batch_size`; rank 0 writes the checkpoint.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from trackfuse.config import Config, bounded
from trackfuse.predictor.checkpoint import (
    MODEL_NAMES,
    build_model,
    config_dict,
    make_config,
    read_payload,
    save_checkpoint,
)
from trackfuse.predictor.normalize import Normalizer
from trackfuse.predictor.pdr_base import PdrBaseSource, to_model_space
from trackfuse.predictor.windows import (
    WindowConfig,
    Windows,
    load_windows,
    split_by_scene,
)

#: `trackfuse train --model xtranslator-cost`: the phone matcher's learned cost (issue 4).
PHONE_COST_MODEL = "xtranslator-cost"


@dataclass(frozen=True, kw_only=True)
class TrainConfig(Config):
    """Training settings.

    Attributes:
        epochs: maximum epochs; patience: epochs without a better validation loss before
            stopping (larger trains longer on a plateau); min_delta: the relative decrease
            that counts as better (larger stops sooner).
        batch_size: windows per optimiser step (global, over all ranks).
        lr, lr_gamma: Adam learning rate and its per-epoch exponential decay.
        weight_decay: Adam L2 penalty; grad_clip: max gradient norm (0: off).
        seed: seeds the model init, shuffling, masks and noise.
        val_fraction: share of scenes held out when no validation data is given.
        max_minutes: wall-clock budget of the whole run, the time before a --resume
            included; training stops after the epoch that passes it (0: none).
        device: "cpu" or "cuda[:i]".
        group_batches: batch the windows of one scene window together (HiVT-lite's
            cross-agent attention needs partners in the batch).
        ema: decay of the exponential moving average of the weights that is validated,
            kept as the best state and shipped (as diffusion models are trained), with the
            usual warm-up min(ema, (1 + n) / (10 + n)) after n optimiser steps; 0: off (the
            raw weights). Higher averages over more steps (smoother, slower to follow).
            The raw weights keep training and are in the training state for --resume.
    """

    epochs: int = bounded(30, 1, 100000, integer=True)
    patience: int = bounded(5, 1, 100000, integer=True)
    min_delta: float = bounded(1e-3, 0.0, 1.0)
    batch_size: int = bounded(256, 1, 65536, integer=True)
    lr: float = bounded(1e-3, 1e-7, 1.0)
    lr_gamma: float = bounded(0.98, 0.5, 1.0)
    weight_decay: float = bounded(0.0, 0.0, 1.0)
    grad_clip: float = bounded(1.0, 0.0, 1e6)
    seed: int = bounded(0, 0, 2**31 - 1, integer=True)
    val_fraction: float = bounded(0.1, 0.0, 0.9)
    max_minutes: float = bounded(0.0, 0.0, 1e6)
    device: str = "cpu"
    group_batches: bool = False
    ema: float = bounded(0.999, 0.0, 0.99999)

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields


@dataclass
class TrainResult:
    best_val: float
    epochs_run: int
    stopped_early: bool
    history: list[dict]
    path: Path | None
    model: nn.Module | None = None  # the trained network, best weights loaded, eval mode


def _rank_world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _tensors(windows: Windows, device: torch.device) -> dict[str, torch.Tensor]:
    return {
        "layouts": torch.as_tensor(windows.layouts, dtype=torch.float32, device=device),
        "phone": torch.as_tensor(windows.phone, dtype=torch.float32, device=device),
        "group": torch.as_tensor(windows.group, dtype=torch.long, device=device),
    }


def _batches(
    n: int, batch_size: int, gen: torch.Generator, group: torch.Tensor | None
) -> list[torch.Tensor]:
    """Index batches of one epoch; with `group`, whole groups are kept together."""
    if group is None:
        perm = torch.randperm(n, generator=gen)
        return [perm[i : i + batch_size] for i in range(0, n, batch_size)]
    groups = torch.unique(group.cpu())
    order = groups[torch.randperm(len(groups), generator=gen)]
    members = {int(g): torch.nonzero(group.cpu() == g).flatten() for g in order}
    out, cur, size = [], [], 0
    for g in order.tolist():
        cur.append(members[g])
        size += len(members[g])
        if size >= batch_size:
            out.append(torch.cat(cur))
            cur, size = [], 0
    if cur:
        out.append(torch.cat(cur))
    return out


def _model_inputs(
    model: nn.Module,
    norm: Normalizer,
    data: dict,
    idx: torch.Tensor,
    mask: torch.Tensor,
    base_raw: np.ndarray | None = None,
) -> dict:
    """The loss inputs of windows `idx` under `mask`; `base_raw` (len(idx), T, 5) the raw
    PDR base (pdr_base), mapped here into the model space (the "base" entry; else None)."""
    cfg = model.cfg  # type: ignore[attr-defined]
    prep = norm.prepare(data["layouts"][idx], mask, data["phone"][idx], absolute=not cfg.use_visual)
    base = None if base_raw is None else to_model_space(norm, base_raw, prep.anchor)
    size_factor = getattr(model, "size_factor", None)
    size = size_factor(prep.anchor) if (size_factor is not None and not prep.absolute) else None
    return {
        "x": prep.x,
        "mask": mask,
        "phone": prep.phone,
        "context": prep.context,
        "group": data["group"][idx],
        "base": base,
        "size": size,
    }


def _loss_kwargs(inp: dict) -> dict:
    """Keyword arguments of the loss; `base` and `size` only where given (the baselines take
    neither)."""
    kw = {"context": inp["context"], "group": inp["group"]}
    for key in ("base", "size"):
        if inp[key] is not None:
            kw[key] = inp[key]
    return kw


def pdr_source(model: nn.Module, windows: Windows) -> PdrBaseSource | None:
    """The PDR base source of `windows` when `model` is relative to one (`base_kind` "pdr")
    and some window can have it (a camera and the IMU channels); else None."""
    if not getattr(model, "pdr_base", False):
        return None
    src = PdrBaseSource(windows)
    return src if src.available else None


@torch.no_grad()
def evaluate_loss(
    model: nn.Module,
    norm: Normalizer,
    windows: Windows,
    *,
    seed: int = 12345,
    batch_size: int = 512,
) -> float:
    """Mean training loss on fixed RMS masks and fixed noise (deterministic), model in eval mode."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    data = _tensors(windows, device)
    src = pdr_source(model, windows)
    gen = torch.Generator().manual_seed(seed)
    total, count = 0.0, 0
    for i in range(0, len(windows), batch_size):
        idx = torch.arange(i, min(i + batch_size, len(windows)), device=device)
        mask = model.training_mask(len(idx), gen).to(device)  # type: ignore[attr-defined]
        raw = None if src is None else src.raw(idx.cpu().numpy(), mask.cpu().numpy())
        inp = _model_inputs(model, norm, data, idx, mask, raw)
        loss = model.loss(inp["x"], inp["mask"], inp["phone"], generator=gen, **_loss_kwargs(inp))  # type: ignore[attr-defined]
        total += float(loss) * len(idx)
        count += len(idx)
    model.train(was_training)
    return total / max(count, 1)


class _Ema:
    """Exponential moving average of a model's state (float tensors averaged, the rest
    copied), with the warm-up decay min(decay, (1 + n) / (10 + n)) after n updates."""

    def __init__(self, model: nn.Module, decay: float) -> None:
        self.decay, self.updates = decay, 0
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        cur = model.state_dict()
        avg = [k for k, v in self.state.items() if v.is_floating_point()]
        torch._foreach_lerp_([self.state[k] for k in avg], [cur[k].detach() for k in avg], 1.0 - d)
        for k, v in self.state.items():
            if not v.is_floating_point():
                v.copy_(cur[k])

    @torch.no_grad()
    def evaluate(self, model: nn.Module, fn: Callable[[], float]) -> float:
        """fn() with the averaged weights loaded into `model`; the raw weights put back."""
        raw = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.state)
        try:
            return fn()
        finally:
            model.load_state_dict(raw)


def _rng_state(gen: torch.Generator) -> dict:
    return {"generator": gen.get_state(), "torch": torch.get_rng_state()}


def train(
    name: str,
    train_windows: Windows,
    val_windows: Windows,
    *,
    model_overrides: dict | None = None,
    cfg: TrainConfig = TrainConfig(),
    window: WindowConfig | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    data_description: dict | None = None,
    progress: bool = True,
    normalizer: Normalizer | None = None,
) -> TrainResult:
    """Train model `name` ("ltrajdiff", "mid" or a baseline) and write checkpoint `out`.

    Args:
        train_windows / val_windows: windows (the normaliser is fitted on train_windows,
            unless `normalizer` is given).
        model_overrides: config fields (e.g. {"use_lem": False}); length and phone_dim are
            set from the data. base_kind "pdr" (the default) becomes "internal" when no
            training window can have the PDR base (no scene camera with a height, or no IMU
            channel), so the checkpoint says which base the model learned over.
        resume: continue from the training state stored in `out` (ValueError when the
            stored run does not match this model / data shape).
    Returns:
        TrainResult; the checkpoint at `out` holds the best weights.
    """
    if len(train_windows) == 0:
        raise ValueError("no training windows")
    if len(val_windows) == 0:
        raise ValueError("no validation windows (give validation data or a larger val_fraction)")
    rank, world = _rank_world()
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda asked for, but torch has no CUDA device here")
    overrides = {**(model_overrides or {}), "length": train_windows.length,
                 "phone_dim": len(train_windows.channels)}  # fmt: skip
    model_cfg = make_config(name, **overrides)
    if (
        getattr(model_cfg, "base_kind", None) == "pdr"
        and not PdrBaseSource(train_windows).available
    ):
        # no training window can have the PDR base (no camera with a height, or no IMU
        # channel): the model learns over the internal base, so it is saved as what it is
        # (a "pdr" checkpoint would switch to a base it never saw where a camera is given)
        model_cfg = dataclasses.replace(model_cfg, base_kind="internal")
        if progress and rank == 0:
            print(f"{name}: the training windows have no camera / IMU for the PDR base; "
                  "training with base_kind 'internal'", file=sys.stderr)  # fmt: skip
    window = window or WindowConfig(length=train_windows.length, channels=train_windows.channels)
    torch.manual_seed(cfg.seed)
    model = build_model(name, model_cfg).to(device)
    norm = normalizer or Normalizer.fit(train_windows, seed=cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_gamma)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    history: list[dict] = []
    start_epoch, best_val, bad_epochs = 0, math.inf, 0
    best_state = copy.deepcopy(model.state_dict())
    out = Path(out) if out is not None else None
    if resume:
        if out is None or not out.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint at {out}")
        payload = read_payload(out)
        ts = payload.get("train_state")
        if payload["model"] != name or ts is None:
            raise ValueError(
                f"{out}: holds model {payload['model']!r} without a training state for {name!r}"
            )
        if config_dict(name, payload["config"]) != config_dict(name, model_cfg.to_dict()):
            raise ValueError(f"{out}: model config differs from this run; cannot resume")
        norm = Normalizer.from_dict(payload["normalizer"])
        model.load_state_dict(ts["model"])
        opt.load_state_dict(ts["optimizer"])
        sched.load_state_dict(ts["lr_scheduler"])
        gen.set_state(ts["rng"]["generator"])
        torch.set_rng_state(ts["rng"]["torch"])
        best_state = payload["state_dict"]
        start_epoch, best_val, bad_epochs = (
            int(ts["epoch"]),
            float(ts["best_val"]),
            int(ts["bad_epochs"]),
        )
        history = json.loads(ts["history"])
    ema = _Ema(model, cfg.ema) if cfg.ema > 0 else None
    if resume and ema is not None:
        if "ema" in ts:  # else a training state from before the average: start it here
            ema.state = {k: v.clone() for k, v in ts["ema"]["state"].items()}
            ema.updates = int(ts["ema"]["updates"])
    net: nn.Module = model
    if world > 1:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    data = _tensors(train_windows, device)
    src = pdr_source(model, train_windows)  # the PDR base (base_kind "pdr"), else None
    # the budget counts the whole run: a resumed run starts at the seconds already spent
    t_start = time.monotonic() - (float(history[-1]["seconds"]) if history else 0.0)
    stopped_early = False
    epoch = start_epoch
    desc = {"train_windows": len(train_windows), "val_windows": len(val_windows),
            **(data_description or {}), "train": asdict(cfg)}  # fmt: skip
    for epoch in range(start_epoch, cfg.epochs):
        if bad_epochs >= cfg.patience:
            stopped_early = True
            break
        model.train()
        batches = _batches(len(train_windows), cfg.batch_size, gen,
                           data["group"] if cfg.group_batches else None)  # fmt: skip
        bar = batches
        if progress and rank == 0:
            from tqdm import tqdm

            bar = tqdm(
                batches, desc=f"{name} epoch {epoch + 1}/{cfg.epochs}", leave=False, file=sys.stderr
            )
        total, count = 0.0, 0
        # the masks and noise seeds of the whole epoch, drawn up front in the order the
        # batches use them (the same stream as drawing them batch by batch), so that the PDR
        # base of all the epoch's windows is computed in one call per scene (camera)
        part = slice(rank, None, world)  # this rank's share of the global batch
        draws = []
        for idx in batches:
            mask_all = model.training_mask(len(idx), gen)  # same draws on every rank
            seed = int(torch.randint(0, 2**62, (1,), generator=gen))
            draws.append((mask_all[part], seed))
        bases: list = [None] * len(batches)
        if src is not None:
            t_base = time.monotonic()
            flat_idx = torch.cat([idx[part] for idx in batches]).numpy()
            flat_mask = torch.cat([m for m, _ in draws]).numpy()
            raw = src.raw(flat_idx, flat_mask)
            bounds = np.cumsum([0] + [len(idx[part]) for idx in batches])
            bases = [raw[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
            base_seconds = time.monotonic() - t_base
        for j, idx in enumerate(bar):
            mask_p, seed = draws[j]
            step_gen = torch.Generator().manual_seed(seed)
            idx_r, mask_r = idx[part].to(device), mask_p.to(device)
            if len(idx_r) == 0:
                continue
            inp = _model_inputs(model, norm, data, idx_r, mask_r, bases[j])
            loss = net(inp["x"], inp["mask"], inp["phone"], generator=step_gen,
                       **_loss_kwargs(inp))  # fmt: skip
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            if ema is not None:
                ema.update(model)
            total += float(loss.detach()) * len(idx_r)
            count += len(idx_r)
        sched.step()
        if ema is None:
            val = evaluate_loss(model, norm, val_windows)
        else:
            val = ema.evaluate(model, lambda: evaluate_loss(model, norm, val_windows))
        improved = val < best_val * (1.0 - cfg.min_delta) if math.isfinite(best_val) else True
        if improved:
            best_val, bad_epochs = val, 0
            best_state = copy.deepcopy(model.state_dict() if ema is None else ema.state)
        else:
            bad_epochs += 1
        history.append({"epoch": epoch + 1, "train_loss": total / max(count, 1), "val_loss": val,
                        "lr": opt.param_groups[0]["lr"], "seconds": round(time.monotonic() - t_start, 2)})  # fmt: skip
        if src is not None:
            history[-1]["pdr_base_seconds"] = round(base_seconds, 2)
        if progress and rank == 0:
            print(f"{name} epoch {epoch + 1}: train {history[-1]['train_loss']:.4f} val {val:.4f}"
                  f"{' *' if improved else ''}", file=sys.stderr)  # fmt: skip
        if out is not None and rank == 0:
            train_state = {
                "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                "optimizer": opt.state_dict(), "lr_scheduler": sched.state_dict(),
                "rng": _rng_state(gen), "epoch": epoch + 1, "best_val": best_val,
                "bad_epochs": bad_epochs, "history": json.dumps(history),
            }  # fmt: skip
            if ema is not None:
                train_state["ema"] = {"state": {k: v.detach().cpu() for k, v in ema.state.items()},
                                      "updates": ema.updates}  # fmt: skip
            save_checkpoint(out, name=name, model=model, normalizer=norm, window=window,
                            data=desc, train_state=train_state, state_dict=best_state)  # fmt: skip
        if cfg.max_minutes and time.monotonic() - t_start > 60 * cfg.max_minutes:
            epoch += 1
            break
    else:
        epoch = cfg.epochs
    if world > 1:
        dist.barrier()
    model.load_state_dict(best_state)
    model.eval()
    return TrainResult(
        best_val, epoch - start_epoch if history else 0, stopped_early, history, out, model
    )


# ----------------------------------------------------------------------------- command line
def parse_overrides(items: Sequence[str]) -> dict:
    """["d_model=32", "use_lem=false"] -> {"d_model": 32, "use_lem": False}."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        low = value.strip().lower()
        if low in ("true", "false"):
            out[key] = low == "true"
            continue
        try:
            out[key] = int(value)
        except ValueError:
            try:
                out[key] = float(value)
            except ValueError:
                out[key] = value
    return out


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        default="ltrajdiff",
        choices=(*MODEL_NAMES, PHONE_COST_MODEL),
        help="model to train: the predictor or one of its baselines, or xtranslator-cost (the "
        "phone matcher's learned camera-to-phone cost, trackfuse.association.xtranslator; "
        "xtranslator is the gap-filling baseline)",
    )
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="sequence folder(s) (simulate-corpus or converted Vi-Fi)",
    )
    p.add_argument(
        "--val-data",
        nargs="+",
        default=None,
        help="validation folders (default: hold out scenes of --data)",
    )
    p.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument(
        "--patience", type=int, default=5, help="epochs without improvement before stopping"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--max-minutes", type=float, default=0.0, help="stop after the epoch passing this budget"
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    p.add_argument("--resume", action="store_true", help="continue the run stored in --out")
    p.add_argument("--window", type=int, default=50, help="window length T (frames)")
    p.add_argument("--stride", type=int, default=10, help="frames between window starts")
    p.add_argument("--frame-rate", type=float, default=10.0, help="model frame rate (Hz)")
    p.add_argument(
        "--channels",
        default="all",
        help="phone channels: all, imu, wifi, bearing (all + the calibrated bearing relative "
        "to the camera, trackfuse.channels.BEARING_CHANNELS), or a comma list",
    )
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="model config fields, e.g. d_model=32 use_lem=false")  # fmt: skip
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave the default)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def parse_channels(text: str) -> tuple[str, ...]:
    from trackfuse.channels import (
        BEARING_PHONE_CHANNELS,
        IMU_CHANNELS,
        PHONE_CHANNELS,
        WIFI_CHANNELS,
    )

    presets = {"all": PHONE_CHANNELS, "imu": IMU_CHANNELS, "wifi": WIFI_CHANNELS,
               "bearing": BEARING_PHONE_CHANNELS}  # fmt: skip
    if text in presets:
        return tuple(presets[text])
    return tuple(c.strip() for c in text.split(",") if c.strip())


def run_from_args(args: argparse.Namespace) -> int:
    """The body of `trackfuse train` and of `python -m trackfuse.predictor.train`."""
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.model == PHONE_COST_MODEL:
        from trackfuse.association.xtranslator import train_xtranslator

        res = train_xtranslator(
            args.data, args.out, val_data=args.val_data, epochs=args.epochs, seed=args.seed,
            max_minutes=args.max_minutes or 0.0, progress=not args.quiet,
        )  # fmt: skip
        print(
            f"{PHONE_COST_MODEL}: wrote {args.out} in {res.seconds:.1f} s (mean cost per frame: "
            f"owner {res.owner_cost:.3f}, other phones {res.other_cost:.3f})"
        )
        return 0
    world = int(os.environ.get("WORLD_SIZE", "1"))
    created = False
    if world > 1 and not dist.is_initialized():
        created = True
        backend = "nccl" if args.device.startswith("cuda") else "gloo"
        dist.init_process_group(backend)
        if args.device.startswith("cuda"):
            args.device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    try:
        window = WindowConfig(length=args.window, stride=args.stride, frame_rate_hz=args.frame_rate,
                              channels=parse_channels(args.channels))  # fmt: skip
        cfg = TrainConfig(epochs=args.epochs, patience=args.patience, batch_size=args.batch_size, lr=args.lr,
                          seed=args.seed, max_minutes=args.max_minutes, device=args.device,
                          group_batches=args.model == "hivt")  # fmt: skip
        windows = load_windows(args.data, window)
        if args.val_data:
            train_w, val_w = windows, load_windows(args.val_data, window)
        else:
            train_w, val_w = split_by_scene(windows, cfg.val_fraction, cfg.seed)
        desc = {"data": [str(Path(d)) for d in args.data],
                "val_data": [str(Path(d)) for d in args.val_data] if args.val_data else "held-out scenes",
                "scenes": len(windows.scenes)}  # fmt: skip
        result = train(args.model, train_w, val_w, model_overrides=parse_overrides(args.set), cfg=cfg,
                       window=window, out=args.out, resume=args.resume, data_description=desc,
                       progress=not args.quiet)  # fmt: skip
        if _rank_world()[0] == 0:
            print(f"{args.model}: best validation loss {result.best_val:.4f} after "
                  f"{len(result.history)} epochs -> {args.out}")  # fmt: skip
    finally:
        if created and dist.is_initialized():
            dist.destroy_process_group()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m trackfuse.predictor.train", description=__doc__.splitlines()[0]
    )
    add_train_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

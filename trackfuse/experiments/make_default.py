"""Train the shipped default checkpoint, predictor/weights/ltrajdiff.pt, with one command:

    python -m trackfuse.experiments.make_default [--corpus runs/corpus] [--minutes 25]

It simulates the training and validation corpus with trackfuse.sim (if not there yet; scenes
already written are kept), trains LTrajDiff with `DEFAULT_OVERRIDES` on `--threads` threads
(default 1) within the time budget (early stopping, the best epoch kept), evaluates it on the
validation windows (DDIM 5 and 10 steps from noise and DDIM 5 from x_T = 0, RMS masks, each
scene's camera for the PDR base; linear interpolation and PDR alone on the same windows for
reference), and writes the checkpoint plus a model card (predictor/weights/ltrajdiff.json:
command, data, minutes, metrics). Seeded: the same command gives the same corpus and, on the
same machine and thread count, the same weights.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from trackfuse.channels import BEARING_PHONE_CHANNELS
from trackfuse.io.atomic import atomic_write_text
from trackfuse.predictor.checkpoint import DEFAULT_WEIGHTS
from trackfuse.predictor.train import TrainConfig, train
from trackfuse.predictor.windows import WindowConfig, load_windows

#: the model config of the shipped checkpoint (everything else: LTrajDiffConfig defaults; the
#: residual fields are spelled out although they are the defaults, so the card shows them).
#: base_kind "pdr" + size_scale_px 80 (val windows, DDIM 5 from x_T = 0): MSE-T 373 px² /
#: IoU-D 0.918, against 456 / 0.903 for the internal base (the previous checkpoint) and
#: 377 / 0.885 for the PDR base without the size scaling (same 28-minute budget)
DEFAULT_OVERRIDES: dict = {"prediction_type": "sample", "residual": True,
                           "base_extrapolation": "velocity", "base_max_offset": 2.0,
                           "seen_loss_weight": 0.3, "residual_scale": 0.1,
                           "base_kind": "pdr", "size_scale_px": 80.0}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m trackfuse.experiments.make_default", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--corpus", default="runs/corpus", help="where the simulated corpus is (or is written)"
    )
    p.add_argument("--train-scenes", type=int, default=30)
    p.add_argument("--val-scenes", type=int, default=4)
    p.add_argument("--minutes", type=float, default=25.0, help="training budget (wall clock)")
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: oversubscribed cores make more threads slower)",
    )
    p.add_argument(
        "--batch-size", type=int, default=64, help="small batches: more steps per CPU minute"
    )
    p.add_argument(
        "--random-north",
        action="store_true",
        help="simulate the corpus with a compass north per scene (simulate-corpus "
        "--random-north), so no model can learn a fixed camera's north from the compass",
    )
    p.add_argument(
        "--heading",
        action="store_true",
        help="train on the phone's calibrated bearing relative to the camera too (the "
        "bearing channels, trackfuse.channels.BEARING_CHANNELS): the PDR base then walks "
        "along it from a single seen box",
    )
    p.add_argument("--out", default=str(DEFAULT_WEIGHTS))
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.monotonic()
    from trackfuse.sim import simulate_corpus

    corpus = Path(args.corpus)
    simulate_corpus(corpus, "train", args.train_scenes, video=False, random_north=args.random_north)
    simulate_corpus(corpus, "val", args.val_scenes, video=False, random_north=args.random_north)
    window = WindowConfig(channels=BEARING_PHONE_CHANNELS) if args.heading else WindowConfig()
    train_w = load_windows(corpus / "train", window)
    val_w = load_windows(corpus / "val", window)
    t_data = time.monotonic() - t0
    budget = max(1.0, args.minutes - t_data / 60.0)
    cfg = TrainConfig(
        epochs=args.epochs,
        patience=8,
        batch_size=args.batch_size,
        seed=args.seed,
        max_minutes=budget,
    )
    res = train("ltrajdiff", train_w, val_w, model_overrides=DEFAULT_OVERRIDES, cfg=cfg, window=window,
                out=args.out, data_description={"corpus": str(corpus), "train_scenes": args.train_scenes,
                                                "val_scenes": args.val_scenes, "simulator": "trackfuse.sim",
                                                "random_north": args.random_north, "heading": args.heading})  # fmt: skip
    from trackfuse.experiments.predictor import REFERENCE, evaluate, fixed_masks
    from trackfuse.predictor.infiller import PredictorInfiller

    masks = fixed_masks(len(val_w), val_w.length, "random")
    metrics = {f"val_metrics_ddim{steps}_hidden_frames": evaluate(PredictorInfiller(args.out, steps=steps), val_w, masks)
               for steps in (10, 5)}  # fmt: skip
    metrics["val_metrics_ddim5_zero_start_hidden_frames"] = evaluate(
        PredictorInfiller(args.out, steps=5, x_T="zero"), val_w, masks
    )
    for ref in ("linear", "pdr"):
        metrics[f"val_{ref}_hidden_frames"] = evaluate(REFERENCE[ref](), val_w, masks)
    card = {
        "command": "python -m trackfuse.experiments.make_default "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "model": "ltrajdiff",
        "license": "Apache-2.0",
        "license_note": "made by the trackfuse project with its own code (trackfuse.experiments.make_default) on its own simulator's corpus (trackfuse.sim); no third-party data or weights; see LICENSE beside this file",
        "overrides": DEFAULT_OVERRIDES,
        "channels": list(window.channels),
        "random_north": args.random_north,
        "train_windows": len(train_w),
        "val_windows": len(val_w),
        "epochs": len(res.history),
        "best_val_loss": res.best_val,
        "minutes_total": round((time.monotonic() - t0) / 60.0, 1),
        "threads": args.threads,
        **metrics,
        "units": "mse_t: px^2 (cx, cy, w, h) + m^2 (depth); iou_d unclamped",
    }
    atomic_write_text(Path(args.out).with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    print(json.dumps(card, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

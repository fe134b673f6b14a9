"""`python -m benchmarks.predictor_eval --corpus DIR [--checkpoint CKPT ...]`: the README's
LTrajDiff table.

On the simulated test (and val) windows of DIR (`trackfuse simulate-corpus DIR --split test
--n 4`; `--split val --n 4` for the val rows), every filler fills the same windows under the
same fixed masks of `trackfuse.experiments.predictor.fixed_masks` (random obstruction, 10 of
50 and 1 of 50 frames seen) and is scored on the hidden frames: MSE-T in px² (cx, cy, w, h)
+ m² (depth), IoU-D unclamped and clamped. Fillers: linear, Kalman/RTS and PDR (phone dead
reckoning, trackfuse.fill.pdr, with each scene's camera; linear past its 3 s extrapolation) —
the experiments' references —, "base" (the residual base of the first checkpoint alone, i.e.
its sample with r = 0: with `base_kind` "pdr" the PDR fill for cx, cy, h) and every checkpoint
with DDIM 5 and 10 steps from x_T ~ N(0, I), and from x_T = 0 ("zero": deterministic, the
PredictorInfiller default for one sample) (`--ddpm`: also DDPM
with every training step, slow: about 3 minutes per setting for 515 windows on one thread).
Every filler gets each window's scene camera (`evaluate`). Speed: milliseconds per batch of
32 windows (random masks, one scene: the tracker's batch), with the PDR base where the
checkpoint has one, best of 3 (DDPM: 1 run). Writes OUT/predictor_eval.json and prints one
line per row. One thread, seeded: the same command gives the same numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from trackfuse.channels import PHONE_CHANNELS
from trackfuse.experiments.predictor import (
    REFERENCE,
    WithCameras,
    _time_fill,
    evaluate,
    fixed_masks,
)
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.predictor.checkpoint import DEFAULT_WEIGHTS, Checkpoint, load_checkpoint
from trackfuse.predictor.infiller import PredictorInfiller
from trackfuse.predictor.pdr_base import full_phone, pdr_base_raw, to_model_space
from trackfuse.predictor.windows import WindowConfig, Windows, load_windows


class BaseInfiller(Infiller):
    """The residual base of a checkpoint alone (its sample with r = 0): linear interpolation
    between the seen frames and the configured extrapolation beyond them, in its normalised
    space; with `base_kind` "pdr" (and cameras, `fill_with_cameras`) the PDR fill for cx, cy,
    h (trackfuse.predictor.pdr_base)."""

    name = "base"

    def __init__(self, ckpt: Checkpoint) -> None:
        self.ckpt = ckpt

    def fill(self, batch: InfillBatch) -> InfillResult:
        return self.fill_with_cameras(batch, [None] * batch.shape[0])

    @torch.inference_mode()
    def fill_with_cameras(self, batch: InfillBatch, cameras: list) -> InfillResult:
        seen = batch.mask & batch.valid & np.isfinite(batch.layouts).all(axis=2)
        lay = torch.as_tensor(np.where(seen[..., None], batch.layouts, 0.0), dtype=torch.float32)
        mask = torch.as_tensor(seen)
        norm = self.ckpt.normalizer
        phone = torch.zeros(*mask.shape, len(norm.channels))
        prep = norm.prepare(lay, mask, phone)
        model = self.ckpt.model
        external = None
        if getattr(model, "pdr_base", False) and batch.phone is not None:
            raw = pdr_base_raw(batch.layouts, seen, batch.times,
                               full_phone(batch.phone, PHONE_CHANNELS), cameras)  # fmt: skip
            external = to_model_space(norm, raw, prep.anchor)
        base = model.base(torch.nan_to_num(prep.x), mask, external)  # type: ignore[attr-defined]
        out = norm.output(base, prep).numpy().astype(np.float64)
        out = np.where(seen[..., None], batch.layouts, out)
        out[~seen.any(axis=1)] = np.nan
        return InfillResult(out)


def _masks(w: Windows) -> dict[str, np.ndarray]:
    t = w.length
    return {kind: fixed_masks(len(w), t, kind) for kind in ("random", f"10_of_{t}", f"1_of_{t}")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.predictor_eval", description=__doc__)
    p.add_argument("--corpus", required=True, help="folder with test/ (and val/) scenes")
    p.add_argument("--checkpoint", nargs="+", default=[str(DEFAULT_WEIGHTS)])
    p.add_argument("--splits", nargs="+", default=["test", "val"])
    p.add_argument("--ddpm", action="store_true", help="also DDPM (every step; slow)")
    p.add_argument("--out", default="runs/predictor_eval")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    ckpts = {f"{i}:{Path(c).name}": load_checkpoint(c) for i, c in enumerate(args.checkpoint)}
    first = next(iter(ckpts.values()))
    results: dict = {"units": "mse_t: px^2 (cx, cy, w, h) + m^2 (depth), hidden frames; "
                     "iou_d unclamped, iou_d_clamped floored at 0.1"}  # fmt: skip
    for split in args.splits:
        folder = Path(args.corpus) / split
        if not folder.is_dir():
            continue
        w = load_windows(folder, WindowConfig())
        fillers: dict[str, Infiller] = {"linear": REFERENCE["linear"](),
                                        "kalman": REFERENCE["kalman"](), "pdr": REFERENCE["pdr"](),
                                        "base": BaseInfiller(first)}  # fmt: skip
        for name, ck in ckpts.items():
            fillers[f"{name} DDIM 5"] = PredictorInfiller(ck, steps=5, x_T="noise")
            fillers[f"{name} DDIM 10"] = PredictorInfiller(ck, steps=10, x_T="noise")
            fillers[f"{name} DDIM 5 zero"] = PredictorInfiller(ck, steps=5, x_T="zero")
            fillers[f"{name} DDIM 10 zero"] = PredictorInfiller(ck, steps=10, x_T="zero")
            if args.ddpm and split == "test":
                fillers[f"{name} DDPM"] = PredictorInfiller(ck, sampler="ddpm", x_T="noise")
        for label, filler in fillers.items():
            for kind, mask in _masks(w).items():
                r = evaluate(filler, w, mask)
                results[f"{split}|{label}|{kind}"] = r
                print(f"{split} ({len(w)} windows) {label:32s} {kind:9s} MSE-T {r['mse_t']:9.1f} "
                      f"IoU-D {r['iou_d']:.3f} clamped {r['iou_d_clamped']:.3f}", flush=True)  # fmt: skip
        if split == args.splits[0]:
            b = np.arange(min(32, len(w)))
            m = _masks(w)["random"][b]
            batch = InfillBatch(w.layouts[b], m, w.times[b], np.ones_like(m), w.phone[b])
            cams = [w.row_cameras()[i] for i in b]
            for label, filler in fillers.items():
                ms = _time_fill(WithCameras(filler, cams), batch,
                                repeats=1 if label.endswith("DDPM") else 3)  # fmt: skip
                results[f"speed_ms_per_32|{label}"] = ms
                print(f"ms per {len(b)} windows: {label:32s} {ms:9.1f}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "predictor_eval.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out / 'predictor_eval.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

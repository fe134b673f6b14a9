"""`python -m benchmarks.spread_calibration SEQ... [--infill ltrajdiff] [--near 5]`: is the
pipeline's per-frame spread of predicted boxes an honest standard deviation?

Runs the full pipeline (`trackfuse.pipeline.build_pipeline`, defaults of `trackfuse track`) on
each sequence folder, takes every predicted box (source `predicted`) with a finite cx spread,
matches it to the ground-truth box of that frame with the highest IoU (at least 0.3), and
prints the median of |cx error| / cx spread (pixels over pixels), split into boxes within
`--near` frames of one of the track's detections (at 10 Hz and the default 5: the spans a
learned filler fills, `model_max_span_s` 1 s) and the rest. A calibrated Gaussian spread gives
a median of 0.67 and 95 % within 2; below that the spread is on the safe side, above it too
narrow. Matching to the nearest ground-truth box leaves out predictions that drifted off
everyone (IoU < 0.3), so the figures are for boxes that follow someone.

README figures: `python -m benchmarks.spread_calibration DIR/test/campus-200000[0-2]` after
`trackfuse simulate-corpus DIR --split test --n 9 --preset campus`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from trackfuse import boxes as bx
from trackfuse.io.datasets import Sequence
from trackfuse.run import build_pipeline, run_sequence
from trackfuse.types import Source


def _best_iou(box: np.ndarray, gt_tlwh: np.ndarray) -> tuple[int, float]:
    """box (4,) [cx, cy, w, h]; gt (G, 4) [left, top, w, h] -> (index, IoU) of the best."""
    iou = bx.iou_matrix(bx.cxcywh_to_xyxy(box[None]), bx.tlwh_to_xyxy(gt_tlwh))[0]
    k = int(iou.argmax())
    return k, float(iou[k])


def ratios(seq_dir: str | Path, infill: str, near: int) -> dict[str, list[float]]:
    """|cx error| / cx spread of the matched predicted boxes of one sequence, by group."""
    seq = Sequence.open(seq_dir)
    pipe = build_pipeline(seq, infill=infill)
    run_sequence(pipe, seq)
    gt = np.loadtxt(Path(seq_dir) / "gt" / "gt.txt", delimiter=",", ndmin=2)
    by_frame: dict[int, list[np.ndarray]] = {}
    for row in gt:
        by_frame.setdefault(int(row[0]), []).append(row[2:6])
    out: dict[str, list[float]] = {"near": [], "far": []}
    for tr in pipe.finish():
        if tr.spread is None:
            continue
        src = np.asarray(tr.sources)
        seen = tr.frames[src == int(Source.DETECTED)]
        for j in np.flatnonzero(src == int(Source.PREDICTED)):
            f, sp = int(tr.frames[j]), float(tr.spread[j, 0])
            g = by_frame.get(f)
            if not g or not np.isfinite(sp) or sp <= 0 or len(seen) == 0:
                continue
            k, iou = _best_iou(tr.layouts[j, :4], np.asarray(g))
            if iou < 0.3:
                continue
            err = abs(tr.layouts[j, 0] - (g[k][0] + g[k][2] / 2))
            group = "near" if np.abs(seen - f).min() <= near else "far"
            out[group].append(err / sp)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.spread_calibration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("seqs", nargs="+", help="sequence folders with gt/gt.txt")
    p.add_argument("--infill", default="ltrajdiff", help="trackfuse track's --infill")
    p.add_argument("--near", type=int, default=5, help="frames from a detection: 'near'")
    args = p.parse_args(argv)
    allr: dict[str, list[float]] = {"near": [], "far": []}
    for s in tqdm(args.seqs, desc="sequences"):
        for k, v in ratios(s, args.infill, args.near).items():
            allr[k] += v
    for k, v in allr.items():
        a = np.asarray(v)
        if len(a) == 0:
            print(f"{k}: no matched predicted boxes")
            continue
        print(f"{k} (<= {args.near} frames from a detection)" if k == "near" else "far", end="")
        print(f": {len(a)} boxes, median |cx error| / spread {np.median(a):.2f}, "
              f"within 2 spreads {(a <= 2).mean():.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

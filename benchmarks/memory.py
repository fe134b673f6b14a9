"""`python -m benchmarks.memory [--minutes 30] [--out DIR]`: does a long run stream?

Simulates one long campus scene (no video), runs the fusion pipeline on it frame by frame
(`Pipeline.step`, phones on, linear filling) and samples the process's resident memory every
`--every` frames. `--mode stream` (default) runs the streaming tracker
(`TrackerConfig(keep_history=False)`: per-frame results only, the way a perception stack
embeds it); `--mode offline` keeps the whole-run history that `finish()` (whole tracks,
stitching, offline phone identities) needs, which grows with the sequence by design. Writes DIR/memory.json and DIR/memory.md: RSS (MiB) against the frame
number, and the growth per 10 minutes of sequence. Flat means the per-frame state is bounded;
growth that is linear in frames means some history is kept for the whole run.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def rss_mib() -> float:
    """Resident set size of this process, MiB (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    from trackfuse.io.atomic import atomic_write_text
    from trackfuse.io.datasets import Sequence
    from trackfuse.run import build_pipeline
    from trackfuse.sim import simulate_scene, write_scene

    ap = argparse.ArgumentParser(prog="python -m benchmarks.memory", description=__doc__)
    ap.add_argument("--minutes", type=float, default=30.0, help="sequence length (default 30)")
    ap.add_argument("--every", type=int, default=600, help="frames between samples")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"), help="output folder")
    ap.add_argument(
        "--mode",
        choices=("stream", "offline"),
        default="stream",
        help="stream: bounded per-frame state (default); offline: keep the history for finish()",
    )
    args = ap.parse_args(argv)
    frames = int(round(args.minutes * 60 * 10))
    with tempfile.TemporaryDirectory() as tmp:
        seq_dir = Path(tmp) / "long"
        t0 = time.perf_counter()
        write_scene(simulate_scene("campus", 0, frames=frames, render=False), seq_dir, video=False)
        sim_s = time.perf_counter() - t0
        seq = Sequence.open(seq_dir)
        from trackfuse.tracker import TrackerConfig

        cfg = TrackerConfig(keep_history=args.mode == "offline")
        pipe = build_pipeline(seq, infill="linear", phones=True, tracker_config=cfg)
        series = seq.phone_series()
        times = seq.frame_times()
        samples: list[tuple[int, float]] = [(0, rss_mib())]
        t0 = time.perf_counter()
        for k in range(1, frames + 1):
            pipe.step(None, series.frame(k - 1), float(times[k - 1]))
            if k % args.every == 0:
                samples.append((k, rss_mib()))
        pipe.flush()
        run_s = time.perf_counter() - t0
        seq.close()
    f = np.array([s[0] for s in samples], dtype=float)
    r = np.array([s[1] for s in samples])
    half = len(f) // 2
    slope = float(np.polyfit(f[half:], r[half:], 1)[0]) if len(f) - half >= 2 else float("nan")
    res = {
        "minutes": args.minutes,
        "mode": args.mode,
        "frames": frames,
        "simulate_s": round(sim_s, 1),
        "pipeline_s": round(run_s, 1),
        "pipeline_fps": round(frames / run_s, 1),
        "rss_mib": [[int(a), round(b, 1)] for a, b in samples],
        "growth_mib_per_10_min_second_half": round(slope * 6000, 2),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "memory" if args.mode == "stream" else "memory_offline"
    atomic_write_text(args.out / f"{stem}.json", json.dumps(res, indent=1) + "\n")
    rows = "\n".join(f"| {a} | {b:.1f} |" for a, b in samples)
    atomic_write_text(
        args.out / f"{stem}.md",
        f"# Memory over a {args.minutes:g}-minute campus sequence ({args.mode})\n\n"
        f"pipeline (phones, linear filling) at {res['pipeline_fps']} frames/s; growth over the "
        f"second half: {res['growth_mib_per_10_min_second_half']} MiB per 10 minutes\n\n"
        f"| frame | RSS (MiB) |\n|---|---|\n{rows}\n",
    )
    print(json.dumps({k: v for k, v in res.items() if k != "rss_mib"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

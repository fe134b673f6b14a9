"""`python -m benchmarks.sim_stats [--seeds N] [--frames N]`: the simulator's occlusion and
sensor statistics per preset (mean over seeds 0..N-1), as quoted in the README."""

from __future__ import annotations

import argparse
import json

import numpy as np

from trackfuse.sim.scene import scene_statistics, simulate_scene


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_stats", description=__doc__)
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per preset (default 5)")
    ap.add_argument("--frames", type=int, default=600, help="frames per scene (default 600)")
    args = ap.parse_args(argv)
    out: dict[str, dict[str, float]] = {}
    for preset in ("campus", "street", "crowd"):
        rows = [
            scene_statistics(simulate_scene(preset, seed, args.frames, render=False))
            for seed in range(args.seeds)
        ]
        out[preset] = {k: round(float(np.mean([r[k] for r in rows])), 4) for k in rows[0]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

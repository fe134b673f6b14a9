"""`python -m benchmarks.sim_stats [--seeds N] [--frames N] [--ftm-model NAME]`: the
simulator's occlusion and sensor statistics per preset (mean over seeds 0..N-1), as quoted in
docs/results.md."""

from __future__ import annotations

import argparse
import json

import numpy as np

from trackfuse.sim.scene import SimConfig, scene_statistics, simulate_scene
from trackfuse.sim.sensors import DEFAULT_FTM_MODEL, FTM_MODEL_NAMES, SensorConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_stats", description=__doc__)
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per preset (default 5)")
    ap.add_argument("--frames", type=int, default=600, help="frames per scene (default 600)")
    ap.add_argument("--ftm-model", choices=FTM_MODEL_NAMES, default=DEFAULT_FTM_MODEL,
                    help="the phones' FTM error model (default %(default)s)")  # fmt: skip
    args = ap.parse_args(argv)
    cfg = SimConfig(sensors=SensorConfig(ftm_model=args.ftm_model))
    out: dict[str, dict[str, float]] = {}
    for preset in ("campus", "street", "crowd"):
        rows = [
            scene_statistics(simulate_scene(preset, seed, args.frames, render=False, config=cfg))
            for seed in range(args.seeds)
        ]
        out[preset] = {k: round(float(np.mean([r[k] for r in rows])), 4) for k in rows[0]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

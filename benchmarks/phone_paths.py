"""`python -m benchmarks.phone_paths [--minutes 30] [--tracks 1000] [--phones 10]`: the cost
of the offline phone paths (`association.phone_paths.phone_posteriors`) on a long run.

Synthetic, seeded: `--tracks` tracks of 10-60 s each, spread over a `--minutes` sequence at
10 Hz, and `--phones` phones with FTM and IMU on every frame. Prints the seconds and the
process's peak resident memory (MiB), and writes them to --out as JSON when given. The
evidence is computed in blocks of tracks over the frames they span and the offset grid in
passes of bounded size, so memory grows with tracks x windows, not tracks x frames.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np


def synthetic_run(minutes: float, n_tracks: int, n_phones: int, fps: float = 10.0, seed: int = 0):  # noqa: ANN201
    """(tracks, PhoneTables, camera) of a synthetic long run."""
    from trackfuse.association.offline import PhoneTables
    from trackfuse.geometry import CameraModel
    from trackfuse.types import Track

    n_f = int(minutes * 60 * fps)
    rng = np.random.default_rng(seed)
    tracks = []
    for i in range(n_tracks):
        length = min(n_f, int(rng.uniform(10, 60) * fps))
        start = int(rng.integers(1, max(2, n_f - length + 1)))
        frames = np.arange(start, start + length)
        depth = np.clip(8 + np.cumsum(rng.normal(0, 0.05, length)), 1, 50)
        lay = np.stack([np.full(length, 640.0), np.full(length, 360.0), np.full(length, 40.0),
                        np.full(length, 100.0), depth], -1)  # fmt: skip
        zeros = np.zeros(length, np.int8)
        tracks.append(Track(i + 1, frames, lay, np.ones(length), zeros, zeros))
    ftm = np.stack([10.0 + rng.normal(0, 1, (n_phones, n_f)), np.full((n_phones, n_f), 0.5)], -1)
    tables = PhoneTables([f"phone_{j}" for j in range(n_phones)], np.arange(n_f) / fps,
                         rng.normal(0, 1, (n_phones, n_f, 19)), ftm,
                         np.full((n_phones, n_f), np.nan), np.zeros((n_phones, n_f)))  # fmt: skip
    return tracks, tables, CameraModel.default(1280, 720)


def main(argv: list[str] | None = None) -> int:
    from trackfuse.association.phone_paths import PathConfig, phone_posteriors

    ap = argparse.ArgumentParser(prog="python -m benchmarks.phone_paths", description=__doc__)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--tracks", type=int, default=1000)
    ap.add_argument("--phones", type=int, default=10)
    ap.add_argument("--out", default=None, help="folder for phone_paths.json")
    ap.add_argument("--learned-weight", type=float, default=None,
                    help="PathConfig.learned_weight (default: PathConfig's default; 0 leaves "
                         "the learned term out)")  # fmt: skip
    a = ap.parse_args(argv)
    cfg = PathConfig() if a.learned_weight is None else PathConfig(learned_weight=a.learned_weight)
    tracks, tables, cam = synthetic_run(a.minutes, a.tracks, a.phones)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0 = time.perf_counter()
    phone_posteriors(tracks, tables, cam, frame_rate=10.0, config=cfg)
    secs = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    doc = {"minutes": a.minutes, "tracks": a.tracks, "phones": a.phones,
           "learned_weight": cfg.learned_weight,
           "seconds": round(secs, 2), "peak_rss_mib": round(peak), "rss_before_mib": round(base)}  # fmt: skip
    print(json.dumps(doc))
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "phone_paths.json").write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

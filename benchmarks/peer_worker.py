"""Run a peer tracker (roboflow `trackers` 2.6.1) on detections; executed by the peers' venv.

    .venv-peers/bin/python benchmarks/peer_worker.py IN.npz OUT.npz

IN.npz: tracker (str: "bytetrack" | "botsort"), frame_rate (float), num_frames (int),
frames (N,) 1-based, xyxy (N, 4) pixels, scores (N,) in [0, 1].
OUT.npz: frames (M,), ids (M,), xyxy (M, 4): the confirmed tracks' boxes per frame;
update_ms (num_frames,): wall time of each update() call (time.perf_counter).

This file imports only numpy, supervision and trackers (never trackfuse), so that it runs in
the peers' environment. Default settings of each tracker are used, with frame_rate passed;
BoT-SORT's camera-motion compensation is off (it needs the images, which the benchmark does
not decode).
"""

from __future__ import annotations

import sys
import time

import numpy as np


def main(argv: list[str]) -> int:
    import supervision as sv
    from trackers import BoTSORTTracker, ByteTrackTracker

    src, dst = argv
    data = np.load(src, allow_pickle=False)
    name = str(data["tracker"])
    rate = float(data["frame_rate"])
    n = int(data["num_frames"])
    frames, xyxy, scores = data["frames"], data["xyxy"], data["scores"]
    if name == "bytetrack":
        tracker = ByteTrackTracker(frame_rate=rate)
    elif name == "botsort":
        tracker = BoTSORTTracker(frame_rate=rate, enable_cmc=False)
    else:
        raise SystemExit(f"unknown peer tracker {name!r}")
    order = np.argsort(frames, kind="stable")
    frames, xyxy, scores = frames[order], xyxy[order], scores[order]
    bounds = np.searchsorted(frames, np.arange(1, n + 2))
    out_f, out_i, out_b = [], [], []
    ms = np.zeros(n)
    for k in range(n):
        lo, hi = bounds[k], bounds[k + 1]
        det = sv.Detections(
            xyxy=xyxy[lo:hi].astype(np.float32),
            confidence=scores[lo:hi].astype(np.float32),
            class_id=np.zeros(hi - lo, dtype=int),
        )
        t0 = time.perf_counter()
        res = tracker.update(det)
        ms[k] = (time.perf_counter() - t0) * 1e3
        ids = np.asarray(res.tracker_id if res.tracker_id is not None else [], dtype=np.int64)
        keep = ids >= 0
        if keep.any():
            out_f.append(np.full(int(keep.sum()), k + 1))
            out_i.append(ids[keep])
            out_b.append(np.asarray(res.xyxy, dtype=np.float64)[keep])
    np.savez(
        dst,
        frames=np.concatenate(out_f) if out_f else np.zeros(0, np.int64),
        ids=np.concatenate(out_i) if out_i else np.zeros(0, np.int64),
        xyxy=np.concatenate(out_b) if out_b else np.zeros((0, 4)),
        update_ms=ms,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Embedding trackfuse's per-frame API in a perception loop, the way a robot or vehicle stack
would: detections and phone packets arrive as messages, at irregular times, some late, and one
phone drops out.

    python examples/perception_stack.py [SEQ_DIR] [--lag 5] [--seed 0]

SEQ_DIR is any sequence folder with det/det.txt and phones/*.csv (default: a simulated campus
scene written to a temporary folder). The folder only feeds the message queue; the loop itself
sees nothing but messages:

- a detection message per camera frame, stamped with a jittered capture time;
- phone packets (IMU samples, Wi-Fi FTM readings), delivered with a random network delay, so
  some arrive after the frame they belong to was processed (they still count for later frames:
  the Wi-Fi reading is held, the IMU sample joins the next averaging window);
- one phone stops sending half-way (its track stops being extended once it is silent).

`PhoneInbox` keeps the packets received so far and resamples them onto each frame time with
trackfuse.io.phones' own rules (PhoneStream.on_frames), so online and offline readings agree.
"""

from __future__ import annotations

import argparse
import heapq
import sys
import tempfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trackfuse.association.matcher import PhoneMatcher
from trackfuse.fill.classic import LinearInfiller
from trackfuse.io import datasets as ds
from trackfuse.pipeline import Pipeline, PipelineConfig
from trackfuse.tracker import Tracker, TrackerConfig
from trackfuse.types import Detections, PhoneFrame, Source, State


@dataclass
class PhoneInbox:
    """Phone packets received so far (kept for `keep_s` seconds), resampled on demand."""

    keep_s: float = 3.0
    imu: deque = field(default_factory=deque)  # (t, phone, values19)
    wifi: deque = field(default_factory=deque)  # (t, phone, range, std, rssi)

    def add_imu(self, t: float, phone: str, values: np.ndarray) -> None:
        self.imu.append((t, phone, values))

    def add_wifi(self, t: float, phone: str, rng: float, std: float, rssi: float) -> None:
        self.wifi.append((t, phone, rng, std, rssi))

    def frame(self, t: float, dt: float) -> PhoneFrame | None:
        """The PhoneFrame at frame time t (frame interval dt), from what has arrived."""
        for q in (self.imu, self.wifi):
            while q and q[0][0] < t - self.keep_s:
                q.popleft()
        imu = wifi = None
        if self.imu:
            rows = sorted(self.imu, key=lambda r: (r[0], r[1]))
            imu = ds.ImuTable(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                              np.array([r[2] for r in rows]))  # fmt: skip
        if self.wifi:
            rows = sorted(self.wifi, key=lambda r: (r[0], r[1]))
            wifi = ds.WifiTable(*(np.array([r[j] for r in rows]) for j in range(5)))
        if imu is None and wifi is None:
            return None
        series = ds.PhoneStream(imu, wifi).on_frames([t], frame_interval_s=dt)
        return series.frame(0)


def message_queue(seq: ds.Sequence, rng: np.random.Generator, drop_phone: str | None):
    """(arrival time, kind, payload) messages of the whole sequence, in arrival order."""
    msgs: list[tuple[float, int, str, object]] = []
    times = seq.frame_times()
    n = 0
    for k in range(1, seq.info.seq_length + 1):
        stamp = float(times[k - 1] + rng.normal(0.0, 0.005))  # capture-time jitter
        msgs.append((stamp + 0.03, n, "det", (k, stamp, seq.det.frame(k))))
        n += 1
    t_end = float(times[-1])
    if seq.imu is not None:
        for t, p, v in zip(seq.imu.t, seq.imu.phone_ids, seq.imu.values):
            if p == drop_phone and t > t_end / 2:
                continue
            msgs.append((float(t) + rng.exponential(0.05), n, "imu", (float(t), str(p), v)))
            n += 1
    if seq.wifi is not None:
        w = seq.wifi
        for t, p, r, s, q in zip(w.t, w.phone_ids, w.ftm_range, w.ftm_std, w.rssi):
            if p == drop_phone and t > t_end / 2:
                continue
            delay = rng.exponential(0.1) + (0.5 if rng.random() < 0.1 else 0.0)  # some late
            msgs.append((float(t) + delay, n, "wifi", (float(t), str(p), r, s, q)))
            n += 1
    heapq.heapify(msgs)
    while msgs:
        arrival, _, kind, payload = heapq.heappop(msgs)
        yield arrival, kind, payload


def run(seq_dir: str | Path, *, lag: int = 5, seed: int = 0) -> dict:
    """Run the loop over a sequence folder's messages; returns counts of what happened."""
    seq = ds.Sequence.open(seq_dir)
    if seq.det is None:
        raise ValueError(f"{seq_dir}: the stack example needs det/det.txt")
    size, rate = seq.info.image_size, seq.info.frame_rate
    rng = np.random.default_rng(seed)
    phones = [] if seq.imu is None else sorted(set(seq.imu.phone_ids.tolist()))
    drop = phones[0] if phones else None
    matcher = PhoneMatcher(camera=seq.camera, image_size=size, frame_rate=rate) if phones else None
    pipe = Pipeline(
        None,
        # keep_history=False: a stack that runs for hours keeps bounded state; the per-frame
        # results are all it uses (Pipeline.finish, whole tracks, needs the history)
        Tracker(TrackerConfig(keep_history=False), image_size=size, frame_rate=rate),
        matcher,
        LinearInfiller(max_gap_s=10.0, extrapolate=True, max_extrapolate_s=3.0),
        config=PipelineConfig(lag_frames=lag),
    )
    inbox = PhoneInbox()
    stats = {"frames": 0, "late_packets": 0, "final_boxes": 0, "predicted_boxes": 0,
             "dropped_phone": drop, "boxes_of_dropped_phone_after_drop": 0}  # fmt: skip
    last_t = -np.inf
    t_half = float(seq.frame_times()[-1]) / 2
    for _arrival, kind, payload in message_queue(seq, rng, drop):
        if kind == "imu":
            t, p, v = payload
            stats["late_packets"] += int(t < last_t)
            inbox.add_imu(t, p, v)
        elif kind == "wifi":
            t, p, r, s, q = payload
            stats["late_packets"] += int(t < last_t)
            inbox.add_wifi(t, p, r, s, q)
        else:
            k, stamp, dets = payload
            assert isinstance(dets, Detections)
            stamp = max(stamp, last_t)  # a jittered stamp never runs backwards
            res = pipe.step(dets, inbox.frame(stamp, 1.0 / rate), stamp)
            last_t = stamp
            stats["frames"] += 1
            if res.final and len(res):
                stats["final_boxes"] += len(res)
                stats["predicted_boxes"] += int((res.sources == Source.PREDICTED).sum())
                if drop and res.t > t_half + 3.0:
                    stats["boxes_of_dropped_phone_after_drop"] += int(
                        ((res.phone_ids == drop) & (res.states != State.OBSERVED)).sum()
                    )
    for res in pipe.flush():
        stats["final_boxes"] += len(res)
    seq.close()
    return stats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("seq", nargs="?", help="sequence folder (default: simulate a campus scene)")
    p.add_argument("--lag", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    if a.seq is None:
        from trackfuse.sim import simulate_scene, write_scene

        tmp = Path(tempfile.mkdtemp(prefix="trackfuse-stack-"))
        a.seq = write_scene(simulate_scene("campus", a.seed, 300, render=False), tmp / "campus",
                            video=False)  # fmt: skip
    print(run(a.seq, lag=a.lag, seed=a.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())

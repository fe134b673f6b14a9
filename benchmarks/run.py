"""`python -m benchmarks.run --out DIR`: the issue-3 benchmark; writes DIR/bench.json and
DIR/bench.md.

(a) Accuracy on MOT15 train: the 7 sequences with public detections (shared/data/MOT15) and
    the 11 with SORT's Faster R-CNN detections (shared/data/MOT15-SORT-FRCNN-det); HOTA / MOTA
    / IDF1 per sequence and combined (trackfuse.metrics, TrackEval-equal HOTA). Every tracker
    gets the same input and the same post-process: ByteTrack-style linear interpolation of
    gaps of at most 20 frames (`interpolate_tracks`). Detection scores: the Faster R-CNN
    ones are already 0-1; the public (ACF) ones run from about -1 to 140 and are mapped to
    their mid-rank within the file, as `trackfuse track` does (`--public-scores`; the same
    input for every tracker).
(b) Tracker-only milliseconds per frame (median of the update() calls; the lowest of
    --repeats interleaved runs) against boxes per frame, on detections derived from MOT17-04's
    ground truth (people rows, ids subsampled to reach each density, seeded 2-px jitter,
    score 0.9; 600 frames at 30 fps).
(c) The same for roboflow `trackers` 2.6.1 ByteTrack and BoT-SORT (defaults; BoT-SORT without
    camera-motion compensation, no images), run in their own venv (benchmarks/setup_peers.sh)
    through benchmarks/peer_worker.py in a subprocess, in the same run, so the comparison is
    a ratio on one machine. Without that venv the peers are skipped and the report says so.

Exit status 2 when a tracker failed on some input (recorded under "errors" in bench.json,
its combined figure null); bench.json is also written after the speed section, so an
interrupted run keeps it.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from trackfuse.boxes import tlwh_to_xyxy, xyxy_to_tlwh
from trackfuse.io.atomic import atomic_write_text

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
PEERS_PYTHON = REPO / ".venv-peers" / "bin" / "python"
PEERS = ("bytetrack", "botsort")
MOT15_PUBLIC = (
    "ETH-Sunnyday", "KITTI-13", "KITTI-17", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte",
    "Venice-2",
)  # fmt: skip
DENSITIES = (1, 5, 10, 20, 30, 40, 50)
INTERP_MAX_GAP = 20


# ------------------------------------------------------------------------------ helpers
def interpolate_tracks(
    frames: np.ndarray, ids: np.ndarray, tlwh: np.ndarray, max_gap: int = INTERP_MAX_GAP
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ByteTrack's offline post-process: per id, fill gaps of at most `max_gap` missing
    frames by linear interpolation of tlwh. Returns (frames, ids, tlwh) with the new rows."""
    f_all, i_all, b_all = [frames], [ids], [tlwh]
    for tid in np.unique(ids):
        rows = np.flatnonzero(ids == tid)
        rows = rows[np.argsort(frames[rows])]
        fr = frames[rows]
        gaps = np.flatnonzero((np.diff(fr) > 1) & (np.diff(fr) <= max_gap + 1))
        for g in gaps:
            a, b = rows[g], rows[g + 1]
            new = np.arange(frames[a] + 1, frames[b])
            w = ((new - frames[a]) / (frames[b] - frames[a]))[:, None]
            f_all.append(new)
            i_all.append(np.full(len(new), tid))
            b_all.append(tlwh[a] * (1 - w) + tlwh[b] * w)
    return (
        np.concatenate(f_all).astype(np.int64),
        np.concatenate(i_all).astype(np.int64),
        np.concatenate(b_all),
    )


SCORE_MAPS = ("rank", "div100", "minmax", "clip")


def map_scores(scores: np.ndarray, how: str) -> np.ndarray:
    """Public (ACF, about -1..140) detection scores -> [0, 1]: "rank" (mid-rank within the
    file, what `trackfuse track` does by default), "div100" (score / 100, the
    nominal 0-100 scale, clipped), "minmax" (per sequence), "clip" (raw, clipped: nearly every
    box becomes high-score)."""
    s = np.asarray(scores, dtype=np.float64)
    if how == "rank":
        from trackfuse.detectors.files import rank_scores

        s = rank_scores(s)(s)
    elif how == "div100":
        s = s / 100.0
    elif how == "minmax" and len(s):
        lo, hi = s.min(), s.max()
        s = (s - lo) / (hi - lo) if hi > lo else np.ones_like(s)
    elif how not in SCORE_MAPS:
        raise ValueError(f"score map must be one of {SCORE_MAPS}, got {how!r}")
    return np.clip(s, 0.0, 1.0)


def _det_table(path: Path, score_map: str | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from trackfuse.io.datasets import read_det

    det = read_det(path)
    s = det.scores.astype(np.float64)
    s = map_scores(s, score_map) if score_map else np.clip(s, 0.0, 1.0)
    return det.frames, det.tlwh, s


def run_trackfuse(
    frames: np.ndarray, tlwh: np.ndarray, scores: np.ndarray, num_frames: int, frame_rate: float,
    image_size: tuple[int, int] | None,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:  # fmt: skip
    """trackfuse's Tracker (default config) over one sequence. Returns the observed boxes
    of the final tracks (frames, ids, tlwh) and the update() wall time per frame (ms)."""
    from trackfuse.tracker import Tracker, TrackerConfig
    from trackfuse.types import Detections, State

    tracker = Tracker(TrackerConfig(), image_size=image_size, frame_rate=frame_rate)
    order = np.argsort(frames, kind="stable")
    frames, tlwh, scores = frames[order], tlwh[order], scores[order]
    bounds = np.searchsorted(frames, np.arange(1, num_frames + 2))
    dets = [
        Detections.from_tlwh(tlwh[bounds[k] : bounds[k + 1]], scores[bounds[k] : bounds[k + 1]])
        for k in range(num_frames)
    ]
    ms = np.zeros(num_frames)
    for k in range(num_frames):
        t0 = time.perf_counter()
        tracker.update(dets[k], t=k / frame_rate)
        ms[k] = (time.perf_counter() - t0) * 1e3
    f_out, i_out, b_out = [], [], []
    for tr in tracker.finalize(None):
        seen = tr.states == State.OBSERVED
        f_out.append(tr.frames[seen])
        i_out.append(np.full(int(seen.sum()), tr.id))
        b_out.append(xyxy_to_tlwh(tr.boxes[seen]))
    if not f_out:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4))), ms
    return (np.concatenate(f_out), np.concatenate(i_out), np.concatenate(b_out)), ms


def run_peer(
    name: str, frames: np.ndarray, tlwh: np.ndarray, scores: np.ndarray, num_frames: int,
    frame_rate: float, python: Path,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:  # fmt: skip
    """A peer tracker in the peers' venv (subprocess). Same returns as `run_trackfuse`."""
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(
            src, tracker=name, frame_rate=frame_rate, num_frames=num_frames,
            frames=frames.astype(np.int64), xyxy=tlwh_to_xyxy(tlwh), scores=scores,
        )  # fmt: skip
        proc = subprocess.run(
            [str(python), str(REPO / "benchmarks" / "peer_worker.py"), str(src), str(dst)],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"peer {name} failed ({proc.returncode}): {proc.stderr[-2000:]}")
        out = np.load(dst)
        res = (
            out["frames"].astype(np.int64),
            out["ids"].astype(np.int64),
            xyxy_to_tlwh(out["xyxy"]),
        )
        return res, out["update_ms"].copy()


# ------------------------------------------------------------------------------ (a) accuracy
def accuracy(
    trackers: list[str], python: Path | None, quick: bool, public_scores: str = "rank"
) -> dict:
    from trackfuse.io.datasets import Sequence
    from trackfuse.metrics import combine, evaluate_sequence

    sets = {
        "MOT15-public": [(s, SHARED / "MOT15" / "train" / s / "det" / "det.txt", public_scores)
                         for s in MOT15_PUBLIC],
        "MOT15-FRCNN": [
            (p.name, p / "det" / "det.txt", None)
            for p in sorted((SHARED / "MOT15-SORT-FRCNN-det" / "train").iterdir())
        ],
    }  # fmt: skip
    if quick:
        sets = {k: v[:2] for k, v in sets.items()}
    result: dict = {}
    for set_name, items in sets.items():
        per_tracker: dict = {t: {"sequences": {}, "_parts": []} for t in trackers}
        for seq_name, det_path, scale in items:
            seq = Sequence.open(SHARED / "MOT15" / "train" / seq_name)
            n, rate = seq.info.seq_length, seq.info.frame_rate
            frames, tlwh, scores = _det_table(det_path, scale)
            for t in trackers:
                try:
                    if t == "trackfuse":
                        (f, i, b), _ = run_trackfuse(
                            frames, tlwh, scores, n, rate, seq.info.image_size
                        )
                    else:
                        (f, i, b), _ = run_peer(t, frames, tlwh, scores, n, rate, python)
                except Exception as exc:  # noqa: BLE001 - recorded in the report, run goes on
                    per_tracker[t].setdefault("errors", {})[seq_name] = (
                        f"{type(exc).__name__}: {exc}"
                    )
                    print(f"benchmarks: {t} failed on {seq_name}: {exc!r}", file=sys.stderr)
                    continue
                f, i, b = interpolate_tracks(f, i, b)
                inside = (f >= 1) & (f <= n)
                gt = seq.gt
                ev = evaluate_sequence(
                    gt.frames, gt.ids, gt.tlwh, f[inside], i[inside], b[inside],
                    num_frames=n, frame_rate=rate, name=seq_name,
                    gt_consider=gt.consider.astype(int), gt_classes=gt.classes, benchmark="MOT15",
                )  # fmt: skip
                per_tracker[t]["_parts"].append(ev)
                per_tracker[t]["sequences"][seq_name] = _brief(ev.metrics())
        for t in trackers:
            parts = per_tracker[t].pop("_parts")
            # a combined figure over fewer sequences would mislead: null when any failed
            failed = per_tracker[t].get("errors")
            per_tracker[t]["combined"] = None if failed else _brief(combine(parts).metrics())
        result[set_name] = per_tracker
    return result


def _brief(m: dict) -> dict:
    return {k: m[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")}


# ------------------------------------------------------------------------------ (b)+(c) speed
@functools.lru_cache(maxsize=1)
def _mot17_04_gt():  # noqa: ANN202
    from trackfuse.io.datasets import read_gt

    return read_gt(SHARED / "MOT17" / "train" / "MOT17-04-FRCNN" / "gt" / "gt.txt")


def density_detections(
    density: float, num_frames: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detections from MOT17-04 ground truth (rows of people: classes 1, 2, 7), ids chosen at
    random (seeded) until the mean boxes per frame over the first `num_frames` frames reaches
    `density`; 2-px Gaussian jitter, score 0.9. Returns frames, tlwh, scores."""
    gt = _mot17_04_gt()
    keep = np.isin(gt.classes, (1, 2, 7)) & (gt.frames <= num_frames)
    f, ids, box = gt.frames[keep], gt.ids[keep], gt.tlwh[keep]
    rng = np.random.default_rng(seed)
    uniq = rng.permutation(np.unique(ids))
    per_id = np.array([(ids == u).sum() for u in uniq]) / num_frames
    cum = np.cumsum(per_id)
    k = int(np.searchsorted(cum, density)) + 1
    chosen = np.isin(ids, uniq[: min(k, len(uniq))])
    f, box = f[chosen], box[chosen] + rng.normal(0.0, 2.0, size=(int(chosen.sum()), 4))
    box[:, 2:] = np.maximum(box[:, 2:], 2.0)
    return f, box, np.full(len(f), 0.9)


def speed(trackers: list[str], python: Path | None, quick: bool, repeats: int = 3) -> list[dict]:
    """Median ms per update() against boxes per frame. Each tracker runs `repeats` times,
    interleaved with the others, and the lowest median is kept: on a shared machine the
    other load only ever adds time, so the minimum is the least disturbed figure."""
    num_frames = 150 if quick else 600
    rows = []
    for d in DENSITIES if not quick else (5, 45):
        frames, tlwh, scores = density_detections(d, num_frames)
        bpf = len(frames) / num_frames
        row: dict = {"target_boxes_per_frame": d, "boxes_per_frame": round(bpf, 2)}
        medians: dict[str, list[float]] = {t: [] for t in trackers}
        p90s: dict[str, list[float]] = {t: [] for t in trackers}
        for _ in range(max(1, repeats)):
            for t in trackers:
                if f"{t}_error" in row:
                    continue
                try:
                    if t == "trackfuse":
                        _, ms = run_trackfuse(frames, tlwh, scores, num_frames, 30.0, (1920, 1080))
                    else:
                        _, ms = run_peer(t, frames, tlwh, scores, num_frames, 30.0, python)
                except Exception as exc:  # noqa: BLE001 - recorded in the report, run goes on
                    row[f"{t}_error"] = f"{type(exc).__name__}: {exc}"
                    print(f"benchmarks: {t} failed at density {d}: {exc!r}", file=sys.stderr)
                    continue
                medians[t].append(float(np.median(ms[5:])))  # first frames warm up caches
                p90s[t].append(float(np.percentile(ms[5:], 90)))
        for t in trackers:
            ok = bool(medians[t]) and f"{t}_error" not in row
            row[f"{t}_median_ms"] = min(medians[t]) if ok else None
            row[f"{t}_p90_ms"] = min(p90s[t]) if ok else None
            row[f"{t}_median_ms_runs"] = medians[t]
        if row.get("trackfuse_median_ms") and row.get("bytetrack_median_ms"):
            row["trackfuse_over_bytetrack"] = (
                row["trackfuse_median_ms"] / row["bytetrack_median_ms"]
            )
        rows.append(row)
    return rows


# ------------------------------------------------------------------------------ report
def to_markdown(res: dict) -> str:
    lines = ["# trackfuse benchmark", ""]
    lines.append(f"Machine: {res['environment']['machine']}; run {res['environment']['date']}.")
    if res.get("peers_skipped"):
        lines += ["", f"Peers skipped: {res['peers_skipped']}"]
    lines += [
        "",
        "## Accuracy (MOT15 train, combined; 20-frame linear interpolation)",
        "",
        f"Public detection scores mapped by `{res['public_scores']}`; HOTA as TrackEval.",
        "",
    ]
    lines.append("| set | tracker | HOTA | DetA | AssA | MOTA | IDF1 | IDSW |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for set_name, per in res["accuracy"].items():
        for t, r in per.items():
            c = r["combined"]
            if c is None:
                lines.append(f"| {set_name} | {t} | failed on {', '.join(r['errors'])} |||||")
                continue
            lines.append(
                f"| {set_name} | {t} | {100 * c['HOTA']:.1f} | {100 * c['DetA']:.1f} | "
                f"{100 * c['AssA']:.1f} | {100 * c['MOTA']:.1f} | {100 * c['IDF1']:.1f} | "
                f"{c['IDSW']} |"
            )
    lines += ["", "## Tracker-only time per frame (median ms of update())", ""]
    trackers = res["trackers"]
    head = (
        "| boxes/frame | "
        + " | ".join(trackers)
        + (" | trackfuse / ByteTrack |" if "bytetrack" in trackers else " |")
    )
    lines.append(head)
    lines.append("|---" * (len(trackers) + 1 + ("bytetrack" in trackers)) + "|")
    for row in res["speed"]:
        cells = [
            f"{row[f'{t}_median_ms']:.3f}" if row[f"{t}_median_ms"] is not None else "failed"
            for t in trackers
        ]
        ratio = ""
        if "bytetrack" in trackers:
            r = row.get("trackfuse_over_bytetrack")
            ratio = f" | {r:.2f}" if r is not None else " | -"
        lines.append(f"| {row['boxes_per_frame']:.1f} | " + " | ".join(cells) + ratio + " |")
    return "\n".join(lines) + "\n"


def _machine() -> str:
    """CPU model, logical CPU count, Python version (for the report header)."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} logical CPUs, Python {platform.python_version()}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--out", type=Path, required=True, help="folder for bench.json and bench.md")
    ap.add_argument("--quick", action="store_true", help="2 sequences per set, 2 densities")
    ap.add_argument("--no-peers", action="store_true", help="measure trackfuse only")
    ap.add_argument("--repeats", type=int, default=3, help="timing runs per tracker (min kept)")
    ap.add_argument(
        "--public-scores",
        choices=SCORE_MAPS,
        default="rank",
        help="mapping of MOT15 public detection scores to [0, 1], the same for every tracker "
        "(default rank: what `trackfuse track` does)",
    )
    ap.add_argument("--peers-python", type=Path, default=PEERS_PYTHON,
                    help="python of the peers' venv (benchmarks/setup_peers.sh)")  # fmt: skip
    args = ap.parse_args(argv)
    if not SHARED.is_dir():
        print(f"benchmarks: shared data not found at {SHARED}", file=sys.stderr)
        return 1
    trackers = ["trackfuse"]
    skipped = None
    if not args.no_peers:
        if args.peers_python.is_file():
            trackers += list(PEERS)
        else:
            skipped = (
                f"{args.peers_python} not found; create it with `bash benchmarks/setup_peers.sh`"
            )
            print(f"benchmarks: {skipped}", file=sys.stderr)
    else:
        skipped = "--no-peers"
    t0 = time.time()
    res = {
        "trackers": trackers,
        "peers_skipped": skipped,
        "environment": {
            "machine": _machine(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        },
        "public_scores": args.public_scores,
        "speed": [],
        "accuracy": {},
    }
    args.out.mkdir(parents=True, exist_ok=True)

    def save() -> str:
        res["environment"]["seconds"] = round(time.time() - t0, 1)
        text = json.dumps(res, indent=2, allow_nan=False) + "\n"
        atomic_write_text(args.out / "bench.json", text)
        md = to_markdown(res)
        atomic_write_text(args.out / "bench.md", md)
        return md

    res["speed"] = speed(trackers, args.peers_python, args.quick, args.repeats)
    save()  # the speed section stays even if the accuracy runs are interrupted
    res["accuracy"] = accuracy(trackers, args.peers_python, args.quick, args.public_scores)
    print(save())
    failed = any(r.get("errors") for per in res["accuracy"].values() for r in per.values()) or any(
        k.endswith("_error") for row in res["speed"] for k in row
    )
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

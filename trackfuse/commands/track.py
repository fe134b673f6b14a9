"""`trackfuse track SEQ... --out DIR`: track sequences and write tracks.txt / tracks.csv.

Output layout (shared/specs/sequence-format.md):
- one SEQ: DIR/tracks.txt and DIR/tracks.csv (and DIR/annotated.mp4 with --video);
- several SEQs: DIR/<name>/tracks.txt, DIR/<name>/tracks.csv (DIR/<name>/annotated.mp4),
  <name> being the sequence's seqinfo.ini name;
  `trackfuse evaluate SEQ... --tracks DIR` reads both layouts.

Detectors (--detector): file (the sequence's det/det.txt), file:PATH, mog2, hog, onnx:PATH.
Detection scores are taken on a 0-1 scale. --score-norm auto keeps scores that already lie in
[0, 1] and maps any other scale (MOT15's public detections run -1..140) to its rank within
the sequence's detection file (the empirical CDF, so 0.6 means "better than 60 % of this
file's boxes"); rank and none force one or the other. Image detectors give 0-1 scores.

Gap filling (--infill): auto (the default: pdr when phones are used, linear otherwise),
none (hidden frames between observations keep their Kalman boxes),
linear (ByteTrack's interpolation), kalman (RTS smoothing) or pdr (the phone's turns and gait
dead-reckoned on the ground plane through camera.json, trackfuse.fill.pdr; linear where no phone
is matched), for gaps of at most --max-gap-s seconds. Filled frames are marked source=predicted in tracks.csv.

Each sequence prints one line: frames, tracks, the tracker's median time per frame
(tracker.update only, not detection or I/O) and the whole pipeline's frames per second.
--workers N tracks N sequences in parallel processes.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from trackfuse.run import TrackRun

__all__ = ["register", "run_track"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "track",
        help="track sequences (detections -> tracks.txt / tracks.csv, optional video)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("sequences", nargs="+", metavar="SEQ", help="sequence folders (seqinfo.ini)")
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder: DIR/tracks.txt for one SEQ, DIR/<name>/tracks.txt for several",
    )
    p.add_argument(
        "--detector",
        default="file",
        help="file | file:PATH | mog2 | hog | onnx:PATH (default: file, the det/det.txt)",
    )
    p.add_argument(
        "--depth",
        default="none",
        help="per-detection depth: none | auto | ground | height | map:DIR (default none)",
    )
    p.add_argument(
        "--infill",
        default="auto",
        metavar="auto|none|linear|kalman|pdr|ltrajdiff|CKPT",
        help="gap filler for hidden spans: auto (default: pdr when phones are used, else "
        "linear), none, linear, kalman, pdr (phone dead "
        "reckoning: the matched phone's turns and gait on the ground plane, linear without a "
        "phone or camera height), ltrajdiff (the shipped LTrajDiff checkpoint) or the path of "
        "a trained checkpoint (trackfuse train)",
    )
    p.add_argument(
        "--phones",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="use the sequence's phones/imu.csv and wifi.csv when present: phone matching, "
        "re-identification through occlusions, phone ids in tracks.csv (default on)",
    )
    p.add_argument(
        "--max-gap-s",
        type=float,
        default=None,
        help="longest gap (seconds between observations) the filler fills (default: 15 with "
        "phones, since they re-identify people after long occlusions; else the tracker's "
        "track buffer)",
    )
    p.add_argument(
        "--score-norm",
        default="auto",
        choices=("auto", "none", "rank"),
        help="detection score scale (see above; default auto)",
    )
    p.add_argument(
        "--track-buffer-s",
        type=float,
        default=None,
        help="seconds a lost track is kept (default: TrackerConfig's)",
    )
    p.add_argument(
        "--stitch",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="join fragments of one person across gaps longer than the track buffer by their "
        "motion (trackfuse.stitch; never two different phones), default on; --no-stitch gives "
        "ByteTrack's output, one id per tracker track",
    )
    p.add_argument("--video", action="store_true", help="also write an annotated video")
    p.add_argument("--workers", type=int, default=1, help="sequences tracked in parallel")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(handler=run_track)


def _run_one(job: tuple[str, str, dict]) -> TrackRun:
    from trackfuse.run import track_sequence

    seq, out, kw = job
    return track_sequence(seq, out, **kw)


def run_track(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from trackfuse.io.datasets import read_seqinfo

    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.max_gap_s is not None and not args.max_gap_s >= 0:
        raise ValueError(f"--max-gap-s must be >= 0, got {args.max_gap_s}")
    seqs = [Path(s) for s in args.sequences]
    for s in seqs:
        if not (s / "seqinfo.ini").is_file():
            raise FileNotFoundError(f"{s}: not a sequence folder (no seqinfo.ini)")
    out = Path(args.out)
    if len(seqs) == 1:
        outs = [out]
    else:
        names = [read_seqinfo(s / "seqinfo.ini").name for s in seqs]
        if len(set(names)) != len(names):
            raise ValueError(f"two sequences share a seqinfo name: {names}")
        outs = [out / name for name in names]
    kw = {
        "detector": args.detector,
        "depth": args.depth,
        "infill": args.infill,
        "max_gap_s": args.max_gap_s,
        "score_norm": args.score_norm,
        "track_buffer_s": args.track_buffer_s,
        "video": args.video,
        "progress": not args.no_progress and args.workers == 1,
        "phones": args.phones,
        "stitch": args.stitch,
    }
    jobs = [(str(s), str(o), kw) for s, o in zip(seqs, outs)]
    show = not args.no_progress and len(jobs) > 1
    if args.workers == 1:
        runs = [_run_one(j) for j in tqdm(jobs, desc="sequences", disable=not show)]
    else:
        with ProcessPoolExecutor(max_workers=min(args.workers, len(jobs))) as pool:
            runs = list(tqdm(pool.map(_run_one, jobs), total=len(jobs), desc="sequences",
                             disable=not show))  # fmt: skip
    for r in runs:
        extra = f", video {r.video}" if r.video else ""
        print(
            f"{r.name}: {r.frames} frames, {r.tracks} tracks, tracker "
            f"{r.tracker_ms_median:.3f} ms/frame (median), pipeline {r.fps:.0f} frames/s"
            f" -> {r.out_dir}{extra}",
            file=sys.stdout,
        )
    return 0

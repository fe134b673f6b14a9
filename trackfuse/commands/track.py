"""`trackfuse track INPUT... --out DIR`: track videos, image folders or sequence folders.

INPUT is a video file (frame rate, size and length from the container), a folder of images
(sorted by name; --fps gives the rate, 10 Hz when omitted) or a sequence folder
(seqinfo.ini; docs/formats.md). Phone logs (docs/formats.md: imu.csv, wifi.csv, optional
owners.csv) come with --phones DIR or --imu CSV / --wifi CSV (a sequence folder's own
phones/ otherwise); --camera camera.json gives the intrinsics and, when known, the height and
pitch (and north) of the camera.

Output layout (docs/formats.md):
- one INPUT: DIR/tracks.txt (MOTChallenge) and DIR/tracks.csv (every box with depth, state,
  source and phone id), DIR/annotated.mp4 with --video, DIR/calibration.json when the
  camera's height and pitch were estimated from the people (self-calibration);
- several INPUTs: DIR/<name>/..., <name> being the sequence's (or file's) name;
  `trackfuse evaluate SEQ... --tracks DIR` reads both layouts.
--save-sequence DIR2 also writes the input out as a sequence folder (frames, seqinfo.ini,
camera.json, det/det.txt of this run, phones/) for later runs and evaluation.

Detectors (--detector): auto (the default: the sequence's det/det.txt when it has one, else
the shipped learned person detector), person (that detector), file (det/det.txt),
file:PATH, mog2, hog, onnx:PATH (your own YOLO- or SSD-layout model). --detect-every N runs
the detector on every N-th frame only; the tracker predicts in between and the boxes of the
frames between are interpolated (source predicted in tracks.csv).
Detection scores are taken on a 0-1 scale. --score-norm auto keeps scores that already lie in
[0, 1] and maps any other scale (MOT15's public detections run -1..140) to its rank within
the sequence's detection file (the empirical CDF, so 0.6 means "better than 60 % of this
file's boxes"); rank and none force one or the other. Image detectors give 0-1 scores.

Self-calibration (--calibrate auto, the default): when camera.json is missing or lacks
height_m / pitch_deg, they (and the focal length, when there are no intrinsics) are estimated
from the people found in the first 20 s (a detection file: all of it), assuming people about
1.7 m tall; depth and phone dead reckoning then use the estimate. Without any intrinsics the
focal length is then re-fitted to the matched phones' FTM ranges and the run tracked again.
--calibrate off keeps the camera as given.

Gap filling (--infill): auto (the default: pdr when phones are used, linear otherwise),
none (hidden frames between observations keep their Kalman boxes),
linear (ByteTrack's interpolation), kalman (RTS smoothing) or pdr (the phone's turns and gait
dead-reckoned on the ground plane through the camera, trackfuse.fill.pdr; linear where no
phone is matched), ltrajdiff (the shipped LTrajDiff model) or a checkpoint, for gaps of at
most --max-gap-s seconds. Filled frames are marked source=predicted in tracks.csv.

Each input prints one line: frames, tracks, the tracker's median time per frame
(tracker.update only, not detection or I/O) and the whole pipeline's frames per second.
--workers N tracks N inputs in parallel processes.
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
    p.add_argument(
        "sequences",
        nargs="+",
        metavar="INPUT",
        help="video files, image folders or sequence folders (seqinfo.ini)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder: DIR/tracks.txt for one SEQ, DIR/<name>/tracks.txt for several",
    )
    p.add_argument(
        "--detector",
        default="auto",
        help="auto | person | file | file:PATH | mog2 | hog | onnx:PATH (default auto: the "
        "sequence's det/det.txt, else the learned person detector)",
    )
    p.add_argument(
        "--detect-every",
        type=int,
        default=1,
        metavar="N",
        help="run the detector on every N-th frame; the tracker predicts in between "
        "(default 1: every frame)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate in Hz: needed for an image folder (default 10), overrides a video's",
    )
    p.add_argument(
        "--phones",
        dest="phone_logs",
        metavar="DIR",
        nargs="?",
        const=True,
        default=None,
        help="folder with the phone logs imu.csv, wifi.csv (and owners.csv); bare --phones: "
        "the sequence folder's own phones/ (used by default)",
    )
    p.add_argument("--imu", metavar="CSV", default=None, help="the phones' IMU log (imu.csv)")
    p.add_argument("--wifi", metavar="CSV", default=None, help="the phones' FTM log (wifi.csv)")
    p.add_argument(
        "--camera",
        metavar="JSON",
        default=None,
        help="camera.json (fx, fy, cx, cy; optional height_m, pitch_deg, north_deg)",
    )
    p.add_argument(
        "--calibrate",
        choices=("auto", "off"),
        default="auto",
        help="estimate the camera's height and pitch from the people when camera.json "
        "lacks them (default auto)",
    )
    p.add_argument(
        "--save-sequence",
        metavar="DIR",
        default=None,
        help="also write the input out as a sequence folder (one INPUT only)",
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
        "--use-phones",
        dest="phones",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="use the phone logs when there are any: phone matching, re-identification "
        "through occlusions, phone ids in tracks.csv (default on; --no-phones: camera only)",
    )
    p.add_argument("--no-phones", dest="phones", action="store_false", help=argparse.SUPPRESS)
    p.add_argument(
        "--uncalibrated-phones",
        action="store_true",
        help="the phones' FTM may read a constant offset (most Android phones: 1.5-2.5 m long "
        "without a per-device calibration): the online matcher compares the shape of the "
        "range over time instead of its absolute value (the offline assignment estimates each "
        "phone's offset either way)",
    )
    p.add_argument(
        "--heading-bearing",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="estimate each matched phone's heading offset while tracking and give the gap "
        "fillers its direction of walking relative to the camera (default on: phone dead "
        "reckoning then walks on from a single seen box and past its 3 s extrapolation; "
        "--no-heading-bearing gives the fills without it)",
    )
    p.add_argument(
        "--relink-ghosts",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="keep dead-reckoning a phone owner who walked out of the image along the phone's "
        "calibrated heading, and give the track born where they come back their old id at "
        "once (off by default: on unseen simulated scenes a quarter to a half of these "
        "re-links joined a stranger who came in where the owner was expected; needs "
        "--heading-bearing)",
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
    from trackfuse.io.media import input_kind

    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.detect_every < 1:
        raise ValueError(f"--detect-every must be at least 1, got {args.detect_every}")
    if args.max_gap_s is not None and not args.max_gap_s >= 0:
        raise ValueError(f"--max-gap-s must be >= 0, got {args.max_gap_s}")
    seqs = [Path(s) for s in args.sequences]
    kinds = [input_kind(s) for s in seqs]  # "does not exist" / not an input: one line
    if args.save_sequence and len(seqs) > 1:
        raise ValueError("--save-sequence takes one INPUT")
    out = Path(args.out)
    if len(seqs) == 1:
        outs = [out]
    else:
        names = [
            read_seqinfo(s / "seqinfo.ini").name if k == "sequence" else (s.stem or s.name)
            for s, k in zip(seqs, kinds)
        ]
        if len(set(names)) != len(names):
            raise ValueError(f"two inputs share a name: {names}")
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
        "fps": args.fps,
        "phone_logs": None if args.phone_logs is True else args.phone_logs,
        "imu": args.imu,
        "wifi": args.wifi,
        "camera": args.camera,
        "calibrate": args.calibrate,
        "detect_every": args.detect_every,
        "save_as": args.save_sequence,
        "uncalibrated_phones": args.uncalibrated_phones,
        "heading_bearing": args.heading_bearing,
        "relink_ghosts": args.relink_ghosts,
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
        if r.calibration:
            import json

            used = json.loads(r.calibration.read_text()).get("used", True)
            extra += (f", camera self-calibrated ({r.calibration.name})" if used else
                      f", self-calibration too uncertain, not used ({r.calibration.name})")  # fmt: skip
        print(
            f"{r.name}: {r.frames} frames, {r.tracks} tracks, tracker "
            f"{r.tracker_ms_median:.3f} ms/frame (median), pipeline {r.fps:.0f} frames/s"
            f" -> {r.out_dir}{extra}",
            file=sys.stdout,
        )
    return 0

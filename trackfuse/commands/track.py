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

Each sequence prints one line: frames, tracks, and the tracker's median time per frame
(tracker.update only, not detection or I/O). --workers N tracks N sequences in parallel
processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from trackfuse.detectors.files import base_file_detector, normalize_scores

__all__ = ["TrackRun", "register", "track_sequence"]

#: fillers that need no checkpoint (trackfuse.fill.classic.make_infiller)
CLASSIC_FILLERS = ("none", "linear", "kalman", "pdr")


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


@dataclasses.dataclass(frozen=True)
class TrackRun:
    """What one sequence's run produced."""

    name: str
    out_dir: Path
    frames: int
    tracks: int
    tracker_ms_median: float
    video: Path | None
    timing: str = "tracker"  # what tracker_ms_median timed: "tracker" or "pipeline" (mean)


def track_sequence(
    seq_path: str | Path,
    out_dir: str | Path,
    *,
    detector: str = "file",
    depth: str = "none",
    infill: str = "auto",
    max_gap_s: float | None = None,
    score_norm: str = "auto",
    track_buffer_s: float | None = None,
    video: bool = False,
    progress: bool = True,
    phones: bool = True,
    stitch: bool = True,
) -> TrackRun:
    """Track one sequence folder and write out_dir/tracks.txt, tracks.csv (+ annotated.mp4).

    Camera-only runs with a classic filler (none, linear, kalman) and `stitch` off take the
    direct path here, which also times tracker.update alone. With phones (the sequence has
    phone logs and `phones`), a learned filler (ltrajdiff or a checkpoint path) or `stitch`
    the whole fusion pipeline runs (trackfuse.pipeline.track_sequence); its time per frame
    is the pipeline's.
    """
    from tqdm import tqdm

    from trackfuse.detectors.factory import make_detector
    from trackfuse.fill.classic import make_infiller
    from trackfuse.io.datasets import Sequence, write_tracks
    from trackfuse.tracker import Tracker, TrackerConfig

    seq = Sequence.open(seq_path)
    info = seq.info
    has_phones = seq.imu is not None or seq.wifi is not None
    if infill == "auto":
        infill = "pdr" if phones and has_phones else "linear"
    if (phones and has_phones) or infill not in CLASSIC_FILLERS or stitch:
        seq.close()
        return _pipeline_run(
            seq_path, out_dir, detector=detector, depth=depth, infill=infill,
            max_gap_s=max_gap_s, score_norm=score_norm, track_buffer_s=track_buffer_s,
            video=video, progress=progress, phones=phones, stitch=stitch,
        )  # fmt: skip
    det = normalize_scores(
        make_detector(detector, seq, depth=None if depth == "none" else depth), score_norm, seq.path
    )
    is_file = base_file_detector(det) is not None
    cfg = TrackerConfig()
    if track_buffer_s is not None:
        cfg = dataclasses.replace(cfg, track_buffer_s=track_buffer_s)
    tracker = Tracker(cfg, image_size=info.image_size, frame_rate=info.frame_rate)
    needs_image = not is_file
    if needs_image and not seq.has_frames:
        raise ValueError(f"{seq.path}: detector {detector!r} needs frames (img1/ or a video)")
    times = seq.frame_times()
    n = seq.num_frames
    ms = np.zeros(n)
    for k in tqdm(range(1, n + 1), desc=info.name, disable=not progress, leave=False):
        frame = seq.read_frame(k) if needs_image else None
        d = det.detect(frame, k)
        t0 = time.perf_counter()
        tracker.update(d, None, float(times[k - 1]))
        ms[k - 1] = (time.perf_counter() - t0) * 1e3
    gap = cfg.track_buffer_s if max_gap_s is None else max_gap_s
    tracks = tracker.finalize(make_infiller(infill, max_gap_s=gap, camera=seq.camera))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_tracks(out, tracks, info.image_size)
    video_path = None
    if video:
        from trackfuse.draw import render_video

        video_path = render_video(
            out / "annotated.mp4",
            tracks,
            n,
            info.frame_rate,
            info.image_size,
            seq.read_frame if seq.has_frames else None,
        )
    seq.close()
    return TrackRun(info.name, out, n, len(tracks), float(np.median(ms)) if n else 0.0, video_path)


def _pipeline_run(
    seq_path: str | Path, out_dir: str | Path, *, track_buffer_s: float | None, **kw: object
) -> TrackRun:
    from trackfuse.pipeline import track_sequence as pipeline_track_sequence
    from trackfuse.tracker import TrackerConfig

    cfg = None
    if track_buffer_s is not None:
        cfg = dataclasses.replace(TrackerConfig(), track_buffer_s=track_buffer_s)
    infill = str(kw.pop("infill"))
    checkpoint = None
    if infill not in (*CLASSIC_FILLERS, "ltrajdiff"):
        checkpoint, infill = infill, "ltrajdiff"
        if not Path(checkpoint).is_file():
            raise FileNotFoundError(f"--infill {checkpoint}: no such checkpoint file")
    res = pipeline_track_sequence(
        seq_path, out_dir, infill=infill, checkpoint=checkpoint, tracker_config=cfg, **kw
    )
    ms = 1e3 * res["seconds"] / res["frames"] if res["frames"] else 0.0
    video = Path(res["video"]) if res["video"] else None
    return TrackRun(
        res["name"], Path(out_dir), res["frames"], res["tracks"], ms, video, timing="pipeline"
    )


def _run_one(job: tuple[str, str, dict]) -> TrackRun:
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
            f"{r.name}: {r.frames} frames, {r.tracks} tracks, {r.timing} "
            f"{r.tracker_ms_median:.3f} ms/frame ({'median' if r.timing == 'tracker' else 'mean'})"
            f" -> {r.out_dir}{extra}",
            file=sys.stdout,
        )
    return 0

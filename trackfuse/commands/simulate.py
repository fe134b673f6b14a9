"""`trackfuse simulate` and `trackfuse simulate-corpus`: write simulated sequence folders."""

from __future__ import annotations

import argparse
import json
import math
import time

from trackfuse.commands import non_negative_int, positive_int
from trackfuse.sim.corpus import SPLIT_SEED_BASE, simulate_corpus
from trackfuse.sim.scene import (
    DEFAULT_FRAMES,
    SimConfig,
    frames_for_seconds,
    scene_statistics,
    simulate_scene,
    write_scene,
)
from trackfuse.sim.sensors import DEFAULT_FTM_MODEL, FTM_MODEL_NAMES, SensorConfig
from trackfuse.sim.world import PRESETS

FTM_MODEL_HELP = (
    "the phones' FTM (Wi-Fi ranging) error model (default %(default)s): correlated = "
    "calibrated phones with a slowly varying multipath bias (0.5 m, 1.4 s) plus white noise "
    "(0.25 m), NLOS episodes lasting seconds (10x more often behind occluders), 1 %% outliers, "
    "outages, a reported std that is not the real spread (fitted to real Android RTT "
    "readings, trackfuse.sim.ftm_error); uncalibrated-correlated adds a constant per-phone "
    "offset of 1.5-2.5 m; uncalibrated-harsh offsets of 1-3.5 m, more bias, NLOS and outages; "
    "calibrated-iid white noise and outliers only; legacy the simulator's old iid model "
    "(sigma 1 m, per-reading NLOS; the same output as before this option for a seed)"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one camera-plus-phones scene into a sequence folder",
        description=(
            "Simulate pedestrians, occluders, a camera and the people's phones; write a sequence "
            "folder (seqinfo.ini, video.mp4, camera.json, gt/, det/, phones/, sim.json)."
        ),
    )
    p.add_argument("out", help="the sequence folder to write")
    p.add_argument("--preset", choices=PRESETS, default="campus")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument(
        "--fps",
        type=positive_float,
        default=10.0,
        help="frame rate, Hz (default %(default)s; any rate, e.g. 7, 12.5, 29.97): the scene "
        "moves in seconds and the frames sample it, so one seed and --seconds give the same "
        "people at the same speeds at every rate; phones keep their own IMU and Wi-Fi rates",
    )
    length = p.add_mutually_exclusive_group()
    length.add_argument(
        "--frames",
        type=positive_int,
        default=None,
        help=f"number of frames (default: {DEFAULT_FRAMES // 10} s worth at --fps)",
    )
    length.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        help="length in seconds (round(seconds x fps) frames); the same scene at every --fps, "
        "and at 10 Hz the scene of --frames round(seconds x 10)",
    )
    p.add_argument(
        "--ftm-model", choices=FTM_MODEL_NAMES, default=DEFAULT_FTM_MODEL, help=FTM_MODEL_HELP
    )
    p.add_argument("--no-video", dest="video", action="store_false", help="do not render video.mp4")
    p.add_argument(
        "--preview", metavar="MP4", help="also write a preview video with the ground truth drawn"
    )
    p.set_defaults(handler=run_simulate)

    c = subparsers.add_parser(
        "simulate-corpus",
        help="simulate many scenes of one split (disjoint seeds per split)",
        description=(
            "Write N scenes under OUT/SPLIT/<preset>-<seed>/ with seeds from the split's own range "
            f"({', '.join(f'{k}: {v}+' for k, v in SPLIT_SEED_BASE.items())}); presets cycle."
        ),
    )
    c.add_argument("out")
    c.add_argument("--split", choices=tuple(SPLIT_SEED_BASE), required=True)
    c.add_argument("--n", type=non_negative_int, required=True, help="number of scenes")
    c.add_argument(
        "--frames",
        type=positive_int,
        default=None,
        help=f"frames per scene (default {DEFAULT_FRAMES})",
    )
    c.add_argument(
        "--preset",
        choices=PRESETS,
        action="append",
        help="preset(s) to cycle (repeatable; default all)",
    )
    c.add_argument("--video", action="store_true", help="also render video.mp4 per scene (slow)")
    c.add_argument(
        "--random-north",
        action="store_true",
        help="give each scene's phones their own north (magnetometer and orientation only): "
        "every simulated camera looks along world +y, so without it a model can read the "
        "walking direction in the image off the compass",
    )
    c.add_argument(
        "--ftm-model", choices=FTM_MODEL_NAMES, default=DEFAULT_FTM_MODEL, help=FTM_MODEL_HELP
    )
    c.set_defaults(handler=run_corpus)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def run_simulate(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    duration = None
    if args.frames is not None:
        frames = args.frames
    else:
        seconds = DEFAULT_FRAMES / 10.0 if args.seconds is None else args.seconds
        frames, duration = frames_for_seconds(seconds, args.fps)
    config = SimConfig(frame_rate=args.fps, sensors=SensorConfig(ftm_model=args.ftm_model))
    scene = simulate_scene(
        args.preset, args.seed, frames, render=args.video, config=config, duration_s=duration
    )
    folder = write_scene(scene, args.out, video=args.video, progress=args.video)
    stats = scene_statistics(scene)
    print(
        f"wrote {folder} ({frames} frames at {args.fps:g} Hz, FTM model {args.ftm_model}, "
        f"{time.perf_counter() - t0:.1f} s)"
    )
    print(json.dumps(stats))
    if args.preview:
        from trackfuse.sim.preview import write_preview

        write_preview(folder, args.preview)
        print(f"wrote preview {args.preview}")
    return 0


def run_corpus(args: argparse.Namespace) -> int:
    folders = simulate_corpus(
        args.out, args.split, args.n, args.frames, args.video, presets=args.preset,
        random_north=args.random_north, ftm_model=args.ftm_model,
    )  # fmt: skip
    print(f"wrote {len(folders)} scenes under {args.out}/{args.split}")
    return 0

"""`trackfuse demo`: the product in one command (`make demo` runs `trackfuse demo --out runs/demo`).

Simulates the default campus scene into OUT/scene, writes OUT/preview.mp4 with the ground
truth drawn, then tracks it four ways with the fusion pipeline (trackfuse.pipeline):

1. camera-only + linear interpolation (ByteTrack's post-process), gaps up to the track buffer;
2. camera + phones: the phone matcher (identities, re-identification after occlusions) and
   linear filling of the re-linked gaps;
3. camera + phones + PDR: the same, gaps and hidden-track extensions filled by dead-reckoning
   the matched phone's turns and gait on the ground plane (trackfuse.fill.pdr);
4. camera + phones + LTrajDiff: gaps and hidden-track extensions filled by the diffusion model
   from the seen boxes and the phone signal, with a spread from 4 samples.

It prints and writes the table (OUT/results.md, results.json: HOTA, IDF1, ID switches,
occluded_recall, IoU-D on the hidden spans, frames per second), a comparison plot
(OUT/comparison.png) and the annotated video of the best run by HOTA (OUT/annotated.mp4: predicted
boxes dashed with their spread, phone ids in the labels). A component that is not there (no
shipped LTrajDiff checkpoint in predictor/weights/) is reported plainly and its row is
skipped; no number is ever made up.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

from trackfuse.commands import non_negative_int, positive_int


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="simulate the campus scene and compare camera-only, +phones, +phones+PDR, +phones+LTrajDiff",
        description=(
            "Simulate the default campus scene into OUT/scene, write OUT/preview.mp4 with the "
            "ground truth drawn, then track it four ways (camera-only with linear "
            "interpolation; camera + phones; camera + phones + PDR; camera + phones + "
            "LTrajDiff) and write a table, "
            "a comparison plot and an annotated video."
        ),
    )
    p.add_argument("--out", default="runs/demo", help="output folder (default %(default)s)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="scene seed (default 0)")
    p.add_argument(
        "--frames", type=positive_int, default=600, help="frames at 10 Hz (default %(default)s)"
    )
    p.add_argument(
        "--preview-only",
        action="store_true",
        help="only simulate the scene and write the preview video (no tracking)",
    )
    p.add_argument(
        "--no-video",
        dest="video",
        action="store_false",
        help="do not render frames: no preview.mp4 or annotated.mp4 (fast)",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="LTrajDiff checkpoint (default: the shipped one in predictor/weights/, if any)",
    )
    p.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("once")  # a data warning about the scene is said once, not per run
        return _demo(args)


def _demo(args: argparse.Namespace) -> int:
    from trackfuse.sim import simulate_scene, write_preview, write_scene

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = simulate_scene("campus", args.seed, args.frames, render=args.video)
    seq_dir = write_scene(scene, out / "scene", video=args.video)
    print(f"simulated campus seed {args.seed}: {seq_dir} ({time.perf_counter() - t0:.1f} s)")
    if args.video:
        t1 = time.perf_counter()
        write_preview(seq_dir, out / "preview.mp4")
        print(f"wrote {out / 'preview.mp4'} (ground truth drawn, {time.perf_counter() - t1:.1f} s)")
    if args.preview_only:
        return 0
    compare(seq_dir, out, video=args.video, checkpoint=args.checkpoint)
    print(f"demo done in {time.perf_counter() - t0:.1f} s")
    return 0


DEMO_RUNS = (
    ("camera-only + linear", False, "linear"),
    ("camera + phones", True, "linear"),
    ("camera + phones + PDR", True, "pdr"),
    ("camera + phones + LTrajDiff", True, "ltrajdiff"),
)
DEMO_COLUMNS = ("HOTA", "IDF1", "IDSW", "occluded_recall", "iou_d_hidden", "fps")


def compare(
    seq_dir: Path, out: Path, *, video: bool = True, checkpoint: str | None = None
) -> list[dict]:
    """The issue-6 comparison on one sequence folder: prints and writes the table
    (OUT/results.md, results.json), the plot (OUT/comparison.png) and, with `video`, the
    annotated video of the best run by HOTA (OUT/annotated.mp4). A run whose component is
    missing (the LTrajDiff checkpoint) is reported as not run."""
    from trackfuse.compare import (
        RunConfig,
        clean_row,
        run_config,
        targets,
        write_plot,
        write_table,
    )
    from trackfuse.io.atomic import atomic_write_text
    from trackfuse.io.datasets import Sequence, write_tracks

    probe = Sequence.open(seq_dir)
    size = probe.info.image_size
    probe.close()
    rows: list[dict] = []
    last_ok: tuple[str, list] | None = None
    best_hota = float("-inf")
    for name, phones, infill in DEMO_RUNS:
        t1 = time.perf_counter()
        try:
            r = run_config(
                seq_dir, RunConfig(name, phones, infill, stitch=phones), checkpoint=checkpoint
            )
        except FileNotFoundError as exc:
            print(
                f"{name}: not run: {exc} (train one with `trackfuse train`, or pass --checkpoint)"
            )
            rows.append({"name": name, "skipped": f"no checkpoint ({exc})"})
            continue
        r["name"] = name
        tracks = r.pop("tracks")
        run_dir = out / "runs" / name.replace(" + ", "+").replace(" ", "_")
        write_tracks(run_dir, tracks, size)
        rows.append(r)
        if last_ok is None or r["HOTA"] > best_hota:  # the video shows the best run
            last_ok, best_hota = (name, tracks), float(r["HOTA"])
        print(f"{name}: {r['frames']} frames in {time.perf_counter() - t1:.1f} s")
    table = write_table(rows, DEMO_COLUMNS)
    print()
    print(table)
    notes = "".join(f"- {line}\n" for line in targets(
        [{**r, "name": "camera + linear"} if r["name"] == DEMO_RUNS[0][0] else r for r in rows]
    ))  # fmt: skip
    print(notes)
    atomic_write_text(
        out / "results.md",
        "# trackfuse demo: campus scene\n\n" + table + "\niou_d_hidden: IoU-D over the "
        "predicted (hidden-span) boxes against the person each track follows.\n\n"
        "Issue-6 targets on this scene (best phones row vs camera-only + linear):\n" + notes,
    )
    atomic_write_text(
        out / "results.json", json.dumps([clean_row(r) for r in rows], indent=2) + "\n"
    )
    write_plot(out / "comparison.png", rows, "camera-only vs + phones (linear, PDR, LTrajDiff)")
    print(f"wrote {out / 'results.md'}, {out / 'results.json'}, {out / 'comparison.png'}")
    if video and last_ok is not None:
        from trackfuse.draw import render_video

        seq = Sequence.open(seq_dir)
        try:
            render_video(
                out / "annotated.mp4", last_ok[1], seq.info.seq_length, seq.info.frame_rate,
                seq.info.image_size, seq.read_frame if seq.has_frames else None,
            )  # fmt: skip
        finally:
            seq.close()
        print(
            f"wrote {out / 'annotated.mp4'} ({last_ok[0]}: hidden boxes dashed, spread where given)"
        )
    return rows

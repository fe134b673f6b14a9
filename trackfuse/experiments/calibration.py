"""Ground-plane self-calibration measured on simulated scenes with camera.json withheld:

    python -m trackfuse.experiments.calibration [--out runs/calibration] [--seeds 100-104]

For each preset (campus, street, crowd) and seed it simulates a scene (`--frames` frames at
10 Hz, cached under `--work`), reads it with trackfuse.io.datasets.Sequence.open, and runs
`trackfuse.calibrate.calibrate_from_boxes` on

- gt: the ground-truth boxes with their ids,
- det+ids: det.txt detections with ids taken from the ground truth they overlap (IoU >= 0.5;
  a stand-in for tracker ids),
- det: det.txt detections alone (scores >= 0.5; the calibration links them into IoU
  tracklets itself),

each with the intrinsics known (fx, fy, cx, cy of camera.json; its height and pitch never read)
and with the focal length estimated (camera=None), over warm-up windows of the first 5, 10 and
30 s and the whole run. It scores the height error (m), the pitch error (deg), the focal error,
how often the truth lies within 2 reported standard deviations, and `ground_err`: the median
relative error of the ground distance of the ground-truth feet (trackfuse.geometry.
foot_to_ground with the estimated camera against the true one; what phone dead reckoning and
ground-plane depth inherit). Optionally (`--mot17`, default ../shared/data/MOT17/train when
present) the estimates on real MOTChallenge ground truth (no camera truth there).

Writes OUT/calibration.json (every run) and OUT/calibration.md (the tables), and prints the
tables. Tuning was done on seeds 0-2; the default report seeds are 100-104.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from trackfuse.calibrate import calibrate_from_boxes
from trackfuse.geometry import CameraModel, foot_to_ground
from trackfuse.io.atomic import atomic_write_text
from trackfuse.io.datasets import Sequence

PRESETS = ("campus", "street", "crowd")
SOURCES = ("gt", "det+ids", "det")
WINDOWS_S = (5.0, 10.0, 30.0, 0.0)  # 0: the whole run
DEFAULT_MOT17 = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "MOT17" / "train"


def parse_seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def simulated(work: Path, preset: str, seed: int, frames: int) -> Path:
    """The sequence folder of (preset, seed, frames), simulated on first use."""
    path = work / f"{preset}-{seed}-{frames}"
    if not (path / "seqinfo.ini").is_file():
        from trackfuse.sim.scene import simulate_scene, write_scene

        write_scene(simulate_scene(preset, seed, frames, render=False), path, video=False)
    return path


def match_gt_ids(seq: Sequence, iou_min: float = 0.5) -> np.ndarray:
    """Ids for det.txt rows: the ground-truth box each overlaps most (greedy per frame, IoU >=
    `iou_min`), -1 where none."""
    gt, det = seq.gt, seq.det
    ids = np.full(len(det), -1, dtype=np.int64)
    ev = gt.evaluated
    for k in det.frame_numbers:
        di = np.flatnonzero(det.frames == k)
        gi = np.flatnonzero((gt.frames == k) & ev)
        if len(gi) == 0:
            continue
        a, b = det.tlwh[di], gt.tlwh[gi]
        lt = np.maximum(a[:, None, :2], b[None, :, :2])
        rb = np.minimum(a[:, None, :2] + a[:, None, 2:], b[None, :, :2] + b[None, :, 2:])
        inter = np.prod(np.clip(rb - lt, 0.0, None), axis=-1)
        iou = inter / (np.prod(a[:, 2:], -1)[:, None] + np.prod(b[:, 2:], -1)[None] - inter)
        for _ in range(min(len(di), len(gi))):
            i, j = np.unravel_index(int(np.argmax(iou)), iou.shape)
            if iou[i, j] < iou_min:
                break
            ids[di[i]] = gt.ids[gi[j]]
            iou[i, :] = -1.0
            iou[:, j] = -1.0
    return ids


def ground_error(seq: Sequence, truth: CameraModel, est: CameraModel) -> float:
    """Median |Z_est / Z_true - 1| of the ground distance of the visible gt feet."""
    gt = seq.gt
    w, h = seq.image_size
    m = gt.evaluated & (gt.tlwh[:, 1] + gt.tlwh[:, 3] < h - 2)
    u = gt.tlwh[m, 0] + gt.tlwh[m, 2] / 2
    v = gt.tlwh[m, 1] + gt.tlwh[m, 3]
    _, z_true, _ = foot_to_ground(u, v, truth)
    _, z_est, _ = foot_to_ground(u, v, est)
    ok = np.isfinite(z_true) & np.isfinite(z_est) & (z_true > 0)
    if not ok.any():
        return float("nan")
    return float(np.median(np.abs(z_est[ok] / z_true[ok] - 1.0)))


def run_sequence(seq: Sequence, windows: tuple[float, ...]) -> list[dict[str, Any]]:
    cam = seq.camera
    truth = CameraModel(cam.fx, cam.fy, cam.cx, cam.cy, cam.height_m, cam.pitch_deg)
    intrinsics = CameraModel(cam.fx, cam.fy, cam.cx, cam.cy)  # camera.json's height, pitch withheld
    fps = seq.info.frame_rate
    gt, det = seq.gt, seq.det
    ev = gt.evaluated
    det_ids = match_gt_ids(seq)
    rows = []
    for src in SOURCES:
        for win in windows:
            last = math.inf if win <= 0 else win * fps
            if src == "gt":
                m = ev & (gt.frames <= last)
                kw = dict(tlwh=gt.tlwh[m], ids=gt.ids[m], frames=gt.frames[m])
            else:
                m = det.frames <= last
                if src == "det+ids":
                    m &= det_ids >= 0
                kw = dict(
                    tlwh=det.tlwh[m], scores=det.scores[m], frames=det.frames[m], min_score=0.5
                )
                if src == "det+ids":
                    kw["ids"] = det_ids[m]
            for focal in ("known", "estimated"):
                row: dict[str, Any] = {
                    "sequence": seq.name, "source": src, "window_s": win, "focal": focal,
                    "true_height_m": truth.height_m, "true_pitch_deg": truth.pitch_deg,
                    "true_focal_px": truth.fy,
                }  # fmt: skip
                t0 = time.perf_counter()
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        cal = calibrate_from_boxes(
                            image_size=seq.image_size,
                            camera=intrinsics if focal == "known" else None,
                            **kw,
                        )
                except ValueError as e:
                    row.update(error=str(e), seconds=time.perf_counter() - t0)
                    rows.append(row)
                    continue
                row.update(
                    seconds=time.perf_counter() - t0,
                    height_m=cal.height_m, height_std_m=cal.height_std_m,
                    pitch_deg=cal.pitch_deg, pitch_std_deg=cal.pitch_std_deg,
                    focal_px=cal.focal_px, focal_std_px=cal.focal_std_px,
                    boxes_used=cal.boxes_used,
                    people_used=cal.people_used or cal.tracklets_used,
                    height_err_m=cal.height_m - truth.height_m,
                    pitch_err_deg=cal.pitch_deg - truth.pitch_deg,
                    focal_err=cal.focal_px / truth.fy - 1.0,
                    ground_err=ground_error(seq, truth, cal.camera),
                )  # fmt: skip
                rows.append(row)
    return rows


def _fmt(x: float, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def summary_tables(rows: list[dict[str, Any]], windows: tuple[float, ...]) -> str:
    """Markdown: per preset, source, focal and window: mean / max |height error| (m), mean /
    max |pitch error| (deg), mean |focal error|, the share within 2 std (height, pitch) and
    the median ground-distance error."""
    out = [
        "| preset | boxes | focal | window | \\|dh\\| mean / max (m) | \\|dp\\| mean / max (deg) "
        "| \\|df\\|/f | within 2 std (h, p) | ground err | fails |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for preset in PRESETS:
        for src in SOURCES:
            for focal in ("known", "estimated"):
                for win in windows:
                    sel = [
                        r for r in rows
                        if r["sequence"].startswith(preset) and r["source"] == src
                        and r["focal"] == focal and r["window_s"] == win
                    ]  # fmt: skip
                    if not sel:
                        continue
                    ok = [r for r in sel if "error" not in r]
                    fails = len(sel) - len(ok)
                    wtxt = "whole" if win <= 0 else f"{win:g} s"
                    if not ok:
                        out.append(
                            f"| {preset} | {src} | {focal} | {wtxt} | - | - | - | - | - | {fails} |"
                        )
                        continue
                    dh = np.abs([r["height_err_m"] for r in ok])
                    dp = np.abs([r["pitch_err_deg"] for r in ok])
                    df = np.abs([r["focal_err"] for r in ok]) if focal == "estimated" else None
                    in_h = np.mean([abs(r["height_err_m"]) <= 2 * r["height_std_m"] for r in ok])
                    in_p = np.mean([abs(r["pitch_err_deg"]) <= 2 * r["pitch_std_deg"] for r in ok])
                    ge = np.nanmedian([r["ground_err"] for r in ok])
                    out.append(
                        f"| {preset} | {src} | {focal} | {wtxt} | {_fmt(dh.mean())} / {_fmt(dh.max())} "
                        f"| {_fmt(dp.mean())} / {_fmt(dp.max())} "
                        f"| {_fmt(df.mean()) if df is not None else '-'} "
                        f"| {in_h:.0%}, {in_p:.0%} | {ge:.1%} | {fails} |"
                    )
    return "\n".join(out)


def run_mot17(root: Path) -> list[dict[str, Any]]:
    """Estimates (focal unknown) on MOTChallenge ground truth: all evaluated boxes, and only
    those at least half visible."""
    rows = []
    for d in sorted(p for p in root.iterdir() if (p / "seqinfo.ini").is_file()):
        seq = Sequence.open(d)
        if seq.gt is None:
            continue
        gt = seq.gt
        for subset, m in (
            ("gt", gt.evaluated),
            ("gt vis>=0.5", gt.evaluated & (np.nan_to_num(gt.visibility, nan=1.0) >= 0.5)),
        ):
            row: dict[str, Any] = {"sequence": seq.name, "subset": subset}
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    cal = calibrate_from_boxes(
                        gt.tlwh[m], seq.image_size, ids=gt.ids[m], frames=gt.frames[m]
                    )
            except ValueError as e:
                row["error"] = str(e)
                rows.append(row)
                continue
            hfov = 2 * math.degrees(math.atan(seq.image_size[0] / 2 / cal.focal_px))
            row.update(
                height_m=cal.height_m, height_std_m=cal.height_std_m, pitch_deg=cal.pitch_deg,
                pitch_std_deg=cal.pitch_std_deg, focal_px=cal.focal_px,
                focal_std_px=cal.focal_std_px, hfov_deg=hfov, boxes_used=cal.boxes_used,
                people_used=cal.people_used, notes=list(cal.notes),
            )  # fmt: skip
            rows.append(row)
    return rows


def mot17_table(rows: list[dict[str, Any]]) -> str:
    out = [
        "| sequence | boxes | height (m) | pitch (deg) | focal (px) | HFOV (deg) | boxes used | people |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['sequence']} | {r['subset']} | {r['error']} | | | | | |")
            continue
        out.append(
            f"| {r['sequence']} | {r['subset']} | {r['height_m']:.2f} ± {r['height_std_m']:.2f} "
            f"| {r['pitch_deg']:.1f} ± {r['pitch_std_deg']:.1f} "
            f"| {r['focal_px']:.0f} ± {r['focal_std_px']:.0f} | {r['hfov_deg']:.0f} "
            f"| {r['boxes_used']} | {r['people_used']} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m trackfuse.experiments.calibration", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", default="runs/calibration", help="folder for calibration.json / .md")
    p.add_argument("--work", default="runs/calibration/scenes", help="simulated scenes (cache)")
    p.add_argument("--presets", default=",".join(PRESETS))
    p.add_argument("--seeds", default="100-104", help="e.g. 100-104 or 0,1,2 (tuning: 0-2)")
    p.add_argument("--frames", type=int, default=600, help="frames at 10 Hz (600: 60 s)")
    p.add_argument(
        "--windows", default="5,10,30,0", help="warm-up windows, seconds (0: the whole run)"
    )
    p.add_argument(
        "--mot17",
        default=str(DEFAULT_MOT17),
        help="MOT17 train folder for the real-data estimates ('' to skip; skipped if absent)",
    )
    args = p.parse_args(argv)
    presets = [s for s in args.presets.split(",") if s]
    seeds = parse_seeds(args.seeds)
    windows = tuple(float(w) for w in args.windows.split(",") if w)
    work, out = Path(args.work), Path(args.out)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for preset in presets:
        for seed in seeds:
            seq = Sequence.open(simulated(work, preset, seed, args.frames))
            got = run_sequence(seq, windows)
            for r in got:
                r["sequence"] = f"{preset}-{seed}"
            rows.extend(got)
            whole = [r for r in got if r["window_s"] == windows[-1] and "error" not in r]
            print(
                f"{preset}-{seed}: "
                + "  ".join(
                    f"{r['source']}/{r['focal'][0]} dh={r['height_err_m']:+.2f} "
                    f"dp={r['pitch_err_deg']:+.2f}"
                    for r in whole
                ),
                flush=True,
            )
    sim_md = summary_tables(rows, windows)
    mot_rows: list[dict[str, Any]] = []
    mot_md = ""
    if args.mot17 and Path(args.mot17).is_dir():
        mot_rows = run_mot17(Path(args.mot17))
        mot_md = mot17_table(mot_rows)
    cmd = "python -m trackfuse.experiments.calibration " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    md = (
        f"# Self-calibration measurement\n\n`{cmd.strip()}` ({time.perf_counter() - t0:.0f} s)\n\n"
        f"Seeds {args.seeds}, {args.frames} frames at 10 Hz.\n\n{sim_md}\n"
        + (
            f"\n## MOT17 ground truth (focal estimated; no camera truth)\n\n{mot_md}\n"
            if mot_md
            else ""
        )
    )
    atomic_write_text(
        out / "calibration.json",
        json.dumps({"command": cmd.strip(), "simulated": rows, "mot17": mot_rows}, indent=1) + "\n",
    )
    atomic_write_text(out / "calibration.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

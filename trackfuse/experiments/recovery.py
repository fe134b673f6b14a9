"""The occlusion-recovery evaluation (issue 6, section 4): how much each part of the pipeline buys.

`trackfuse experiments recovery --out DIR` runs every configuration (rows) on

- the simulated test corpus (campus, street, crowd; split "test" seeds), and
- real pedestrian motion: MOT17 ground truth (../shared/data/MOT17) subsampled by an integer
  frame step to about 10 Hz (MOT17-05 stays at 14 Hz, MOT17-13 at 12.5 Hz), with
  detections derived from it (dropped where visibility < `min_visibility`, plus long synthetic
  occlusions: each person loses every detection for one 1.5-4 s span), and phone signals
  synthesised from the ground-truth trajectories by the simulator's sensor models
  (trackfuse.sim.sensors.synthesize_phone). The ground-plane trajectory comes from the box:
  depth Z = f * H_person / h_box (a pinhole camera with f = image width, person height 1.7 m),
  x = (cx - c_x) * Z / f; the receiver is at the camera.

and writes DIR/recovery.md, DIR/recovery.json and DIR/recovery.png.

Rows (`CONFIGS`): camera-only; + linear interpolation; + Kalman smoothing (these three as
ByteTrack outputs them: one id per tracker track); + linear + motion stitching
(trackfuse.stitch, camera only); + phones (linear);
+ phones + PDR (phone dead reckoning, trackfuse.fill.pdr, with each matched phone's
calibrated direction of walking, `PipelineConfig.heading_bearing`); + phones + PDR, no heading
(the same without the bearing);
+ phones + LTrajDiff (when the shipped checkpoint exists; other learned fillers with
`--checkpoint NAME=PATH`). Columns: HOTA, IDF1, IDSW, occluded_recall, occluded_iou (short and
long gaps), IoU-D on hidden spans, and frames per second of the whole pipeline (tracker,
matcher, filler; detections read from the file).

Each row is run and scored by `trackfuse.compare` (the per-sequence comparison the demo uses too).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trackfuse.compare import (
    RunConfig,
    clean_row,
    run_config,
    targets,
    write_plot,
    write_table,
)
from trackfuse.io.atomic import atomic_write_text

__all__ = ["CONFIGS", "run_recovery"]

CONFIGS: tuple[RunConfig, ...] = (
    RunConfig("camera-only", False, "none", stitch=False),
    RunConfig("camera + linear", False, "linear", stitch=False),
    RunConfig("camera + kalman", False, "kalman", stitch=False),
    RunConfig("camera + linear + motion stitching", False, "linear"),
    RunConfig("camera + phones", True, "linear"),
    RunConfig("camera + phones + PDR", True, "pdr"),
    RunConfig("camera + phones + PDR, no heading", True, "pdr", heading_bearing=False),
    RunConfig("camera + phones + LTrajDiff", True, "ltrajdiff"),
)


# ----------------------------------------------------------------------------- MOT17 data
PERSON_HEIGHT_M = 1.7


@dataclass(frozen=True, kw_only=True)
class Mot17Derivation:
    """How a MOT17 ground truth becomes a camera-plus-phones test sequence.

    Attributes:
        target_hz: frames are subsampled by round(fps / target_hz) (30 Hz -> 10 Hz).
        min_visibility: gt boxes less visible than this get no detection (the detector misses
            them); raising it makes more, shorter occlusions.
        occlusion_s: (min, max) seconds of the one long synthetic occlusion per person (all
            detections dropped), for people seen at least twice as long.
        jitter_frac: box jitter, standard deviation as a fraction of the box size.
        depth_noise_frac: relative noise of the detections' depth from box height.
        phone_fraction: fraction of people (seen >= 3 s) given a phone.
        max_frames: cut longer sequences (after subsampling) to this many frames.
    """

    target_hz: float = 10.0
    min_visibility: float = 0.3
    occlusion_s: tuple[float, float] = (1.5, 4.0)
    jitter_frac: float = 0.03
    depth_noise_frac: float = 0.1
    phone_fraction: float = 0.5
    max_frames: int = 300


def derive_mot17(
    src: str | Path, out: str | Path, *, seed: int = 0, config: Mot17Derivation | None = None
) -> Path:
    """Write a 10 Hz sequence folder from a MOT17 sequence's gt (see the module docstring):
    gt/gt.txt (subsampled, frames renumbered), gt/depth.txt (pinhole depth from box height),
    det/det.txt (from the gt, with misses, long occlusions, jitter and depth), camera.json
    (fx = fy = image width), phones/imu.csv, wifi.csv, owners.csv (synthesize_phone).

    Raises:
        FileNotFoundError: no seqinfo.ini or gt/gt.txt in `src`.
    """
    from trackfuse.io import datasets as ds
    from trackfuse.sim.sensors import SensorConfig, synthesize_phone

    cfg = config or Mot17Derivation()
    seq = ds.Sequence.open(src)
    try:
        if seq.gt is None:
            raise FileNotFoundError(f"{Path(src) / 'gt' / 'gt.txt'}: MOT17 ground truth needed")
        info, gt = seq.info, seq.gt
    finally:
        seq.close()
    rng = np.random.default_rng(seed)
    step = max(1, round(info.frame_rate / cfg.target_hz))
    rate = info.frame_rate / step
    keep = (gt.frames - 1) % step == 0
    new_frames = (gt.frames - 1) // step + 1
    n_frames = min((info.seq_length - 1) // step + 1, cfg.max_frames)
    keep &= new_frames <= n_frames
    g = ds.GroundTruth(new_frames[keep], gt.ids[keep], gt.tlwh[keep], gt.consider[keep],
                       gt.classes[keep], gt.visibility[keep])  # fmt: skip
    w, h = info.im_width, info.im_height
    cam = ds.CameraModel.default(w, h)
    depth = cam.fx * PERSON_HEIGHT_M / np.maximum(g.tlwh[:, 3], 1.0)
    person = g.consider & np.isin(g.classes, (1, -1))
    # Detections: visible pedestrians, minus one long occlusion per person.
    det_ok = person & (np.nan_to_num(g.visibility, nan=1.0) >= cfg.min_visibility)
    for pid in np.unique(g.ids[person]):
        rows = np.flatnonzero(person & (g.ids == pid))
        span = (g.frames[rows].max() - g.frames[rows].min()) / rate
        lo_s, hi_s = cfg.occlusion_s
        if span < 2 * lo_s:
            continue
        dur = rng.uniform(lo_s, min(hi_s, span / 2))
        start = g.frames[rows].min() + rng.uniform(0.25, 0.75) * (span - dur) * rate
        det_ok[rows[(g.frames[rows] >= start) & (g.frames[rows] < start + dur * rate)]] = False
    d_rows = np.flatnonzero(det_ok)
    tl = g.tlwh[d_rows].copy()
    tl += rng.normal(0.0, cfg.jitter_frac, (len(d_rows), 4)) * tl[:, [2, 3, 2, 3]]
    tl[:, 2:] = np.maximum(tl[:, 2:], 2.0)
    scores = np.clip(rng.normal(0.85, 0.08, len(d_rows)), 0.3, 1.0)
    d_depth = depth[d_rows] * np.exp(rng.normal(0.0, cfg.depth_noise_frac, len(d_rows)))
    order = np.argsort(g.frames[d_rows], kind="stable")
    det = ds.DetectionTable(g.frames[d_rows][order], tl[order], scores[order], d_depth[order])
    # Phones: ground-plane trajectories from the pinhole model, receiver at the camera.
    times = (np.arange(1, n_frames + 1) - 1) / rate
    imu_t, imu_p, imu_v = [], [], []
    wf: tuple[list, list, list, list] = ([], [], [], [])
    owners: dict[str, int] = {}
    sensors = SensorConfig(smooth_s=0.5)
    people = [p for p in np.unique(g.ids[person])]
    for pid in people:
        rows = np.flatnonzero(person & (g.ids == pid))
        fr = g.frames[rows]
        if (fr.max() - fr.min()) / rate < 3.0 or rng.random() >= cfg.phone_fraction:
            continue
        o = np.argsort(fr)
        rows, fr = rows[o], fr[o]
        z = depth[rows]
        cx = g.tlwh[rows, 0] + g.tlwh[rows, 2] / 2
        x = (cx - cam.cx) * z / cam.fx
        span = np.arange(fr.min(), fr.max() + 1)
        xy = np.stack([np.interp(span, fr, x), np.interp(span, fr, z)], axis=1)
        vis = np.interp(span, fr, np.nan_to_num(g.visibility[rows], nan=1.0))
        sig = synthesize_phone(times[span - 1], xy, np.zeros(2), rng, sensors,
                               los_blocked=vis < cfg.min_visibility)  # fmt: skip
        name = f"phone_{len(owners) + 1}"
        owners[name] = int(pid)
        imu_t.append(sig.imu_t)
        imu_v.append(sig.imu)
        imu_p.append(np.full(len(sig.imu_t), name))
        for lst, arr in zip(wf, (sig.wifi_t, sig.ftm_range, sig.ftm_std, sig.rssi)):
            lst.append(np.asarray(arr, np.float64))
    imu = wifi = None
    if owners:
        it, ip, iv = np.concatenate(imu_t), np.concatenate(imu_p), np.concatenate(imu_v)
        o = np.lexsort((ip, it))
        imu = ds.ImuTable(it[o], ip[o], iv[o])
        wt, wr, ws, wrs = (np.concatenate(a) for a in wf)
        wp = np.concatenate([np.full(len(a), n) for a, n in zip(wf[0], owners)])
        o = np.lexsort((wp, wt))
        wifi = ds.WifiTable(wt[o], wp[o], wr[o], ws[o], wrs[o])
    name = f"{info.name}-{rate:g}hz"
    new_info = ds.SeqInfo(name, rate, n_frames, w, h)
    ds.write_sequence(
        out, new_info, camera=cam, gt=g, gt_depth=ds.DepthTable(g.frames, g.ids, depth),
        det=det, imu=imu, wifi=wifi, owners=owners,
    )  # fmt: skip
    return Path(out)


# ----------------------------------------------------------------------------- the suite
def _combine_rows(name: str, parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One row over several sequences: counts combined as TrackEval does (metrics.combine),
    IoU-D weighted by predicted frames, fps = all frames / all seconds."""
    from trackfuse.metrics import combine

    ev = combine([p["_evaluation"] for p in parts])
    row: dict[str, Any] = {"name": name, **ev.metrics()}
    n = sum(p["iou_d_hidden_frames"] for p in parts)
    row["iou_d_hidden"] = (
        sum(p["iou_d_hidden"] * p["iou_d_hidden_frames"] for p in parts if p["iou_d_hidden_frames"])
        / n if n else float("nan")
    )  # fmt: skip
    row["iou_d_hidden_frames"] = n
    secs = sum(p["seconds"] for p in parts)
    row["frames"] = sum(p["frames"] for p in parts)
    row["fps"] = row["frames"] / secs if secs > 0 else float("inf")
    row["sequences"] = len(parts)
    return row


def run_group(
    folders: list[Path], configs: list[tuple[RunConfig, str | None]], *, progress: bool = True
) -> list[dict[str, Any]]:
    """Every configuration over every folder; one combined row per configuration. A
    configuration that cannot run (checkpoint absent, frame rate the model refuses) becomes a
    row with its reason under "skipped"."""
    rows = []
    for cfg, ckpt in configs:
        parts, reason = [], None
        for f in folders:
            try:
                parts.append(run_config(f, cfg, checkpoint=ckpt))
            except (FileNotFoundError, ValueError) as exc:
                reason = f"{Path(f).name}: {exc}"
                break
        if reason is not None or not parts:
            rows.append({"name": cfg.name, "skipped": reason or "no sequences"})
        else:
            rows.append(_combine_rows(cfg.name, parts))
        if progress:
            print(f"  {cfg.name}: {'not run (' + reason + ')' if reason else 'done'}", flush=True)
    return rows


def run_recovery(
    out: str | Path,
    *,
    n_sim: int = 3,
    frames: int = 600,
    mot17: str | Path | None = None,
    max_seqs: int | None = None,
    checkpoints: dict[str, str] | None = None,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, list[dict[str, Any]]]:
    """The whole evaluation (module docstring); writes OUT/recovery.md, .json, .png and the
    derived data under OUT/data. Returns {group: rows}."""
    from trackfuse.sim import simulate_corpus

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    configs: list[tuple[RunConfig, str | None]] = [(c, None) for c in CONFIGS]
    for name, path in (checkpoints or {}).items():
        configs.insert(-1, (RunConfig(f"camera + phones + {name}", True, str(path)), None))
    groups: dict[str, list[Path]] = {}
    if n_sim > 0:
        folders = simulate_corpus(out / "data" / "sim", "test", n_sim, frames, False,
                                  progress=progress)  # fmt: skip
        for f in folders:
            preset = f.name.split("-")[0]
            groups.setdefault(f"sim {preset}", []).append(f)
    if mot17 is not None:
        root = Path(mot17)
        srcs = sorted(
            p for p in root.rglob("seqinfo.ini") if (p.parent / "gt" / "gt.txt").is_file()
        )
        srcs = srcs[:max_seqs] if max_seqs else srcs
        if not srcs:
            raise FileNotFoundError(f"{root}: no MOT17 sequence with gt/gt.txt")
        groups["MOT17 (derived)"] = [
            derive_mot17(s.parent, out / "data" / "mot17" / s.parent.name, seed=seed + i)
            for i, s in enumerate(srcs)
        ]
    results: dict[str, list[dict[str, Any]]] = {}
    md = ["# Occlusion recovery\n", "Rows: the pipeline's configurations; columns: "
          "trackfuse.metrics (HOTA, IDF1, IDSW, occluded_recall / occluded_iou of gt boxes "
          "without a detection, short and long = under / over 1 s), iou_d_hidden (IoU-D of "
          "predicted boxes vs the followed person), fps of the whole pipeline.\n"]  # fmt: skip
    for group, folders in groups.items():
        if progress:
            print(f"{group}: {len(folders)} sequence(s)", flush=True)
        rows = run_group(folders, configs, progress=progress)
        results[group] = rows
        md.append(f"## {group} ({len(folders)} sequences)\n")
        md.append(write_table(rows))
        if group == "sim campus":
            md.append("\nTargets (campus):\n")
            md.extend(f"- {line}\n" for line in targets(rows))
        md.append("\n")
    text = "".join(md)
    atomic_write_text(out / "recovery.md", text)
    atomic_write_text(
        out / "recovery.json",
        json.dumps({g: [clean_row(r) for r in rows] for g, rows in results.items()}, indent=2)
        + "\n",
    )
    if results:
        first = next(iter(results))
        write_plot(out / "recovery.png", results[first], f"occlusion recovery: {first}")
    print(text)
    return results


def register(subparsers: argparse._SubParsersAction) -> None:
    """`trackfuse experiments recovery --out DIR` (registered by trackfuse.commands.experiments)."""

    def _count(lo: int):  # noqa: ANN202
        def parse(text: str) -> int:
            v = int(text)
            if v < lo:
                raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text}")
            return v

        return parse

    _non_negative, _positive = _count(0), _count(1)
    p = subparsers.add_parser(
        "recovery",
        help="occlusion recovery: camera-only vs + filling vs + phones vs + LTrajDiff",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--n-sim",
        type=_non_negative,
        default=3,
        help="simulated test scenes, presets cycling campus/street/crowd (default 3)",
    )
    p.add_argument("--frames", type=_positive, default=600, help="frames per simulated scene")
    default_mot = Path(__file__).resolve().parents[3] / "shared" / "data" / "MOT17"
    p.add_argument(
        "--mot17",
        default=str(default_mot),
        help="MOT17 folder with gt (default %(default)s; 'none' to skip)",
    )
    p.add_argument("--max-seqs", type=_positive, default=None, help="at most N MOT17 sequences")
    p.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="an extra learned infiller row (repeatable)",
    )
    p.add_argument("--seed", type=_non_negative, default=0)
    p.set_defaults(handler=_run)  # fmt: skip


def _run(args: argparse.Namespace) -> int:
    ckpts = {}
    for item in args.checkpoint:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--checkpoint wants NAME=PATH, got {item!r}")
        ckpts[name] = path
    mot = None if str(args.mot17).lower() == "none" else Path(args.mot17)
    if mot is not None and not mot.is_dir():
        print(f"MOT17 data not found at {mot}: the real-motion part is skipped")
        mot = None
    run_recovery(args.out, n_sim=args.n_sim, frames=args.frames, mot17=mot,
                 max_seqs=args.max_seqs, checkpoints=ckpts, seed=args.seed)  # fmt: skip
    return 0

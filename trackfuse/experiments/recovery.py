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
+ phones + PDR (phone dead reckoning, trackfuse.fill.pdr);
+ phones + LTrajDiff (when the shipped checkpoint exists; other learned fillers with
`--checkpoint NAME=PATH`). Columns: HOTA, IDF1, IDSW, occluded_recall, occluded_iou (short and
long gaps), IoU-D on hidden spans, and frames per second of the whole pipeline (tracker,
matcher, filler; detections read from the file).

`evaluate_tracks` and `hidden_iou_d` are the per-sequence evaluation the demo uses too.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.io.atomic import atomic_path, atomic_write_text
from trackfuse.types import Source, Track

__all__ = [
    "CONFIGS",
    "RunConfig",
    "evaluate_tracks",
    "hidden_iou_d",
    "run_config",
    "run_recovery",
    "write_table",
]

COLUMNS = (
    "HOTA",
    "IDF1",
    "IDSW",
    "occluded_recall",
    "occluded_recall_short",
    "occluded_recall_long",
    "occluded_iou_short",
    "occluded_iou_long",
    "iou_d_hidden",
    "fps",
)


@dataclass(frozen=True)
class RunConfig:
    """One row: a name, whether phones are used, the infill spec (none | linear | kalman |
    ltrajdiff | checkpoint path), the longest filled gap (None: the pipeline's default) and
    whether fragments are joined by motion (`PipelineConfig.stitch_by_motion`; the
    camera-only baselines run without, as ByteTrack does)."""

    name: str
    phones: bool
    infill: str
    max_gap_s: float | None = None
    stitch: bool = True


CONFIGS: tuple[RunConfig, ...] = (
    RunConfig("camera-only", False, "none", stitch=False),
    RunConfig("camera + linear", False, "linear", stitch=False),
    RunConfig("camera + kalman", False, "kalman", stitch=False),
    RunConfig("camera + linear + motion stitching", False, "linear"),
    RunConfig("camera + phones", True, "linear"),
    RunConfig("camera + phones + PDR", True, "pdr"),
    RunConfig("camera + phones + LTrajDiff", True, "ltrajdiff"),
)


# ----------------------------------------------------------------------------- evaluation
def _track_arrays(tracks: list[Track], image_size: tuple[float, float]) -> tuple[NDArray, ...]:
    """(frames, ids, tlwh, phone) of the boxes that overlap the image (tracks.txt's rows)."""
    if not tracks:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0, object)
    frames = np.concatenate([t.frames for t in tracks])
    ids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    phone = np.concatenate([np.full(len(t), t.phone_id or "", dtype=object) for t in tracks])
    keep = bx.inside_image(bx.layout_to_xyxy(lay), *image_size)
    return frames[keep], ids[keep], bx.layout_to_tlwh(lay[keep]), phone[keep]


def hidden_iou_d(seq: Any, tracks: list[Track], *, match_iou: float = 0.5) -> tuple[float, int]:  # noqa: ANN401
    """Mean IoU-D (trackfuse.metrics.iou_d, box IoU x depth agreement) over the predicted
    frames (source `predicted`) of the tracks, against the ground truth of the person each
    track follows: the gt id its observed boxes overlap (IoU >= match_iou) most often. Frames
    without a gt box of that person (outside the image) are not counted; a track that follows
    nobody counts 0 at each of its predicted frames (a box where no-one is).

    Returns:
        (mean IoU-D, number of predicted frames evaluated); (NaN, 0) when none.
    """
    from trackfuse.metrics import iou_d_per_frame

    gt = seq.gt
    if gt is None or not tracks:
        return float("nan"), 0
    depth = (
        seq.gt_depth.lookup(gt.frames, gt.ids) if seq.gt_depth is not None
        else np.full(len(gt.frames), np.nan)
    )  # fmt: skip
    order = np.argsort(gt.frames, kind="stable")
    g_frames, g_ids = gt.frames[order], gt.ids[order]
    g_xyxy = bx.tlwh_to_xyxy(gt.tlwh[order])
    g_lay = bx.tlwh_to_layout(gt.tlwh[order], depth[order])
    frames = np.concatenate([t.frames for t in tracks])
    tids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    src = np.concatenate([t.sources for t in tracks])
    pred = src == Source.PREDICTED
    if not pred.any():
        return float("nan"), 0
    # Which person each track follows: vote over its detected frames (all pairs at once).
    obs = np.flatnonzero(src == Source.DETECTED)
    lo = np.searchsorted(g_frames, frames[obs], "left")
    cnt = np.searchsorted(g_frames, frames[obs], "right") - lo
    rep = np.repeat(np.arange(len(obs)), cnt)
    offs = np.repeat(np.cumsum(cnt) - cnt, cnt)
    gidx = lo[rep] + np.arange(len(rep)) - offs
    best_vote: dict[int, tuple[int, int]] = {}  # track id -> (votes, gt id)
    if len(rep):
        iou = bx.iou_paired(bx.layout_to_xyxy(lay[obs[rep]]), g_xyxy[gidx])
        best = np.lexsort((-iou, rep))
        first = np.r_[True, rep[best][1:] != rep[best][:-1]]
        b = best[first]
        ok = iou[b] >= match_iou
        pairs = np.stack([tids[obs[rep[b[ok]]]], g_ids[gidx[b[ok]]]], axis=1)
        if len(pairs):
            uniq, votes = np.unique(pairs, axis=0, return_counts=True)
            for (tid, gid), v in zip(uniq.tolist(), votes.tolist()):
                if v > best_vote.get(tid, (0, 0))[0]:
                    best_vote[tid] = (v, gid)
    gid_of = {t: g for t, (_, g) in best_vote.items()}
    p_rows = np.flatnonzero(pred)
    p_gid = np.array([gid_of.get(int(t), -1) for t in tids[p_rows]], np.int64)
    span = int(max(g_ids.max(initial=0), 0)) + 2
    keys = g_frames.astype(np.int64) * span + g_ids
    korder = np.argsort(keys)
    q = frames[p_rows].astype(np.int64) * span + np.maximum(p_gid, 0)
    pos = np.clip(np.searchsorted(keys[korder], q), 0, max(len(keys) - 1, 0))
    hit = (keys[korder][pos] == q) & (p_gid >= 0) if len(keys) else np.zeros(len(q), bool)
    vals = np.zeros(len(p_rows))
    if hit.any():
        vals[hit] = iou_d_per_frame(lay[p_rows[hit]], g_lay[korder[pos[hit]]])
    counted = hit | (p_gid < 0)  # followed-nobody boxes count 0; off-image frames not at all
    if not counted.any():
        return float("nan"), 0
    return float(vals[counted].mean()), int(counted.sum())


def evaluate_tracks(seq: Any, tracks: list[Track], *, long_gap_s: float = 1.0) -> dict[str, Any]:  # noqa: ANN401
    """All figures of one run on an open `Sequence` (its gt, det and owners): the
    `trackfuse.metrics.evaluate_sequence` dict plus iou_d_hidden / iou_d_hidden_frames."""
    from trackfuse.metrics import evaluate_sequence

    gt = seq.gt
    if gt is None:
        raise ValueError(f"{seq.path}: no gt/gt.txt to evaluate against")
    frames, ids, tlwh, phone = _track_arrays(tracks, seq.info.image_size)
    phone_rows = (frames, ids, phone) if seq.owners and (phone != "").any() else None
    ev = evaluate_sequence(
        gt.frames, gt.ids, gt.tlwh, frames, ids, tlwh,
        num_frames=seq.info.seq_length, frame_rate=seq.info.frame_rate, name=seq.info.name,
        gt_consider=gt.consider.astype(np.int64), gt_classes=gt.classes,
        det_frames=None if seq.det is None else seq.det.frames,
        det_tlwh=None if seq.det is None else seq.det.tlwh,
        phone_rows=phone_rows, owners=seq.owners or None, long_gap_s=long_gap_s,
    )  # fmt: skip
    out: dict[str, Any] = dict(ev.metrics())
    out["iou_d_hidden"], out["iou_d_hidden_frames"] = hidden_iou_d(seq, tracks)
    out["_evaluation"] = ev
    return out


def run_config(
    seq_dir: str | Path,
    cfg: RunConfig,
    *,
    checkpoint: str | Path | None = None,
    out_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run one configuration on one sequence folder; returns its figures (and "tracks").

    Raises FileNotFoundError when the configuration's checkpoint is absent (callers report
    the row as not run)."""
    from trackfuse.io.datasets import Sequence, write_tracks
    from trackfuse.pipeline import build_pipeline

    seq = Sequence.open(seq_dir)
    try:
        pipe = build_pipeline(
            seq, infill=cfg.infill, phones=cfg.phones, checkpoint=checkpoint,
            max_gap_s=cfg.max_gap_s, stitch=cfg.stitch,
        )  # fmt: skip
        t0 = time.perf_counter()
        tracks = pipe.run(seq)
        secs = time.perf_counter() - t0
        m = evaluate_tracks(seq, tracks)
        m["fps"] = pipe.frame / secs if secs > 0 else float("inf")
        m["seconds"] = secs
        m["frames"] = pipe.frame
        m["tracks"] = tracks
        if out_dir is not None:
            write_tracks(out_dir, tracks, seq.info.image_size)
        return m
    finally:
        seq.close()


# ----------------------------------------------------------------------------- tables
def _fmt(v: Any) -> str:  # noqa: ANN401
    if v is None:
        return "n/a"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    f = float(v)
    if math.isnan(f):
        return "n/a"
    return f"{f:.0f}" if abs(f) >= 100 else f"{f:.3f}"


def write_table(rows: list[dict[str, Any]], columns: tuple[str, ...] = COLUMNS) -> str:
    """A Markdown table: one row per run ({"name": ..., column: value}), 'n/a' for NaN/None,
    and 'not run: REASON' for rows with a "skipped" reason."""
    head = "| run | " + " | ".join(columns) + " |"
    sep = "|---|" + "---|" * len(columns)
    lines = [head, sep]
    for r in rows:
        if r.get("skipped"):
            lines.append(f"| {r['name']} | not run: {r['skipped']} |" + " |" * (len(columns) - 1))
        else:
            lines.append(f"| {r['name']} | " + " | ".join(_fmt(r.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def _json_value(v: Any) -> Any:  # noqa: ANN401
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if math.isnan(float(v)) else float(v)
    return str(v)


def clean_row(r: dict[str, Any]) -> dict[str, Any]:
    """A row without its in-memory objects (tracks, evaluation), JSON-ready."""
    return {k: _json_value(v) for k, v in r.items() if not k.startswith("_") and k != "tracks"}


def write_plot(path: str | Path, rows: list[dict[str, Any]], title: str,
               columns: tuple[str, ...] = ("HOTA", "IDF1", "occluded_recall", "iou_d_hidden")) -> Path:  # fmt: skip
    """Grouped bar chart of `columns` (fractions) per run, written atomically (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if not r.get("skipped")]
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(len(done), 1)
    x = np.arange(len(columns))
    for i, r in enumerate(done):
        vals = [float(r.get(c)) if r.get(c) is not None else np.nan for c in columns]
        ax.bar(x + i * width, np.nan_to_num(vals), width, label=r["name"])
    ax.set_xticks(x + width * (len(done) - 1) / 2, columns)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction (higher is better)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return Path(path)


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


def targets(rows: list[dict[str, Any]]) -> list[str]:
    """The issue's campus targets, checked against the rows (best phone row vs camera +
    linear): IDF1 +10 points, IDSW at most half, occluded_recall_long >= 0.7, fps >= 50."""
    by = {r["name"]: r for r in rows if not r.get("skipped")}
    base = by.get("camera + linear")
    phone_rows = [r for n, r in by.items() if "phones" in n]
    if base is None or not phone_rows:
        return ["targets not checked: the camera + linear or a phones row did not run"]
    best = max(phone_rows, key=lambda r: r["IDF1"])
    out = []
    d = 100 * (best["IDF1"] - base["IDF1"])
    out.append(f"IDF1: {best['name']} {d:+.1f} points over camera + linear (target +10): "
               f"{'met' if d >= 10 else 'missed by %.1f points' % (10 - d)}")  # fmt: skip
    ratio = best["IDSW"] / base["IDSW"] if base["IDSW"] else float("nan")
    out.append(f"IDSW: {best['IDSW']} vs {base['IDSW']} (ratio {ratio:.2f}, target <= 0.5): "
               f"{'met' if ratio <= 0.5 else 'missed'}")  # fmt: skip
    rec = max(float(r.get("occluded_recall_long") or 0.0) for r in phone_rows)
    out.append(f"occluded_recall for gaps > 1 s: best phones row {rec:.3f} (target 0.7): "
               f"{'met' if rec >= 0.7 else 'missed by %.3f' % (0.7 - rec)}")  # fmt: skip
    fps = min(float(r["fps"]) for r in by.values())
    out.append(f"speed: slowest row {fps:.0f} frames/s (target >= 50 = 5x real time at 10 Hz): "
               f"{'met' if fps >= 50 else 'missed'}")  # fmt: skip
    return out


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

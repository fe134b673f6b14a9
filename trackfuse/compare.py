"""Compare run configurations on one sequence: track it each way, score each run, and write the
table and the plot. The demo (`trackfuse demo`) and the occlusion-recovery study
(`trackfuse experiments recovery`) are both made of these pieces.

- `RunConfig`: one row (phones or not, the `--infill` spec, the longest filled gap, stitching).
- `run_config(seq_dir, cfg)`: the run and its scores (`evaluate_tracks`: HOTA, IDF1, IDSW,
  occluded recall and IoU on short and long gaps, IoU-D on hidden spans, frames per second).
- `write_table`, `write_plot`, `clean_row`: Markdown table, bar chart, JSON-safe row;
  `targets`: the campus targets checked against the rows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.io.atomic import atomic_path
from trackfuse.types import Source, Track

__all__ = [
    "COLUMNS",
    "RunConfig",
    "clean_row",
    "evaluate_tracks",
    "hidden_iou_d",
    "run_config",
    "targets",
    "write_plot",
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
    ltrajdiff | checkpoint path), the longest filled gap (None: the pipeline's default),
    whether fragments are joined by motion (`PipelineConfig.stitch_by_motion`; the
    camera-only baselines run without, as ByteTrack does), whether the filler gets each
    matched phone's calibrated bearing (`PipelineConfig.heading_bearing`), whether hidden
    tracks with a phone are extended (`PipelineConfig.extend_hidden`) and whether people who
    come back into view are re-linked by their phone's ghost (`PipelineConfig.relink_ghosts`)."""

    name: str
    phones: bool
    infill: str
    max_gap_s: float | None = None
    stitch: bool = True
    heading_bearing: bool = True
    extend_hidden: bool = True
    relink_ghosts: bool = False


# ----------------------------------------------------------------------------- evaluation
def _track_arrays(tracks: list[Track], image_size: tuple[float, float]) -> tuple[NDArray, ...]:
    """(frames, ids, tlwh, phone) of the boxes that overlap the image (tracks.txt's rows)."""
    if not tracks:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0, object)
    frames = np.concatenate([t.frames for t in tracks])
    ids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    phone = np.concatenate([t.phone_rows() for t in tracks])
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
    from trackfuse.run import build_pipeline, run_sequence

    seq = Sequence.open(seq_dir)
    try:
        pipe = build_pipeline(
            seq, infill=cfg.infill, phones=cfg.phones, checkpoint=checkpoint,
            max_gap_s=cfg.max_gap_s, stitch=cfg.stitch, heading_bearing=cfg.heading_bearing,
            extend_hidden=cfg.extend_hidden, relink_ghosts=cfg.relink_ghosts,
        )  # fmt: skip
        t0 = time.perf_counter()
        tracks = run_sequence(pipe, seq)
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

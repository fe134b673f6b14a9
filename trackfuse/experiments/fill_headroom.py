"""What a better gap filler could still buy in the tracker: its filled boxes against an oracle.

    python -m trackfuse.experiments.fill_headroom --out DIR [--seeds 2000000-2000004]
        [--tune] [--presets campus,crowd] [--frames 900] [--work DIR] [--infill pdr ltrajdiff]

(the defaults: the ten random-north test scenes of `trackfuse.experiments.outofview`, phones
on, about 4 minutes on one core for both fillers)

Each scene runs through the whole pipeline (`trackfuse.run.build_pipeline` on det.txt, the
defaults but for `--infill`, with the simulator's camera as given: `calibrate="off"`, as
`trackfuse.experiments.outofview`), and its final tracks are scored (`trackfuse.compare.
evaluate_tracks`, combined over the scenes as TrackEval does) three ways:

- **as filled**: the tracks as the pipeline wrote them;
- **oracle on phone tracks**: every box of a track holding a phone that is not a detection
  (a filled gap, an extension, a motion-model frame) replaced by the ground-truth box of the
  person the track follows (its *majority person*: the person whose ground-truth box its
  detected boxes overlap by IoU >= 0.5 most often), where that person has one;
- **oracle on every track**: the same for all tracks.

The oracle keeps the tracks (ids, frames, joins) and changes only boxes: its rows are what a
filler could reach on the same spans if it put every box on the person the track follows,
i.e. the ceiling of a better LTrajDiff in this tracker. (On a wrong join, a gap between two
people, the oracle moves boxes that happened to cover the second person onto the first, so
the oracle rows can lose some recall there.)

The interior gaps (between two detected frames of a track) are then broken down: by the
track's phone over the gap (the person's own phone, another phone, none), by whether both
ends are the same person, and by the gap's length, with the frames' IoU against the
ground-truth box of the person at the gap's first end (frames where that person has none are
left out). A gap whose two ends are different people is a wrong join: no filler can make its
boxes right ("two people or unmatched" also holds the gaps with an end that matches nobody;
a track holding a phone whose first end matches nobody counts as "another phone").

Writes DIR/fill_headroom.md and DIR/fill_headroom.json (atomically). Scenes are cached
under --work (default DIR/scenes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trackfuse.boxes import iou_matrix, layout_to_tlwh, tlwh_to_xyxy
from trackfuse.io.atomic import atomic_write_text
from trackfuse.types import Source, Track

__all__ = [
    "GAP_BINS_S",
    "gap_records",
    "gap_table",
    "majority_person",
    "main",
    "oracle_fill",
]

F64 = NDArray[np.float64]
#: bins of interior gap length, seconds between the two detected frames
GAP_BINS_S: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0, np.inf)
#: IoU for "this box is this person"
MATCH_IOU = 0.5
#: the track's phone over a gap
PHONE_KINDS = ("own phone", "another phone", "no phone")
COLUMNS = ("HOTA", "IDF1", "IDSW", "occluded_recall_short", "occluded_recall_long",
           "occluded_iou_short", "occluded_iou_long")  # fmt: skip


class _Truth:
    """Ground-truth boxes by frame: `rows(frame)` -> (ids (G,), xyxy (G, 4))."""

    def __init__(self, frames: NDArray, ids: NDArray, tlwh: F64) -> None:
        f = np.asarray(frames, np.int64).reshape(-1)
        order = np.argsort(f, kind="stable")
        self.frames = f[order]
        self.ids = np.asarray(ids, np.int64).reshape(-1)[order]
        self.xyxy = tlwh_to_xyxy(np.asarray(tlwh, np.float64).reshape(-1, 4)[order])
        self.tlwh = np.asarray(tlwh, np.float64).reshape(-1, 4)[order]

    def span(self, frame: int) -> slice:
        lo, hi = np.searchsorted(self.frames, [frame, frame + 1])
        return slice(int(lo), int(hi))

    def person_at(self, frame: int, tlwh: F64) -> int | None:
        """The person whose box at `frame` overlaps `tlwh` best, if by IoU >= MATCH_IOU."""
        s = self.span(frame)
        if s.start == s.stop:
            return None
        iou = iou_matrix(tlwh_to_xyxy(tlwh.reshape(1, 4)), self.xyxy[s])[0]
        j = int(iou.argmax())
        return int(self.ids[s][j]) if iou[j] >= MATCH_IOU else None

    def box_of(self, frame: int, person: int) -> F64 | None:
        """(4,) tlwh of `person` at `frame`, or None."""
        s = self.span(frame)
        hit = np.flatnonzero(self.ids[s] == person)
        return self.tlwh[s][hit[0]] if len(hit) else None


def majority_person(track: Track, truth: _Truth) -> int | None:
    """The person whose ground-truth box the track's detected boxes overlap (IoU >= 0.5)
    most often (ties: the lowest id), or None when no detected box overlaps anyone."""
    tlwh = layout_to_tlwh(track.layouts)
    votes: dict[int, int] = {}
    for j in np.flatnonzero(track.sources == Source.DETECTED):
        p = truth.person_at(int(track.frames[j]), tlwh[j])
        if p is not None:
            votes[p] = votes.get(p, 0) + 1
    if not votes:
        return None
    return min(votes, key=lambda p: (-votes[p], p))


def oracle_fill(
    tracks: Sequence[Track], truth: _Truth, select: Callable[[Track], bool] | None = None
) -> list[Track]:
    """`tracks` with every non-detected box of the selected tracks (`select`, default all)
    replaced by its majority person's ground-truth box (cx, cy, w, h; depth kept) where that
    person has one at that frame; ids, frames, states and phones unchanged."""
    out = []
    for t in tracks:
        pid = majority_person(t, truth) if (select is None or select(t)) else None
        if pid is None:
            out.append(t)
            continue
        lay = t.layouts.copy()
        for j in np.flatnonzero(t.sources != Source.DETECTED):
            b = truth.box_of(int(t.frames[j]), pid)
            if b is not None:
                lay[j, :4] = [b[0] + b[2] / 2, b[1] + b[3] / 2, b[2], b[3]]
        out.append(replace(t, layouts=lay))
    return out


def gap_records(
    tracks: Sequence[Track], truth: _Truth, owners: dict[str, int], frame_rate: float
) -> F64:
    """(R, 4) one row per non-detected frame inside an interior gap of a track (between two
    detected frames): [gap length s, phone kind (0 own, 1 another, 2 none: the track's phone
    at the gap's first frame against the owner of the gap's first-end person), both ends the
    same person (1 / 0), IoU of the frame's box with the first-end person's ground-truth box
    (NaN where that person has none, or the first end matches nobody)]."""
    rows: list[tuple[float, int, int, float]] = []
    for t in tracks:
        det = np.flatnonzero(t.sources == Source.DETECTED)
        if len(det) < 2:
            continue
        tlwh = layout_to_tlwh(t.layouts)
        xyxy = tlwh_to_xyxy(tlwh)
        phones = t.phone_rows()
        for a, b in zip(det[:-1], det[1:]):
            if b - a < 2:
                continue
            pa = truth.person_at(int(t.frames[a]), tlwh[a])
            pb = truth.person_at(int(t.frames[b]), tlwh[b])
            span_s = float(t.frames[b] - t.frames[a]) / frame_rate
            ph = str(phones[a + 1] or "")
            kind = 2 if not ph else (0 if pa is not None and owners.get(ph) == pa else 1)
            same = int(pa is not None and pa == pb)
            for j in range(a + 1, b):
                g = None if pa is None else truth.box_of(int(t.frames[j]), pa)
                v = np.nan
                if g is not None:
                    v = float(iou_matrix(xyxy[j : j + 1], tlwh_to_xyxy(g.reshape(1, 4)))[0, 0])
                rows.append((span_s, kind, same, v))
    return np.asarray(rows, np.float64).reshape(-1, 4)


def gap_table(recs: F64, bins: Sequence[float] = GAP_BINS_S) -> list[dict[str, Any]]:
    """Rows of (phone kind, ends, gap-length bin): frames, frames with a truth box, their mean
    IoU and share with IoU >= 0.5."""
    out = []
    for k, kind in enumerate(PHONE_KINDS):
        for same, ends in ((1, "same person"), (0, "two people or unmatched")):
            for lo, hi in zip(bins[:-1], bins[1:]):
                m = (
                    (recs[:, 1] == k)
                    & (recs[:, 2] == same)
                    & (recs[:, 0] > lo)
                    & (recs[:, 0] <= hi)
                )
                if not m.any():
                    continue
                v = recs[m, 3]
                v = v[np.isfinite(v)]
                out.append({
                    "phone": kind, "ends": ends, "gap_s": [lo, None if np.isinf(hi) else hi],
                    "frames": int(m.sum()), "scored": int(len(v)),
                    "mean_iou": float(v.mean()) if len(v) else None,
                    "recovered": float((v >= MATCH_IOU).mean()) if len(v) else None,
                })  # fmt: skip
    return out


def run_scene(folder: Path, infill: str) -> dict[str, Any]:
    """One scene through the pipeline with `infill`; its evaluations as filled and under
    both oracles, and its gap records."""
    from trackfuse.compare import evaluate_tracks
    from trackfuse.experiments.outofview import run_collect
    from trackfuse.io.datasets import Sequence as Seq
    from trackfuse.run import build_pipeline

    seq = Seq.open(folder)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipe = build_pipeline(seq, detector="file", infill=infill, calibrate="off")
            t0 = time.perf_counter()
            _, tracks = run_collect(pipe, seq)
            secs = time.perf_counter() - t0
        gt = seq.gt
        if gt is None:
            raise ValueError(f"{folder}: no gt/gt.txt")
        ev = gt.subset(gt.evaluated)
        truth = _Truth(ev.frames, ev.ids, ev.tlwh)
        has_phone = lambda t: bool((t.phone_rows() != "").any())  # noqa: E731
        evals = {
            "as filled": evaluate_tracks(seq, tracks)["_evaluation"],
            "oracle on phone tracks": evaluate_tracks(
                seq, oracle_fill(tracks, truth, has_phone))["_evaluation"],
            "oracle on every track": evaluate_tracks(
                seq, oracle_fill(tracks, truth))["_evaluation"],
        }  # fmt: skip
        recs = gap_records(tracks, truth, dict(seq.owners or {}), seq.info.frame_rate)
    finally:
        seq.close()
    return {"evals": evals, "gaps": recs, "seconds": secs}


def _finite(v: Any) -> Any:  # noqa: ANN401
    """`v` with every non-finite float (a split without boxes) as None, for strict JSON."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, float | np.floating):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _f(v: Any) -> str:  # noqa: ANN401
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    return f"{v:.4f}" if isinstance(v, float) else str(v)


def markdown(summary: dict[str, Any], command: str) -> str:
    """The report: the compare columns per filler and view, then the gap breakdown."""
    lines = ["# Gap-filler headroom in the tracker", "", f"    {command}", "",
             f"Scenes: {summary['scenes']}", "",
             "| filler | boxes | " + " | ".join(COLUMNS) + " |",
             "|---" * (len(COLUMNS) + 2) + "|"]  # fmt: skip
    for inf, views in summary["compare"].items():
        for view, m in views.items():
            lines.append(f"| {inf} | {view} | " + " | ".join(_f(m.get(c)) for c in COLUMNS) + " |")
    lines += ["", f"Undetected ground-truth boxes: {summary['occluded_boxes']} "
              "(short / long gaps).", ""]  # fmt: skip
    for inf, rows in summary["gaps"].items():
        lines += [f"## Interior gaps of the final tracks, {inf}", "",
                  "| track's phone | ends | gap, s | frames | with truth | mean IoU | IoU >= 0.5 |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in rows:
            lo, hi = r["gap_s"]
            span = f"{lo:g}-{hi:g}" if hi is not None else f"> {lo:g}"
            lines.append(f"| {r['phone']} | {r['ends']} | {span} | {r['frames']} | {r['scored']} "
                         f"| {_f(r['mean_iou'])} | {_f(r['recovered'])} |")  # fmt: skip
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from tqdm import tqdm

    from trackfuse.experiments.outofview import add_scene_arguments, check_infill, scene_folders
    from trackfuse.metrics import combine

    ap = argparse.ArgumentParser(prog="python -m trackfuse.experiments.fill_headroom",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    add_scene_arguments(ap)
    ap.add_argument("--infill", nargs="+", default=["pdr", "ltrajdiff"],
                    help="fillers to run (`trackfuse track --infill`)")  # fmt: skip
    args = ap.parse_args(argv)
    for inf in args.infill:
        check_infill(ap, inf)
    folders, scenes = scene_folders(ap, args)
    compare: dict[str, dict[str, dict]] = {}
    gaps: dict[str, list] = {}
    boxes = ""
    for inf in args.infill:
        runs = [run_scene(f, inf) for f in tqdm(folders, desc=f"--infill {inf}", unit="scene")]
        compare[inf] = {}
        for view in runs[0]["evals"]:
            m = combine([r["evals"][view] for r in runs]).metrics()
            compare[inf][view] = {c: m.get(c) for c in COLUMNS}
            boxes = f"{m.get('occluded_boxes_short')} / {m.get('occluded_boxes_long')}"
        compare[inf]["as filled"]["seconds"] = sum(r["seconds"] for r in runs)
        gaps[inf] = gap_table(np.concatenate([r["gaps"] for r in runs]))
    summary = {"scenes": f"{scenes}, {args.frames} frames", "occluded_boxes": boxes,
               "compare": compare, "gaps": gaps}  # fmt: skip
    command = "python -m trackfuse.experiments.fill_headroom " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "fill_headroom.json",
                      json.dumps(_finite(summary), indent=1, allow_nan=False) + "\n")  # fmt: skip
    atomic_write_text(args.out / "fill_headroom.md", markdown(summary, command) + "\n")
    print(markdown(summary, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How well the phone paths' motion evidence tells a phone's owner from the people beside it.

    python -m trackfuse.experiments.motion_cue --out DIR --real CORPUS [--split tune]
    python -m trackfuse.experiments.motion_cue --out DIR --sequences SEQ...

Tracks every sequence once (phones on, the defaults; `--real` as the association experiment
does it: the phones' settings of `--uncalibrated-phones`, self-calibrated camera), labels
every track window (`PathConfig.window_s`) with the ground-truth person most of its boxes
match (the evaluation's CLEAR matching), and computes the motion + turn evidence of
`association.phone_paths` (`_evidence`) under each row's settings. For every phone and window
where its owner and at least one other labelled person are tracked, each (owner, other) pair
is scored: the AUC is the share of pairs where the owner's evidence for the phone is the
larger (ties count half), the margin the mean difference (nats before `temper`). Range
evidence is left out: this isolates the motion cue. Writes OUT/motion_cue.md and .json.

Rows (`PathConfig` overrides):

- "default": today's settings (1 s baseline, raw ground positions);
- "2 s": the baseline `motion_window_s` 2 s;
- "2 s, smoothed": plus `motion_smooth` and `speed_noise_aware` (centred mean positions, the
  speed's noise floor from each track's jitter);
- "2 s, smoothed, turn 0.1": the same with `turn_weight` 0.1 (half).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from trackfuse.boxes import layout_to_tlwh
from trackfuse.io.atomic import atomic_write_text
from trackfuse.metrics.mot import clear_identity
from trackfuse.metrics.preprocess import prepare_sequence
from trackfuse.types import State, Track

__all__ = ["ROWS", "main", "motion_auc", "window_people"]

_SMOOTH = {"motion_smooth": True, "speed_noise_aware": True, "motion_window_s": 2.0}
#: (row name, PathConfig overrides)
ROWS: tuple[tuple[str, dict[str, object]], ...] = (
    ("default", {}),
    ("2 s", {"motion_window_s": 2.0}),
    ("2 s, smoothed", _SMOOTH),
    ("2 s, smoothed, turn 0.1", {**_SMOOTH, "turn_weight": 0.1}),
)


def window_people(seq, tracks: Sequence[Track], edges: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """(N, K) the ground-truth id most of each track's boxes in each window match (-1: none).

    The matching is the evaluation's CLEAR matching (`trackfuse.metrics.mot.clear_identity`
    over the boxes tracks.txt would hold, out-of-view ones left out); `edges` (K + 1,) are
    0-based frame-row window edges."""
    gt, info = seq.gt, seq.info
    rows = [(t, t.states != State.OUT_OF_VIEW) for t in tracks]
    tr_f = np.concatenate([t.frames[k] for t, k in rows] + [np.zeros(0, np.int64)])
    tr_i = np.concatenate([np.full(int(k.sum()), t.id) for t, k in rows] + [np.zeros(0, np.int64)])
    tr_b = np.concatenate([layout_to_tlwh(t.layouts[k]) for t, k in rows] + [np.zeros((0, 4))])
    ev = prepare_sequence(gt.frames, gt.ids, gt.tlwh, tr_f, tr_i, tr_b,
                          num_frames=info.seq_length, frame_rate=info.frame_rate,
                          gt_consider=gt.consider.astype(np.int64), gt_classes=gt.classes)  # fmt: skip
    _, m = clear_identity(ev)
    out = np.full((len(tracks), len(edges) - 1), -1, dtype=np.int64)
    row_of = {t.id: n for n, t in enumerate(tracks)}
    n = np.array([row_of[int(i)] for i in m.track_ids], dtype=np.int64)
    k = np.searchsorted(edges, m.frames - 1, side="right") - 1
    ok = (k >= 0) & (k < out.shape[1])
    keys, cnt = np.unique(np.c_[n, k, m.gt_ids][ok], axis=0, return_counts=True)
    # per (track, window) the most matched person: sort by count, the last write wins
    order = np.argsort(cnt, kind="stable")
    out[keys[order, 0], keys[order, 1]] = keys[order, 2]
    return out


def motion_auc(
    runs: Sequence[tuple[object, list[Track], object, object, float | None, float]],
    rows: Sequence[tuple[str, Mapping[str, object]]] = ROWS,
) -> dict[str, dict[str, float]]:
    """{row: {"auc", "margin", "pairs"}} pooled over `runs`, each (sequence, tracks, phone
    tables, camera, receiver height m, frame rate Hz) as `trackfuse.run` ends them."""
    from trackfuse.association import phone_paths as pp

    tot = {name: Counter() for name, _ in rows}
    for seq, tracks, tables, camera, recv, fps in runs:
        owners = seq.owners or {}
        ftm = np.asarray(tables.ftm[..., 0], np.float64).reshape(len(tables.ids), -1)
        labels = None
        for name, over in rows:
            cfg = replace(pp.PathConfig(), **over)
            edges = pp._window_edges(len(tables.times), fps, cfg.window_s)
            if labels is None or labels.shape[1] != len(edges) - 1:
                labels = window_people(seq, tracks, edges)
            ev = pp._evidence(tracks, tables, ftm, camera, recv, edges, fps, cfg)
            obs = (ev["count"] > 0) & (labels >= 0)
            c = tot[name]
            for j, ph in enumerate(tables.ids):
                if ph not in owners:
                    continue
                mine = obs & (labels == owners[ph])
                rest = obs & (labels != owners[ph])
                for k in np.nonzero(mine.any(axis=0) & rest.any(axis=0))[0]:
                    a = ev["motion"][np.nonzero(mine[:, k])[0][0], j, k]
                    b = ev["motion"][rest[:, k], j, k]
                    c["pairs"] += len(b)
                    c["wins"] += float((a > b + 1e-9).sum() + 0.5 * (np.abs(a - b) <= 1e-9).sum())
                    c["margin"] += float((a - b).sum())
    return {name: {"auc": c["wins"] / max(c["pairs"], 1), "margin": c["margin"] / max(c["pairs"], 1),
                   "pairs": float(c["pairs"])} for name, c in tot.items()}  # fmt: skip


def _track_once(folder: Path, real: bool):  # noqa: ANN202
    from trackfuse.association.offline import phone_frame_tables
    from trackfuse.experiments import realtraj as rt
    from trackfuse.io.datasets import Sequence as Seq
    from trackfuse.run import build_pipeline, run_sequence

    seq = Seq.open(folder)
    with warnings.catch_warnings(), rt.matcher_overrides(dict(rt.REAL_MATCHER) if real else {}):
        warnings.simplefilter("ignore")
        pipe = build_pipeline(seq, detector="file", phones=True,
                              calibrate=rt.CALIBRATE if real else "off")  # fmt: skip
        tracks = run_sequence(pipe, seq)
    if not pipe._phone_frames or not hasattr(pipe.matcher, "camera"):
        raise SystemExit(f"motion_cue: {folder} has no phones")
    tables = phone_frame_tables(pipe._phone_frames, pipe._times)
    m = pipe.matcher
    return seq, tracks, tables, m.camera, m.config.receiver_height_m, m.frame_rate


def markdown(res: Mapping[str, Mapping[str, float]], command: str, scenes: str) -> str:
    """The table: AUC and margin per row."""
    lines = [f"# The motion cue: owner against the people beside it ({scenes})", "",
             f"    {command}", "", "| row | AUC | mean margin (nats) | pairs |", "|---|---|---|---|"]  # fmt: skip
    for name, r in res.items():
        lines.append(f"| {name} | {r['auc']:.3f} | {r['margin']:.3f} | {int(r['pairs'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trackfuse.experiments.motion_cue",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--real", type=Path, default=None, metavar="CORPUS",
                    help="the real-trajectory corpus (built there when absent)")  # fmt: skip
    ap.add_argument("--split", choices=("tune", "test"), default="tune",
                    help="with --real: its split (default tune)")  # fmt: skip
    ap.add_argument("--sequences", type=Path, nargs="+", default=None, metavar="SEQ",
                    help="sequence folders with gt/ and phones/ (owners.csv)")  # fmt: skip
    args = ap.parse_args(argv)
    if (args.real is None) == (args.sequences is None):
        ap.error("give --real CORPUS or --sequences SEQ...")
    real = args.real is not None
    if real:
        from trackfuse.experiments import realtraj as rt

        folders = rt.split_folders(args.real, args.split)
        scenes = f"real-trajectory {args.split} split, uncalibrated-correlated"
    else:
        folders = list(args.sequences)
        scenes = f"{len(folders)} sequence folders"
    missing = [str(f) for f in folders if not (f / "phones" / "owners.csv").is_file()]
    if missing:
        ap.error(f"no phones/owners.csv in {', '.join(missing)}")
    runs = []
    for f in folders:
        runs.append(_track_once(f, real))
        print(f"tracked {f.name}", file=sys.stderr, flush=True)
    res = motion_auc(runs)
    for r in runs:
        r[0].close()
    args.out.mkdir(parents=True, exist_ok=True)
    command = "python -m trackfuse.experiments.motion_cue " + " ".join(argv or sys.argv[1:])
    atomic_write_text(args.out / "motion_cue.md", markdown(res, command, scenes))
    atomic_write_text(args.out / "motion_cue.json", json.dumps(res, indent=1) + "\n")
    print(markdown(res, command, scenes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

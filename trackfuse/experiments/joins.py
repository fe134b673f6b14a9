"""Join precision end to end: how often the tracker gives one id to two different people.

    python -m trackfuse.experiments.joins --out DIR [--seeds 2000010-2000014] [--tune]
    python -m trackfuse.experiments.joins --out DIR --real CORPUS [--split test|tune]
    python -m trackfuse.experiments.joins --out DIR --sequences SEQ...   # any sequence folders
    python -m trackfuse.experiments.joins --out DIR ... --set KEY=VALUE... [--set ...]  # defaults vs changes

Tracks every scene with `trackfuse.run.track_sequence` (phones on, the defaults) once per row
and scores each join the run logged (joins.json: the phone matcher's online
re-identifications, the offline phone and motion joins; `trackfuse.metrics.joins`) against
the ground truth, next to HOTA, IDF1, IDSW, phone IDP and owner coverage, pooled over the
scenes (`trackfuse.metrics.combine`). Rows:

- "before": the settings before joins were measured (`MatcherConfig.reid_score` 3,
  `PathConfig.join_veto` 0);
- "default": today's defaults.

Scenes: simulated random-north campus and crowd scenes (the out-of-view experiment's, 900
frames, cached in WORK; test seeds unless `--tune`), or with `--real` the real-trajectory
corpus (`trackfuse.experiments.realtraj`, uncalibrated-correlated, the phones' settings of
`--uncalibrated-phones`, self-calibrated camera), or with `--sequences` any sequence folders
with gt and phones (tracked as `trackfuse track` does). Writes OUT/joins.md and OUT/joins.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from trackfuse.io.atomic import atomic_write_text

__all__ = ["ROWS", "main", "markdown", "run_row"]

#: (row name, matcher / paths overrides: `realtraj.matcher_overrides` keys)
ROWS: tuple[tuple[str, dict[str, object]], ...] = (
    ("before", {"reid_score": 3.0, "paths.join_veto": 0.0}),
    ("default", {}),
)
COLUMNS = ("HOTA", "IDF1", "IDSW", "phone_IDP", "owner_phone_recall")
KINDS = ("reid", "phone", "motion")


def run_row(
    folders: Sequence[Path], out: Path, overrides: Mapping[str, object], *, real: bool
) -> dict[str, Any]:
    """Track and evaluate every folder under `overrides`; the pooled metrics dict."""
    from trackfuse.experiments import realtraj as rt
    from trackfuse.metrics.evaluate import combine, evaluate_folder
    from trackfuse.run import track_sequence

    over = {**(rt.REAL_MATCHER if real else {}), **overrides}
    parts = []
    with warnings.catch_warnings(), rt.matcher_overrides(over):
        warnings.simplefilter("ignore")
        for f in folders:
            o = out / f.name
            track_sequence(f, o, detector="file", progress=False,
                           calibrate=rt.CALIBRATE if real else "off")  # fmt: skip
            parts.append(evaluate_folder(f, o, all_owners=True))  # abstaining counts
    return combine(parts).metrics()


def _cell(m: Mapping[str, Any], kind: str) -> str:
    n, w = m.get(f"joins_{kind}", 0), m.get(f"joins_{kind}_wrong", 0)
    return f"{n - w} / {w}"


def markdown(rows: Mapping[str, Mapping[str, Any]], command: str, scenes: str) -> str:
    """The table: whole-run figures and the joins right / wrong per kind."""
    head = ("| row | HOTA | IDF1 | IDSW | phone IDP | owner coverage | re-identifications right / "
            "wrong | phone joins | motion joins |")  # fmt: skip
    lines = [f"# Join precision ({scenes})", "", f"    {command}", "", head,
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, m in rows.items():
        nums = [
            f"{m[k]:.4f}" if isinstance(m.get(k), float) else str(m.get(k, "")) for k in COLUMNS
        ]
        lines.append(f"| {name} | " + " | ".join(nums + [_cell(m, k) for k in KINDS]) + " |")
    lines += ["", "A join is wrong when the 3 s before and after it are two people "
              "(trackfuse.metrics.joins); joins with a piece matched to nobody are left out.", ""]  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from trackfuse.experiments.outofview import add_scene_arguments, scene_folders

    ap = argparse.ArgumentParser(prog="python -m trackfuse.experiments.joins",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    add_scene_arguments(ap, seeds="2000010-2000014")
    ap.add_argument("--real", type=Path, default=None, metavar="CORPUS",
                    help="the real-trajectory corpus instead (built there when absent)")  # fmt: skip
    ap.add_argument("--split", choices=("tune", "test"), default="test",
                    help="with --real: its split (default test)")  # fmt: skip
    ap.add_argument("--sequences", type=Path, nargs="+", default=None, metavar="SEQ",
                    help="sequence folders (gt/, phones/) instead of simulated scenes")  # fmt: skip
    ap.add_argument("--set", nargs="+", action="append", default=None, metavar="KEY=VALUE",
                    help="run the defaults and one row with these overrides instead of ROWS "
                    "(`realtraj.matcher_overrides` keys, e.g. paths.motion_weight=0.05); "
                    "repeat --set for more rows")  # fmt: skip
    args = ap.parse_args(argv)
    real = args.real is not None
    rows_todo = ROWS
    if args.set:
        from trackfuse.experiments import realtraj as rt

        todo: list[tuple[str, dict[str, object]]] = [("default", {})]
        for pairs in args.set:
            try:
                todo.append((" ".join(pairs), rt.parse_overrides(pairs)))
            except ValueError as e:
                ap.error(f"--set: {e}")
        rows_todo = tuple(todo)
    if args.sequences:
        folders = list(args.sequences)
        missing = [str(f) for f in folders if not (f / "gt" / "gt.txt").is_file()]
        if missing:
            ap.error(f"--sequences: no gt/gt.txt in {', '.join(missing)}")
        scenes = f"{len(folders)} sequence folders"
    elif real:
        from trackfuse.experiments import realtraj as rt

        folders = rt.split_folders(args.real, args.split)
        scenes = f"real-trajectory {args.split} split, uncalibrated-correlated"
    else:
        folders, scenes = scene_folders(ap, args)
    rows = {}
    for i, (name, over) in enumerate(rows_todo):
        t0 = time.perf_counter()
        sub = ("default" if i == 0 else "set" if i == 1 else f"set-{i}") if args.set else name
        rows[name] = run_row(folders, args.out / sub, over, real=real)
        print(f"{name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    command = "python -m trackfuse.experiments.joins " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    md = markdown(rows, command, scenes)
    keep = [*COLUMNS] + [f"joins_{k}{s}" for k in KINDS for s in ("", "_wrong", "_unknown")]
    doc = {"scenes": scenes, "rows": {n: {k: m.get(k) for k in keep} for n, m in rows.items()}}
    atomic_write_text(args.out / "joins.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(args.out / "joins.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

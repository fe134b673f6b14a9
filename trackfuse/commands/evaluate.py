"""`trackfuse evaluate SEQ... --tracks DIR... [--json FILE] [--det DET...]`: MOT metrics.

Pairing of sequences and tracker output:
- as many DIRs as SEQs: the i-th DIR (or tracks.txt file) is for the i-th SEQ;
- one DIR for several SEQs (or one SEQ): DIR/<name>/tracks.txt, where <name> is the
  sequence's seqinfo.ini name (or its folder name), else DIR/tracks.txt for a single SEQ.

Prints a table (percentages) and, with --json, writes (atomically)
{"sequences": {"<seqinfo name>": {...}}, "combined": {...}} with ratios as fractions in [0, 1]
and counts as integers (keys: trackfuse.metrics.evaluate). MOTP is TrackEval's: the mean IoU of
the matched pairs. Undefined values (e.g. occluded_recall_long without long gaps) are null.
Occlusion metrics (gt boxes that no detection covers at IoU 0.5, gaps split at --long-gap-s)
use each SEQ's det/det.txt or --det; without either they are null. Phone-identity metrics
(phone_IDP, owner_phone_recall, phone_time_to_correct_*) appear where SEQ/phones/owners.csv
exists and tracks.csv beside tracks.txt carries phone ids. Join precision (joins_KIND,
joins_KIND_wrong, joins_KIND_unknown for KIND reid, ghost, phone, motion: how many of the
tracker's joins of two pieces under one id kept one person) appears in the JSON where
joins.json (written by `trackfuse track`) lies beside tracks.txt; the table's badJnPh and
badJnMo columns count the phone-driven and motion joins that joined two people.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

__all__ = ["register", "resolve_tracks", "run_evaluate"]

TABLE_COLUMNS: tuple[tuple[str, str, bool], ...] = (
    # (key, header, is_ratio)
    ("HOTA", "HOTA", True),
    ("DetA", "DetA", True),
    ("AssA", "AssA", True),
    ("MOTA", "MOTA", True),
    ("MOTP", "MOTP", True),
    ("IDF1", "IDF1", True),
    ("IDSW", "IDSW", False),
    ("FP", "FP", False),
    ("FN", "FN", False),
    ("MT", "MT", False),
    ("ML", "ML", False),
    ("occluded_recall_short", "occR<1s", True),
    ("occluded_recall_long", "occR>=1s", True),
    ("occluded_iou", "occIoU", True),
    ("phone_IDP", "phIDP", True),
    ("joins_phone_all_wrong", "badJnPh", False),
    ("joins_motion_wrong", "badJnMo", False),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="HOTA, CLEAR MOT, IDF1, occlusion recovery, phone identity and join precision of "
        "tracker output",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "sequences", nargs="+", metavar="SEQ", help="sequence folders (seqinfo.ini, gt/)"
    )
    p.add_argument(
        "--tracks",
        nargs="+",
        required=True,
        metavar="DIR",
        help="tracker output: one DIR per SEQ, or one DIR holding <seqname>/tracks.txt",
    )
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the JSON here")
    p.add_argument(
        "--det",
        nargs="+",
        type=Path,
        default=None,
        metavar="DET",
        help="detections the tracker used, one det.txt (or folder with det/det.txt) per SEQ, "
        "for the occlusion metrics (default: each SEQ's det/det.txt, when present)",
    )
    p.add_argument(
        "--benchmark",
        choices=("auto", "MOT15", "MOT16+", "MOT20"),
        default="auto",
        help="MOTChallenge preprocessing (auto: MOT15 when gt has no classes, MOT20 by name)",
    )
    p.add_argument(
        "--occluded-iou",
        type=float,
        default=0.5,
        help="IoU at which a track box recovers an undetected gt box (default 0.5)",
    )
    p.add_argument(
        "--long-gap-s",
        type=float,
        default=1.0,
        help="gaps without detection of at least this many seconds are 'long' (default 1.0)",
    )
    p.set_defaults(handler=_handle)


def resolve_tracks(sequences: list[Path], tracks: list[Path]) -> list[Path]:
    """The tracks.txt of each sequence (see the module docstring). Raises FileNotFoundError
    naming the paths tried, or ValueError for a count mismatch."""
    from trackfuse.io.datasets import read_seqinfo

    def txt(p: Path) -> Path:
        return p / "tracks.txt" if p.is_dir() else p

    if len(tracks) == len(sequences):
        out = [txt(t) for t in tracks]
        # one DIR for one SEQ may also be the DIR/<name>/ layout
        if len(tracks) == 1 and not out[0].is_file() and tracks[0].is_dir():
            out = _by_name(sequences, tracks[0], read_seqinfo)
    elif len(tracks) == 1:
        out = _by_name(sequences, tracks[0], read_seqinfo)
    else:
        raise ValueError(
            f"--tracks: got {len(tracks)} folders for {len(sequences)} sequences; give one per "
            "sequence, or one folder holding <seqname>/tracks.txt"
        )
    for s, t in zip(sequences, out):
        if not t.is_file():
            raise FileNotFoundError(f"{t}: tracker output for {s} not found")
    return out


def _by_name(sequences: list[Path], root: Path, read_seqinfo) -> list[Path]:  # noqa: ANN001
    out = []
    for s in sequences:
        tried = []
        names = []
        ini = s / "seqinfo.ini"
        if ini.is_file():
            names.append(read_seqinfo(ini).name)
        names.append(s.name)
        found = None
        for n in names:
            cand = root / n / "tracks.txt"
            tried.append(str(cand))
            if cand.is_file():
                found = cand
                break
        if found is None and len(sequences) == 1 and (root / "tracks.txt").is_file():
            found = root / "tracks.txt"
        if found is None:
            raise FileNotFoundError(f"tracker output for {s} not found; tried {', '.join(tried)}")
        out.append(found)
    return out


def run_evaluate(
    sequences: list[Path],
    tracks: list[Path],
    *,
    det: list[Path] | None = None,
    benchmark: str = "auto",
    occluded_iou: float = 0.5,
    long_gap_s: float = 1.0,
) -> dict:
    """Evaluate and return {"sequences": {name: metrics}, "combined": metrics} (JSON-ready)."""
    from trackfuse.metrics.evaluate import combine, evaluate_folder, to_json_value

    files = resolve_tracks(sequences, tracks)
    if det is not None and len(det) != len(sequences):
        raise ValueError(f"--det: got {len(det)} files for {len(sequences)} sequences")
    dets = det if det is not None else [None] * len(sequences)
    parts = []
    names: set[str] = set()
    for s, t, d in zip(sequences, files, dets):
        ev = evaluate_folder(
            s,
            t,
            det=d,
            benchmark=benchmark,
            occluded_iou_threshold=occluded_iou,
            long_gap_s=long_gap_s,
        )
        if ev.name in names:
            raise ValueError(f"{s}: sequence name {ev.name!r} given twice")
        names.add(ev.name)
        parts.append(ev)
    result = {
        "sequences": {p.name: {k: to_json_value(v) for k, v in p.metrics().items()} for p in parts},
        "combined": {k: to_json_value(v) for k, v in combine(parts).metrics().items()},
    }
    return result


def format_table(result: dict) -> str:
    """A fixed-width text table: one row per sequence and COMBINED; ratios in percent."""
    rows = list(result["sequences"].items()) + [("COMBINED", result["combined"])]
    width = max(8, *(len(n) for n, _ in rows))
    head = f"{'sequence':<{width}}" + "".join(f"{h:>9}" for _, h, _ in TABLE_COLUMNS)
    lines = [head, "-" * len(head)]
    for name, m in rows:
        cells = []
        for key, _, ratio in TABLE_COLUMNS:
            v = m.get(key)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                cells.append(f"{'-':>9}")
            elif ratio:
                cells.append(f"{100.0 * v:>9.2f}")
            else:
                cells.append(f"{int(v):>9d}")
        lines.append(f"{name:<{width}}" + "".join(cells))
    return "\n".join(lines)


def _handle(args: argparse.Namespace) -> int:
    from trackfuse.io.atomic import atomic_write_text

    result = run_evaluate(
        [Path(s) for s in args.sequences],
        [Path(t) for t in args.tracks],
        det=args.det,
        benchmark=args.benchmark,
        occluded_iou=args.occluded_iou,
        long_gap_s=args.long_gap_s,
    )
    print(format_table(result))
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    return 0

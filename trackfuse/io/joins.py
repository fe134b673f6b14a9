"""joins.json: the tracker's log of every join of two pieces of track under one id.

`trackfuse track` writes it beside tracks.txt (`Pipeline.joins`); `trackfuse evaluate` scores
it (`trackfuse.metrics.joins`). The format is in docs/formats.md.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

from trackfuse.types import JOIN_KINDS, Join

__all__ = ["read_joins", "write_joins"]


def write_joins(path: str | Path, joins: Iterable[Join]) -> Path:
    """Write joins.json (a list of the `Join` fields as objects) atomically."""
    from trackfuse.io.atomic import atomic_write_text

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, json.dumps([asdict(j) for j in joins], indent=1) + "\n")


def read_joins(path: str | Path) -> list[Join]:
    """Read a joins.json.

    Raises:
        ValueError: not a list of joins (naming the file, the entry and the field).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from exc
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a list of joins, got {type(data).__name__}")
    out = []
    for i, d in enumerate(data):
        if not isinstance(d, dict):
            raise ValueError(f"{path}: entry {i}: expected an object")
        for k in ("kind", "track_id", "joined_id", "end_frame", "start_frame"):
            if k not in d:
                raise ValueError(f"{path}: entry {i}: missing field {k!r}")
        kind = d["kind"]
        if kind not in JOIN_KINDS:
            raise ValueError(f"{path}: entry {i}: field 'kind': {kind!r} is not one of "
                             f"{', '.join(JOIN_KINDS)}")  # fmt: skip
        ints = {}
        for k in ("track_id", "joined_id", "end_frame", "start_frame"):
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{path}: entry {i}: field {k!r}: {v!r} is not an integer")
            if k.endswith("frame") and v < 1:
                raise ValueError(f"{path}: entry {i}: field {k!r}: frames start at 1, got {v}")
            ints[k] = v
        if ints["start_frame"] <= ints["end_frame"]:
            raise ValueError(f"{path}: entry {i}: start_frame {ints['start_frame']} is not after "
                             f"end_frame {ints['end_frame']}")  # fmt: skip
        phone = d.get("phone_id", "")
        if phone is None:
            phone = ""
        if not isinstance(phone, str):
            raise ValueError(f"{path}: entry {i}: field 'phone_id': {phone!r} is not a string")
        out.append(Join(kind, phone_id=phone, **ints))
    return out

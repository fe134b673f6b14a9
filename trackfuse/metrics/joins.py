"""Join precision: did the tracker's re-identifications and offline joins keep one person?

A *join* gives one id to two pieces of track: an earlier piece that ends at `end_frame` (its
last observed frame before the join) and a later one that starts at `start_frame`. The
pipeline logs every join it makes (`trackfuse.pipeline.Pipeline.joins`; `trackfuse track`
writes them to OUT/joins.json):

- "reid": the phone matcher re-identified a young track as a lost one (online);
- "ghost": a phone ghost gave a returning track its id (online, `--relink-ghosts`);
- "phone": offline, two tracks that carry the same phone were joined (`stitch_by_phone`);
- "motion": offline, two fragments were joined by motion alone (`stitch_by_motion`).

Each join is scored against the ground truth through the CLEAR matching of the final output:
the person of a piece is the gt id matched most often over its frames in the output within
`piece_s` seconds of the join (up to `end_frame` for the earlier piece, from `start_frame` for
the later one), never reaching past the neighbouring joins on the same id. A join is right
when both pieces are the same person, wrong when they are two people, and unknown when either
piece is matched to nobody (a false positive, or a piece the evaluation drops) or to two
people equally often. Longer `piece_s` judges a piece by more frames, and lets a tracker swap
near the join decide it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from trackfuse.metrics.mot import MatchTable
from trackfuse.types import JOIN_KINDS, Join

__all__ = ["JoinCounts", "score_joins"]


@dataclass(frozen=True)
class JoinCounts:
    """Scored joins per kind: {kind: (right, wrong, unknown)}; adds over sequences."""

    counts: Mapping[str, tuple[int, int, int]] = field(default_factory=dict)

    def __add__(self, other: JoinCounts) -> JoinCounts:
        out = dict(self.counts)
        for k, v in other.counts.items():
            a = out.get(k, (0, 0, 0))
            out[k] = (a[0] + v[0], a[1] + v[1], a[2] + v[2])
        return JoinCounts(out)

    def summary(self) -> dict[str, int]:
        """joins_KIND (right + wrong), joins_KIND_wrong and joins_KIND_unknown for every kind
        of `JOIN_KINDS`, plus joins_phone_all / _wrong over the phone kinds (reid, ghost,
        phone)."""
        out: dict[str, int] = {}
        for k in JOIN_KINDS:
            r, w, u = self.counts.get(k, (0, 0, 0))
            out[f"joins_{k}"], out[f"joins_{k}_wrong"], out[f"joins_{k}_unknown"] = r + w, w, u
        ph = [self.counts.get(k, (0, 0, 0)) for k in ("reid", "ghost", "phone")]
        out["joins_phone_all"] = sum(r + w for r, w, _ in ph)
        out["joins_phone_all_wrong"] = sum(w for _, w, _ in ph)
        return out


def _final_ids(joins: Sequence[Join]) -> dict[int, int]:
    """id -> the id it ends up under (offline joins absorb ids; online ones rename)."""
    parent: dict[int, int] = {}
    for j in joins:
        if j.kind in ("phone", "motion"):
            parent[j.joined_id] = j.track_id

    def root(i: int) -> int:
        seen = set()
        while i in parent and i not in seen:
            seen.add(i)
            i = parent[i]
        return i

    return {i: root(i) for i in set(parent) | {j.track_id for j in joins}}


def score_joins(
    joins: Iterable[Join], matches: MatchTable, frame_rate: float, *, piece_s: float = 3.0
) -> JoinCounts:
    """Score each join against the CLEAR matching `matches` of the final output (see the
    module docstring); `piece_s` seconds of each piece decide its person."""
    joins = list(joins)
    final = _final_ids(joins)
    n = max(1, int(round(piece_s * frame_rate)))
    by_track: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    order = np.lexsort((matches.frames, matches.track_ids))
    tids, frames, gts = matches.track_ids[order], matches.frames[order], matches.gt_ids[order]
    bounds = np.flatnonzero(np.diff(tids)) + 1
    for a, b in zip(np.r_[0, bounds], np.r_[bounds, len(tids)]):
        if b > a:
            by_track[int(tids[a])] = (frames[a:b], gts[a:b])

    def person(tid: int, lo: int, hi: int) -> int | None:
        f, g = by_track.get(tid, (np.zeros(0, np.int64), np.zeros(0, np.int64)))
        sel = g[(f >= lo) & (f <= hi)]
        if len(sel) == 0:
            return None
        vals, cnt = np.unique(sel, return_counts=True)
        top = np.argsort(-cnt, kind="stable")
        if len(cnt) > 1 and cnt[top[0]] == cnt[top[1]]:
            return None  # a tie: no majority person
        return int(vals[top[0]])

    # each final id's join boundaries: a piece ends at the next join, starts at the previous
    bounds_of: dict[int, list[tuple[int, int]]] = {}
    for j in joins:
        bounds_of.setdefault(final.get(j.track_id, j.track_id), []).append(
            (j.end_frame, j.start_frame)
        )
    out: dict[str, list[int]] = {}
    for j in joins:
        tid = final.get(j.track_id, j.track_id)
        others = [bd for bd in bounds_of[tid] if bd != (j.end_frame, j.start_frame)]
        lo = max([s for _, s in others if s <= j.end_frame], default=j.end_frame - n + 1)
        hi = min([e for e, _ in others if e >= j.start_frame], default=j.start_frame + n - 1)
        a = person(tid, max(lo, j.end_frame - n + 1), j.end_frame)
        b = person(tid, j.start_frame, min(hi, j.start_frame + n - 1))
        c = out.setdefault(j.kind, [0, 0, 0])
        if a is None or b is None:
            c[2] += 1
        elif a == b:
            c[0] += 1
        else:
            c[1] += 1
    return JoinCounts({k: (v[0], v[1], v[2]) for k, v in out.items()})

"""Phone-identity metrics (issue 4): is each camera track given the phone its person carries?

Inputs, all per (frame, track) rows:
- the tracker's phone assignment: frames (N,), track_ids (N,), phone_ids (N,) str, "" where
  the track has no phone at that frame (every row of tracks.csv);
- the CLEAR matching of tracks to ground truth (`trackfuse.metrics.mot.MatchTable`);
- owners: phone_id -> gt_id (phones/owners.csv).

A track-frame's phone is *correct* when the track is matched to a gt id at that frame and the
phone's owner is that gt id.

- IDP (ViTag): correct track-frames / track-frames with a phone. A phone on a track-frame that
  matches no gt (a false-positive box) counts as assigned and not correct.
- owner_phone_recall: over the frames in which a phone owner's gt box is evaluated, the
  fraction in which the gt is matched to a track that carries the owner's phone (owner
  coverage); owner_phone_recall_tracked: the same over the owner frames matched to any track
  (the matcher's share: an owner the tracker does not see cannot carry a phone).
- time to first correct phone: per track matched at least once to an owner's gt, seconds from
  the track's first frame to its first frame with the correct phone; tracks that never get it
  are counted (phone_never_correct_tracks) and left out of the mean and median.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from trackfuse.metrics.mot import MatchTable

__all__ = ["IdentityCounts", "phone_identity"]


@dataclass(frozen=True)
class IdentityCounts:
    """Counts of one sequence (or several added); `summary()` gives the metrics."""

    assigned: int = 0
    correct: int = 0
    owner_frames: int = 0
    owner_frames_correct: int = 0
    owner_frames_tracked: int = 0
    tracks_with_owner: int = 0
    never_correct: int = 0
    times_s: tuple[float, ...] = field(default_factory=tuple)

    def __add__(self, other: IdentityCounts) -> IdentityCounts:
        return IdentityCounts(
            assigned=self.assigned + other.assigned,
            correct=self.correct + other.correct,
            owner_frames=self.owner_frames + other.owner_frames,
            owner_frames_correct=self.owner_frames_correct + other.owner_frames_correct,
            owner_frames_tracked=self.owner_frames_tracked + other.owner_frames_tracked,
            tracks_with_owner=self.tracks_with_owner + other.tracks_with_owner,
            never_correct=self.never_correct + other.never_correct,
            times_s=self.times_s + other.times_s,
        )

    def summary(self) -> dict[str, float | int]:
        """phone_IDP, owner_phone_recall (fractions), phone_time_to_correct_mean_s / _median_s
        (seconds; NaN when no track got its phone), and the counts behind them."""
        nan = float("nan")
        t = np.asarray(self.times_s, dtype=np.float64)
        return {
            "phone_IDP": self.correct / self.assigned if self.assigned else nan,
            "owner_phone_recall": (
                self.owner_frames_correct / self.owner_frames if self.owner_frames else nan
            ),
            "owner_phone_recall_tracked": (
                self.owner_frames_correct / self.owner_frames_tracked
                if self.owner_frames_tracked
                else nan
            ),
            "phone_time_to_correct_mean_s": float(t.mean()) if t.size else nan,
            "phone_time_to_correct_median_s": float(np.median(t)) if t.size else nan,
            "phone_assigned_track_frames": int(self.assigned),
            "phone_correct_track_frames": int(self.correct),
            "phone_owner_frames": int(self.owner_frames),
            "phone_owner_frames_tracked": int(self.owner_frames_tracked),
            "phone_tracks_with_owner": int(self.tracks_with_owner),
            "phone_never_correct_tracks": int(self.never_correct),
        }


def phone_identity(
    frames: ArrayLike,
    track_ids: ArrayLike,
    phone_ids: ArrayLike,
    matches: MatchTable,
    owners: dict[str, int],
    *,
    frame_rate: float,
    owner_gt_frames: ArrayLike | None = None,
    owner_gt_ids: ArrayLike | None = None,
) -> IdentityCounts:
    """Phone-identity counts of one sequence (see the module docstring).

    Args:
        frames, track_ids, phone_ids: (N,) one row per track-frame (phone "" = none).
        matches: CLEAR (gt, track) matches per frame.
        owners: phone id -> gt id.
        frame_rate: frames per second (for the time to the first correct phone).
        owner_gt_frames, owner_gt_ids: (G,) every evaluated gt box (frame, id); needed for
            owner_phone_recall's denominator (when None, the matched gt boxes are used).
    """
    f = np.asarray(frames, dtype=np.int64).reshape(-1)
    tid = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    ph = np.asarray(phone_ids, dtype=object).reshape(-1)
    if not (f.shape == tid.shape == ph.shape):
        raise ValueError(f"phone assignment arrays not aligned: {f.shape} {tid.shape} {ph.shape}")
    ph = np.array(["" if (p is None or p != p) else str(p) for p in ph], dtype=object)
    owner_of = {str(k): int(v) for k, v in owners.items()}
    owner_gt = np.array([owner_of.get(p, -(1 << 62)) for p in ph], dtype=np.int64)  # (N,)
    has_phone = ph != ""

    # the gt id each track-frame is matched to (-1: none)
    span = int(max(tid.max(initial=0), matches.track_ids.max(initial=0))) + 1
    key_rows = f * span + tid
    key_match = matches.frames * span + matches.track_ids
    order = np.argsort(key_match)
    km = key_match[order]
    pos = np.searchsorted(km, key_rows)
    pos_ok = pos < len(km)
    found = np.zeros(len(f), dtype=bool)
    found[pos_ok] = km[pos[pos_ok]] == key_rows[pos_ok]
    matched_gt = np.full(len(f), -1, dtype=np.int64)
    matched_gt[found] = matches.gt_ids[order][pos[found]]
    correct = has_phone & found & (owner_gt == matched_gt)

    # owner frames: gt boxes of phone owners, correct when their matched track has the phone
    owner_ids = np.array(sorted(set(owner_of.values())), dtype=np.int64)
    if owner_gt_frames is None:
        of, oi = matches.frames, matches.gt_ids
    else:
        of = np.asarray(owner_gt_frames, dtype=np.int64).reshape(-1)
        oi = np.asarray(owner_gt_ids, dtype=np.int64).reshape(-1)
    is_owner = np.isin(oi, owner_ids)
    gspan = int(max(oi.max(initial=0), matches.gt_ids.max(initial=0))) + 1
    good_keys = np.unique(f[correct] * gspan + matched_gt[correct])
    owner_keys = of[is_owner] * gspan + oi[is_owner]
    owner_correct = int(np.isin(owner_keys, good_keys).sum())
    tracked_keys = np.unique(matches.frames * gspan + matches.gt_ids)
    owner_tracked = int(np.isin(owner_keys, tracked_keys).sum())

    # time from a track's first frame to its first correct phone
    times: list[float] = []
    tracks_with_owner = 0
    never = 0
    if len(f):
        owner_match = found & np.isin(matched_gt, owner_ids)
        for track in np.unique(tid):
            rows = tid == track
            if not owner_match[rows].any():
                continue
            tracks_with_owner += 1
            first = f[rows].min()
            good = f[rows & correct]
            if good.size == 0:
                never += 1
            else:
                times.append(float(good.min() - first) / float(frame_rate))
    return IdentityCounts(
        assigned=int(has_phone.sum()),
        correct=int(correct.sum()),
        owner_frames=int(is_owner.sum()),
        owner_frames_correct=owner_correct,
        owner_frames_tracked=owner_tracked,
        tracks_with_owner=tracks_with_owner,
        never_correct=never,
        times_s=tuple(times),
    )

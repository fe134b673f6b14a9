"""A track that holds a phone waits longer for its person (`track_buffer_phone_s`).

One person with a phone at a known range (5 m from the camera) walks right and is hidden for
3 s. A small real identity hook, written here, gives each observed track the phone whose
range is nearest its depth.
"""

from __future__ import annotations

import numpy as np

from trackfuse.tracker import Tracker, TrackerConfig, TrackSnapshot
from trackfuse.types import Detections, PhoneFrame

W, H = 640, 480
FPS = 10.0
RANGE_M = {"phone-A": 5.0, "phone-B": 8.0}  # each person's phone range (= the person's depth)


def box(cx: float, cy: float = 240.0, w: float = 40.0, h: float = 100.0) -> list[float]:
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


class RangeHook:
    """A phone matcher reduced to one rule: a phone's range is known (RANGE_M).

    on_frame gives each observed track without a phone the phone whose range is nearest its
    depth; with `drop_when_hidden`, a track that is not observed loses its phone (the tracker
    must then remember the lost track's phone itself).
    """

    def __init__(self, drop_when_hidden: bool = False) -> None:
        self.drop_when_hidden = drop_when_hidden

    def on_frame(self, snapshot: TrackSnapshot, phones: PhoneFrame | None) -> dict | None:
        out: dict[int, str | None] = {}
        rows = zip(snapshot.ids.tolist(), snapshot.phone_ids.tolist(), snapshot.states.tolist())
        for i, (tid, pid, state) in enumerate(rows):
            depth = snapshot.layouts[i, 4]
            if state != 0 and self.drop_when_hidden and pid:
                out[tid] = None
            elif state == 0 and not pid and np.isfinite(depth):
                out[tid] = min(RANGE_M, key=lambda p: abs(RANGE_M[p] - depth))
        return out or None

    def reidentify(self, new_tracks: TrackSnapshot, candidates: object) -> dict[int, int]:
        return {}


def _walk(hook: object | None, n: int = 20, hide: range = range(0), **cfg: object) -> list:
    """One person (phone-A's range) walking right 6 px a frame, unseen at frames `hide`."""
    trk = Tracker(TrackerConfig(**cfg), image_size=(W, H), frame_rate=FPS, identity_hook=hook)
    outs = []
    for k in range(n):
        rows = [] if k in hide else [box(100.0 + 6.0 * k)]
        det = Detections(np.array(rows).reshape(-1, 4), np.full(len(rows), 0.9),
                         depth=[RANGE_M["phone-A"]] * len(rows))  # fmt: skip
        outs.append(trk.update(det))
    return outs


def test_a_track_with_a_phone_waits_longer_for_its_person() -> None:
    """Hidden 3 s (30 frames at 10 fps), more than track_buffer_s 2 s: camera only, the
    person comes back under a new id; holding a phone, the track waits track_buffer_phone_s
    (4 s here; the default 2 s is off) and is re-found under its own id. A buffer no longer
    than 2 s changes nothing."""
    hide = range(5, 35)
    cam = _walk(None, n=40, hide=hide, track_buffer_phone_s=4.0)
    assert cam[-1].observed.ids.tolist() != [1]
    with_phone = _walk(RangeHook(), n=40, hide=hide, track_buffer_phone_s=4.0)
    assert with_phone[-1].observed.ids.tolist() == [1]
    assert with_phone[-1].phone_ids.tolist() == ["phone-A"]
    short = _walk(RangeHook(), n=40, hide=hide, track_buffer_phone_s=2.0)
    assert short[-1].observed.ids.tolist() != [1]
    # With a phone but dropped from the hidden track (the tracker remembers the phone).
    dropped = _walk(RangeHook(drop_when_hidden=True), n=40, hide=hide, track_buffer_phone_s=4.0)
    assert dropped[-1].observed.ids.tolist() == [1]

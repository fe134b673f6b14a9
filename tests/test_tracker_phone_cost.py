"""Phone-aware association: the identity hook's optional `detection_cost` penalties.

Two people with phones at known ranges (5 m and 8 m from the camera) walk towards each other,
overlap, and turn back. On boxes alone the tracker believes they crossed (the Kalman
prediction carries each track through the other person) and swaps their ids; the phone range
contradicts the swap, so with the hook each id stays with its person. A small real hook,
written here, assigns phones by range and scores detections by the distance between their
depth and the range of the track's phone.
"""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.tracker import IdentityHook, Tracker, TrackerConfig, TrackSnapshot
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
    must then remember the lost track's phone itself). detection_cost: |depth - range| per
    metre, NaN (no opinion) for tracks without a phone and detections without a depth.
    """

    def __init__(self, drop_when_hidden: bool = False, penalty_scale: float = 1.0) -> None:
        self.drop_when_hidden = drop_when_hidden
        self.penalty_scale = penalty_scale
        self.calls = 0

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

    def detection_cost(
        self, snapshot: TrackSnapshot, det_layouts: np.ndarray, phones: PhoneFrame | None
    ) -> np.ndarray:
        self.calls += 1
        assert det_layouts.shape[1] == 5
        pen = np.full((len(snapshot), len(det_layouts)), np.nan)
        for i, pid in enumerate(snapshot.phone_ids.tolist()):
            if pid:
                pen[i] = self.penalty_scale * np.abs(det_layouts[:, 4] - RANGE_M[pid])
        return pen


class ConstantHook(RangeHook):
    """Returns one fixed penalty matrix value (or shape) whatever the tracks."""

    def __init__(self, value: float, shape_delta: int = 0) -> None:
        super().__init__()
        self.value, self.shape_delta = value, shape_delta

    def detection_cost(self, snapshot, det_layouts, phones):  # noqa: ANN001, ANN201
        self.calls += 1
        return np.full((len(snapshot), len(det_layouts) + self.shape_delta), self.value)


def turn_back(k: int) -> tuple[float, float]:
    """Centres of A (from the left) and B (from the right), 8 px per frame; they meet at
    frame 15 (boxes overlapping for several frames) and both turn back."""
    a = 200.0 + 8.0 * min(k, 15) - 8.0 * max(k - 15, 0)
    b = 440.0 - 8.0 * min(k, 15) + 8.0 * max(k - 15, 0)
    return a, b


def run_turn_back(hook: object | None, **cfg: object) -> tuple[int, int, list]:
    """Ids on A's and on B's box at the last frame, after the meeting; and every frame."""
    cfg = {"phone_cost_weight": 1.0, **cfg}  # (the default is 0: off)
    trk = Tracker(TrackerConfig(**cfg), image_size=(W, H), frame_rate=FPS, identity_hook=hook)
    frames = []
    for k in range(30):
        a, b = turn_back(k)
        det = Detections(
            np.array([box(a), box(b, cy=236.0)]),
            np.array([0.9, 0.9]),
            depth=[RANGE_M["phone-A"], RANGE_M["phone-B"]],
        )
        out = trk.update(det)
        frames.append(out)
        if k == 2:  # before the meeting: A is on the left, B on the right
            left_id, right_id = out.ids[np.argsort(out.layouts[:, 0])].tolist()
    last = frames[-1].observed
    on_a = int(last.ids[np.argmin(np.abs(last.layouts[:, 0] - turn_back(29)[0]))])
    on_b = int(last.ids[np.argmin(np.abs(last.layouts[:, 0] - turn_back(29)[1]))])
    assert (on_a, on_b) in ((left_id, right_id), (right_id, left_id))
    return (on_a, on_b, frames) if left_id == 1 else (on_b, on_a, frames)


def test_hook_without_the_method_is_still_an_identity_hook() -> None:
    assert isinstance(RangeHook(), IdentityHook)

    class Minimal:
        def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
            return None

        def reidentify(self, new_tracks, candidates):  # noqa: ANN001, ANN201
            return {}

    assert isinstance(Minimal(), IdentityHook)
    a, b, _ = run_turn_back(Minimal())  # camera-only association: the swap (next test)
    assert (a, b) == (2, 1)


def test_camera_only_swaps_the_people_who_turn_back_and_the_phone_cost_prevents_it() -> None:
    # Camera only: the tracks coast through each other, so A ends under B's first id.
    a, b, _ = run_turn_back(None)
    assert (a, b) == (2, 1)
    # With the phones' ranges (5 m vs 8 m), the swap pairs cost 3 more each: gated out.
    hook = RangeHook()
    a, b, frames = run_turn_back(hook)
    assert (a, b) == (1, 2)
    assert hook.calls == 29  # every frame that had tracks and detections
    # Each id keeps its person's phone through the meeting, and both stay observed.
    for out in frames[3:]:
        assert dict(zip(out.ids.tolist(), out.phone_ids.tolist())) == {
            1: "phone-A",
            2: "phone-B",
        }
        assert (out.states == 0).all()


def test_weak_penalties_only_tip_close_calls() -> None:
    # 0.2 per metre: the wrong pairs cost 0.6 more, which is no gate by itself (a perfect
    # overlap at score 0.9 then costs 0.1 + 0.6 < match_thresh 0.8) but tips the frames
    # after the turn, where the swapped pairs overlap better.
    a, b, _ = run_turn_back(RangeHook(penalty_scale=0.2))
    assert (a, b) == (1, 2)
    # A tiny weight leaves the camera's (wrong) answer: the term is really weighed.
    a, b, _ = run_turn_back(RangeHook(), phone_cost_weight=0.01)
    assert (a, b) == (2, 1)


def test_weight_zero_no_opinion_and_no_phone_are_camera_only() -> None:
    base = run_turn_back(None)[2]

    def same(frames: list) -> bool:
        return all(
            np.array_equal(x.ids, y.ids) and np.array_equal(x.layouts, y.layouts)
            for x, y in zip(base, frames)
        )

    hook = RangeHook()
    run = run_turn_back(hook, phone_cost_weight=0.0, phone_cost_lost_weight=0.0)
    assert same(run[2]) and hook.calls == 0
    # Only the lost-track weight: the people never get lost here, so camera-only again.
    assert same(run_turn_back(RangeHook(), phone_cost_weight=0.0)[2])
    nan_hook = ConstantHook(np.nan)  # NaN: no opinion, treated as 0
    assert same(run_turn_back(nan_hook)[2]) and nan_hook.calls > 0
    neg_hook = ConstantHook(-5.0)  # negative penalties count as 0 (no bonus)
    assert same(run_turn_back(neg_hook)[2])

    class NoPhones(RangeHook):  # tracks never get a phone: the method is never asked
        def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
            return None

        def detection_cost(self, snapshot, det_layouts, phones):  # noqa: ANN001, ANN201
            raise AssertionError("called although no track holds a phone")

    assert same(run_turn_back(NoPhones())[2])


def test_bad_penalty_shape_is_an_error() -> None:
    with pytest.raises(ValueError, match="detection_cost returned"):
        run_turn_back(ConstantHook(0.0, shape_delta=1))


def test_config_bounds_of_the_weights() -> None:
    with pytest.raises(ValueError, match="phone_cost_weight"):
        TrackerConfig(phone_cost_weight=-1.0)
    with pytest.raises(ValueError, match="phone_cost_lost_weight"):
        TrackerConfig(phone_cost_lost_weight=float("nan"))
    # Off by default for tracked and for lost tracks (on the campus test scenes both added
    # identity switches); on, the tracked-track penalty is relative to the best candidate.
    assert TrackerConfig().phone_cost_weight == 0.0
    assert TrackerConfig().phone_cost_lost_weight == 0.0
    assert TrackerConfig().phone_cost_relative is True


@pytest.mark.parametrize("drop_when_hidden", [False, True])
def test_lost_track_is_not_refound_on_a_person_its_phone_contradicts(
    drop_when_hidden: bool,
) -> None:
    """A (5 m) walks right and is hidden at frames 8-13; at frame 10 B (8 m) steps out where
    A's prediction is and stands there. Camera only, A's lost track is re-found on B (a
    switch) and A comes back under a new id; with the phone cost, B starts its own track and
    A's lost track is re-found on A when A reappears (frame 14, 40 px further on).
    With `drop_when_hidden` the hook takes the phone away from hidden tracks: the tracker
    still scores a lost track by the phone it last held."""

    def run(hook: RangeHook | None, **cfg: float) -> tuple[list, Tracker]:
        cfg = {"phone_cost_weight": 1.0, **cfg}
        trk = Tracker(TrackerConfig(**cfg), image_size=(W, H), frame_rate=FPS, identity_hook=hook)
        outs = []
        for k in range(24):
            rows, depth = [], []
            xa = 100.0 + 10.0 * k
            if not 8 <= k < 14:  # A hidden at frames 8-13
                rows.append(box(xa))
                depth.append(RANGE_M["phone-A"])
            if 10 <= k:  # B appears at frame 10 on A's predicted box, and stands there
                rows.append(box(200.0, cy=243.0))
                depth.append(RANGE_M["phone-B"])
            det = Detections(np.array(rows), np.full(len(rows), 0.9), depth=depth)
            outs.append(trk.update(det))
        return outs, trk

    def id_at(out, x: float) -> int:  # noqa: ANN001
        obs = out.observed
        return int(obs.ids[np.argmin(np.abs(obs.layouts[:, 0] - x))])

    outs, _ = run(None)
    assert id_at(outs[10], 200.0) == 1  # camera only: B's box continues A's track ...
    assert id_at(outs[23], 330.0) != 1  # ... and A comes back under a new id
    hook = RangeHook(drop_when_hidden=drop_when_hidden)
    outs, trk = run(hook, phone_cost_lost_weight=1.0)
    assert 1 not in outs[10].observed.ids.tolist()  # B's box is not given to A's track
    assert id_at(outs[23], 200.0) != 1  # B is someone else
    assert id_at(outs[23], 330.0) == 1  # A re-found under its own id
    phone_of = {t.id: t.phone_id for t in trk.finalize()}
    assert phone_of[1] == "phone-A" and phone_of[id_at(outs[23], 200.0)] == "phone-B"
    # The lost-track term has its own weight: at 0 the re-finding is camera-only again.
    outs, _ = run(RangeHook(drop_when_hidden=drop_when_hidden), phone_cost_lost_weight=0.0)
    assert id_at(outs[10], 200.0) == 1


def test_the_hook_sees_predicted_tracks_and_only_the_usable_detections() -> None:
    seen: list[tuple[TrackSnapshot, np.ndarray]] = []

    class Recorder(RangeHook):
        def detection_cost(self, snapshot, det_layouts, phones):  # noqa: ANN001, ANN201
            seen.append((snapshot, det_layouts.copy()))
            return super().detection_cost(snapshot, det_layouts, phones)

    trk = Tracker(
        TrackerConfig(phone_cost_weight=1.0), image_size=(W, H), frame_rate=FPS,
        identity_hook=Recorder(),
    )  # fmt: skip
    trk.update(Detections(np.array([box(100.0)]), np.array([0.9]), depth=[5.0]))  # phone-A
    assert not seen  # no track held a phone before this frame's association
    # Frame 2: the person moved 10 px; a 0.05-score box (below low_thresh) and a 2x2 px box
    # (below min_box_area) are dropped before association, so the hook sees one detection.
    det = Detections(
        np.array([box(110.0), box(400.0), [10.0, 10.0, 12.0, 12.0]]),
        np.array([0.9, 0.05, 0.9]),
        depth=[5.2, 7.0, np.nan],
    )
    out = trk.update(det)
    snap, lay = seen[-1]
    assert lay.shape == (1, 5)
    np.testing.assert_allclose(lay[0], [110.0, 240.0, 40.0, 100.0, 5.2])
    assert snap.ids.tolist() == [1] and snap.phone_ids.tolist() == ["phone-A"]
    assert snap.frame == 2 and snap.layouts[0, 0] == pytest.approx(100.0)  # prediction (v=0)
    assert out.phone_ids.tolist() == ["phone-A"]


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


def test_relative_penalty_never_vetoes_a_tracks_only_candidate() -> None:
    """A penalty of 2 on every pair (an FTM reading far off) gates out the lone person's
    detection when absolute, so the track is lost every frame and reborn; relative to the
    track's best candidate it costs nothing, and tracking is camera-only."""
    cam = _walk(None)
    rel = _walk(ConstantHook(2.0), phone_cost_weight=1.0)
    assert all(np.array_equal(a.ids, b.ids) for a, b in zip(cam, rel))
    assert all(len(o) == 1 and (o.states == 0).all() for o in rel[1:])
    hook = ConstantHook(2.0)
    absolute = _walk(hook, phone_cost_weight=1.0, phone_cost_relative=False)
    assert hook.calls > 0
    assert any(len(o.observed) == 0 or o.observed.ids[0] != 1 for o in absolute[1:])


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

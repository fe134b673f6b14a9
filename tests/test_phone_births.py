"""Phone-vouched births: low-scored detections start tracks where a free phone reads their range."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.association.matcher import PhoneMatcher
from trackfuse.geometry import CameraModel
from trackfuse.tracker import Tracker, TrackerConfig
from trackfuse.types import Detections, PhoneFrame, State

CAM = CameraModel(1000.0, 1000.0, 640.0, 360.0)


class Vouch:
    """An identity hook that vouches for the detections `vouch` says, and changes nothing."""

    def __init__(self, vouch) -> None:  # noqa: ANN001
        self.vouch = vouch
        self.calls = 0

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        return None

    def reidentify(self, new_tracks, candidates):  # noqa: ANN001, ANN201
        return {}

    def birth_support(self, det_layouts, phones):  # noqa: ANN001, ANN201
        self.calls += 1
        return self.vouch(det_layouts)


def _frame(t: float) -> PhoneFrame:
    return PhoneFrame(t, np.array(["p"]), np.zeros((1, 19)), np.array([[8.0, 1.0]]),
                      np.array([-60.0]))  # fmt: skip


def _run(hook, score: float, n: int = 6) -> list[int]:  # noqa: ANN001
    tr = Tracker(TrackerConfig(), image_size=(1280, 720), frame_rate=10.0, identity_hook=hook)
    counts = []
    for k in range(n):
        det = Detections(np.array([[600.0, 300.0, 640.0, 400.0]]), np.array([score]),
                         depth=np.array([8.0]))  # fmt: skip
        counts.append(len(tr.update(det, _frame(k / 10), k / 10)))
    return counts


def test_a_vouched_low_score_detection_starts_a_track_an_unvouched_one_does_not() -> None:
    yes = Vouch(lambda lay: np.ones(len(lay), bool))
    no = Vouch(lambda lay: np.zeros(len(lay), bool))
    assert _run(yes, 0.65)[-1] == 1 and yes.calls >= 1
    assert _run(no, 0.65)[-1] == 0 and no.calls >= 1
    assert _run(yes, 0.55)[-1] == 0  # under new_track_thresh_phone (0.6)
    assert _run(None, 0.65)[-1] == 0  # camera only: the ordinary birth threshold
    assert _run(None, 0.85)[-1] == 1


def test_a_wrong_shape_from_the_hook_is_an_error() -> None:
    with pytest.raises(ValueError, match="birth_support"):
        _run(Vouch(lambda lay: np.ones(len(lay) + 1, bool)), 0.65)


def test_matcher_vouches_only_with_a_free_phone_at_the_detections_range() -> None:
    m = PhoneMatcher(camera=CAM, image_size=(1280, 720), frame_rate=10.0)
    near = np.array([[640.0, 360.0, 40.0, 100.0, 8.0], [640.0, 360.0, 40.0, 100.0, 20.0]])
    got = m.birth_support(near, _frame(0.0))
    assert got.tolist() == [True, False]
    assert m.birth_support(near, None) is None
    # once a track observed in the last frame holds the phone, it vouches for nothing
    for k in range(40):
        m.update(k / 10, [7], near[:1], None, _frame(k / 10))
    assert m.assignment == {7: "p"}
    assert m.birth_support(near, _frame(4.0)) is None


class GivePhone(Vouch):
    """Gives phone 'p' to every track; vouches for nothing."""

    def __init__(self) -> None:
        super().__init__(lambda lay: np.zeros(len(lay), bool))

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        changes = {int(t): "p" for t, had in zip(snapshot.ids, snapshot.phone_ids) if not had}
        return changes or None


def test_a_lost_phone_holder_re_finds_a_low_scored_detection_even_with_one_box() -> None:
    def run(on: bool) -> list[int]:
        cfg = TrackerConfig(low_stage_phone_lost=on)
        tr = Tracker(cfg, image_size=(1280, 720), frame_rate=10.0, identity_hook=GivePhone())
        seen = []
        for k in range(30):
            x = 600.0 + k
            if 10 <= k < 14:  # hidden: the track goes lost
                det = Detections(np.zeros((0, 4)), np.zeros(0))
            else:  # reappears partly visible: low score (one box: the small path)
                det = Detections(np.array([[x, 300.0, x + 40.0, 400.0]]),
                                 np.array([0.95 if k < 10 else 0.3]))  # fmt: skip
            out = tr.update(det, _frame(k / 10), k / 10)
            seen.append(int((out.states == State.OBSERVED).sum()) if len(out) else 0)
        return seen

    assert sum(run(True)[14:]) == 16  # observed again from the first low-scored box
    assert sum(run(False)[14:]) == 0  # ByteTrack: a lost track takes high scores only

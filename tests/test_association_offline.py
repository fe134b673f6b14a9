"""Offline phone identities: whole-track scores and the time-constrained assignment."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.association import offline
from trackfuse.geometry import CameraModel
from trackfuse.types import PhoneFrame, Source, State, Track

CAM = CameraModel(1000.0, 1000.0, 640.0, 360.0)
FPS = 10.0


def _track(tid: int, frames: np.ndarray, depth: float, cx: float = 640.0) -> Track:
    n = len(frames)
    lay = np.tile([cx, 360.0, 40.0, 100.0, depth], (n, 1))
    return Track(tid, frames, lay, np.full(n, 0.9), np.full(n, State.OBSERVED, np.int8),
                 np.full(n, Source.DETECTED, np.int8))  # fmt: skip


def _phone_frames(n: int, ranges: dict[str, float], rng: np.random.Generator) -> list:
    out = []
    for k in range(n):
        ids = list(ranges)
        ftm = np.array([[ranges[p] + rng.normal(0, 0.5), 1.0] for p in ids])
        out.append(PhoneFrame(k / FPS, np.array(ids), np.full((len(ids), 19), np.nan), ftm,
                              np.full(len(ids), np.nan), np.zeros(len(ids))))  # fmt: skip
    return out


def test_phone_frame_tables_stack_and_mark_missing() -> None:
    rng = np.random.default_rng(0)
    frames = _phone_frames(3, {"a": 5.0, "b": 9.0}, rng)
    frames[1] = None
    tab = offline.phone_frame_tables(frames, np.arange(3) / FPS)
    assert tab.ids == ["a", "b"]
    assert tab.ftm.shape == (2, 3, 2) and tab.imu.shape == (2, 3, 19)
    assert np.isnan(tab.ftm[:, 1]).all() and np.isfinite(tab.ftm[:, [0, 2], 0]).all()
    with pytest.raises(ValueError, match="phone frames"):
        offline.phone_frame_tables(frames, np.arange(4) / FPS)


def test_scores_favour_the_phone_at_the_tracks_range() -> None:
    rng = np.random.default_rng(1)
    n = 60
    frames = _phone_frames(n, {"near": 8.0, "far": 16.0}, rng)
    tab = offline.phone_frame_tables(frames, np.arange(n) / FPS)
    tracks = [_track(1, np.arange(1, n + 1), 8.0), _track(2, np.arange(1, n + 1), 16.0)]
    s = offline.track_phone_scores(tracks, tab, CAM, frame_rate=FPS)
    assert s.shape == (2, 2)
    assert s[0, 0] > s[0, 1] + 10 and s[1, 1] > s[1, 0] + 10
    got = offline.assign_phones(tracks, s, tab.ids)
    assert got == {1: "near", 2: "far"}


def test_a_track_never_seen_gives_no_evidence() -> None:
    rng = np.random.default_rng(2)
    tab = offline.phone_frame_tables(_phone_frames(20, {"a": 8.0}, rng), np.arange(20) / FPS)
    t = _track(1, np.arange(1, 11), 8.0)
    t.states[:] = State.OCCLUDED
    assert offline.track_phone_scores([t], tab, CAM, frame_rate=FPS)[0, 0] == 0.0
    assert offline.assign_phones([t], np.zeros((1, 1)), tab.ids) == {}


def test_one_phone_per_person_at_a_time_but_shared_across_time() -> None:
    a = _track(1, np.arange(1, 101), 8.0)
    b = _track(2, np.arange(50, 151), 8.0)  # overlaps a by 51 frames: someone else
    c = _track(3, np.arange(160, 200), 8.0)  # after both: may be the same person as b
    scores = np.array([[80.0, 0.0], [90.0, 0.0], [30.0, 0.0]])
    got = offline.assign_phones([a, b, c], scores, ["p", "q"])
    assert got == {2: "p", 3: "p"}  # b (best) claims p; a overlaps b; c follows b


def test_margin_and_accept_score_leave_ambiguous_tracks_unassigned() -> None:
    a = _track(1, np.arange(1, 50), 8.0)
    cfg = offline.OfflineConfig(accept_score=4.0, margin=2.0)
    assert offline.assign_phones([a], np.array([[10.0, 9.0]]), ["p", "q"], config=cfg) == {}
    assert offline.assign_phones([a], np.array([[3.0, 0.0]]), ["p", "q"], config=cfg) == {}
    assert offline.assign_phones([a], np.array([[10.0, 5.0]]), ["p", "q"], config=cfg) == {1: "p"}
    with pytest.raises(ValueError, match="scores must be"):
        offline.assign_phones([a], np.zeros((2, 2)), ["p", "q"])
    with pytest.raises(ValueError, match="margin"):
        offline.OfflineConfig(margin=-1.0)


def test_pipeline_joins_one_persons_tracks_across_a_long_occlusion_by_phone() -> None:
    """Integration: person A (phone "a", 8 m) vanishes for 8 s, longer than every track buffer; B
    (phone "b", 16 m) stays in view. With the offline assignment on, both of A's tracks keep phone
    "a", and finish() joins them under one id."""
    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.fill.classic import LinearInfiller
    from trackfuse.pipeline import Pipeline
    from trackfuse.tracker import Tracker
    from trackfuse.types import Detections

    rng = np.random.default_rng(3)
    n = 200
    tracker = Tracker(image_size=(1280, 720), frame_rate=FPS)
    matcher = PhoneMatcher(camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    pipe = Pipeline(None, tracker, matcher, LinearInfiller(max_gap_s=20.0))
    phones = _phone_frames(n, {"a": 8.0, "b": 16.0}, rng)
    for k in range(1, n + 1):
        boxes, depth = [[900.0, 300.0, 940.0, 400.0]], [16.0 + rng.normal(0, 0.3)]
        if not 60 <= k < 140:
            x = 300.0 + 2.0 * k
            boxes.append([x, 320.0, x + 60.0, 470.0])
            depth.append(8.0 + rng.normal(0, 0.3))
        det = Detections(np.array(boxes), np.full(len(boxes), 0.95), depth=np.array(depth))
        pipe.step(det, phones[k - 1], (k - 1) / FPS)
    pipe.flush()
    tracks = pipe.finish()
    by_phone = {t.phone_id: t for t in tracks if t.phone_id}
    assert set(by_phone) == {"a", "b"}
    a = by_phone["a"]
    assert a.frames[0] <= 5 and a.frames[-1] >= n - 5  # one id before and after
    assert len(tracks) == 2

"""PhoneMatcher.detection_cost: the tracker's phone-range penalty for track-detection pairs.

Hand-built frames: a camera looking along z, detections at known ranges, a track holding a
phone whose FTM range says where its person is."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_association_matcher import CAM, FPS, synth_scene

from trackfuse.association.geometry import track_range
from trackfuse.association.matcher import MatcherConfig, PhoneMatcher
from trackfuse.tracker import TrackSnapshot, TrackStatus
from trackfuse.types import PhoneFrame

IMU_NAN = np.full(19, np.nan)


def _layout_at_range(r: float, u: float = 640.0) -> np.ndarray:
    """A box centred on pixel row cy (no vertical offset) whose centre is r metres away."""
    rx = (u - CAM.cx) / CAM.fx
    depth = r / np.sqrt(1 + rx * rx)
    return np.array([u, CAM.cy, 40.0, 120.0, depth])


def _snapshot(ids, phone_ids, t=1.0) -> TrackSnapshot:
    k = len(ids)
    return TrackSnapshot(
        frame=int(t * FPS) + 1,
        t=t,
        ids=np.asarray(ids, dtype=np.int64),
        status=np.full(k, TrackStatus.TRACKED, dtype=np.int8),
        layouts=np.tile(_layout_at_range(10.0), (k, 1)),
        velocities=np.zeros((k, 4)),
        foot_points=np.zeros((k, 2)),
        depth_rate=np.zeros(k),
        states=np.zeros(k, dtype=np.int8),
        first_t=np.zeros(k),
        phone_ids=np.array(phone_ids, dtype=object),
    )


def _phones(t, ranges, stds=None, ages=None, ids=None) -> PhoneFrame:
    n = len(ranges)
    ids = ids or [f"p{i}" for i in range(n)]
    stds = np.full(n, 1.0) if stds is None else np.asarray(stds, float)
    ages = np.zeros(n) if ages is None else np.asarray(ages, float)
    ftm = np.stack([np.asarray(ranges, float), stds], -1)
    return PhoneFrame(t, ids, np.tile(IMU_NAN, (n, 1)), ftm, np.full(n, -60.0), ages)


def _matcher(**kw) -> PhoneMatcher:
    kw.setdefault("detection_min_hold_s", 0.0)  # these tests hand the phone over directly
    return PhoneMatcher(MatcherConfig(**kw), camera=CAM, image_size=(1280, 720), frame_rate=FPS)


def test_layouts_helper_gives_the_range():
    assert track_range(_layout_at_range(12.0, u=900.0)[None], CAM)[0] == pytest.approx(12.0)


def test_penalty_prefers_the_detection_at_the_phones_range():
    m = _matcher()
    dets = np.stack([_layout_at_range(8.0), _layout_at_range(14.0, u=700.0)])
    # Track 1 holds p0 (FTM 8 m), track 2 holds nothing, track 3 holds p1 (FTM 14 m).
    snap = _snapshot([1, 2, 3], ["p0", "", "p1"])
    cost = m.detection_cost(snap, dets, _phones(1.0, [8.2, 13.7]))
    assert cost.shape == (3, 2)
    assert np.isnan(cost[1]).all()  # no phone: no opinion
    assert cost[0, 0] == pytest.approx(0.0)  # within one sigma: consistent
    assert cost[2, 1] == pytest.approx(0.0)
    assert cost[0, 1] >= 1.0 and cost[2, 0] >= 1.0  # 6 m off with a 1 m std: inconsistent
    assert (cost[[0, 2]] >= 0).all()


def test_penalty_scales_with_reported_std_and_wifi_age():
    m = _matcher()
    dets = _layout_at_range(10.0)[None]
    snap = _snapshot([1], ["p0"])
    sharp = m.detection_cost(snap, dets, _phones(1.0, [7.0], stds=[0.5]))[0, 0]
    vague = m.detection_cost(snap, dets, _phones(1.0, [7.0], stds=[3.0]))[0, 0]
    stale = m.detection_cost(snap, dets, _phones(1.0, [7.0], stds=[0.5], ages=[2.0]))[0, 0]
    assert sharp > vague and sharp > stale
    assert vague == pytest.approx(0.0)  # 3 m off with a 3 m std is consistent


def test_longer_ftm_is_tolerated_more_than_shorter():
    """Blocked line of sight lengthens FTM, never shortens it."""
    m = _matcher()
    dets = _layout_at_range(10.0)[None]
    snap = _snapshot([1], ["p0"])
    longer = m.detection_cost(snap, dets, _phones(1.0, [13.0]))[0, 0]
    shorter = m.detection_cost(snap, dets, _phones(1.0, [7.0]))[0, 0]
    assert longer < shorter


def test_outlier_is_robust_and_sigmas_setting_moves_the_unit():
    dets = _layout_at_range(10.0)[None]
    snap = _snapshot([1], ["p0"])
    far = _matcher().detection_cost(snap, dets, _phones(1.0, [40.0]))[0, 0]
    assert 1.0 < far < 4.0  # 30 m off: strongly inconsistent, but bounded (log growth)
    at3 = _matcher().detection_cost(snap, dets, _phones(1.0, [10.0 - 3.0 * 1.16]))[0, 0]
    assert at3 == pytest.approx(1.0, abs=0.05)  # sigma = sqrt(1 + 0.5^2 + 0.3^2) at 10 m
    lenient = _matcher(detection_range_sigmas=6.0)
    assert lenient.detection_cost(snap, dets, _phones(1.0, [6.5]))[0, 0] < 0.5


@pytest.mark.parametrize("bad", [np.nan, -3.0])
def test_bad_or_missing_readings_give_no_opinion(bad):
    m = _matcher()
    dets = np.stack([_layout_at_range(8.0), _layout_at_range(12.0)])
    snap = _snapshot([1, 2], ["p0", "p9"])  # p9 never reported
    cost = m.detection_cost(snap, dets, _phones(1.0, [bad]))
    assert np.isnan(cost).all()
    assert np.isnan(m.detection_cost(snap, dets, None)).all()


def test_detection_without_depth_or_ground_gives_no_opinion():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the default camera's one-time warning
        m = PhoneMatcher(
            MatcherConfig(detection_min_hold_s=0.0), camera=None, image_size=(1280, 720),
            frame_rate=FPS,
        )  # fmt: skip
    det = _layout_at_range(10.0)
    det[4] = np.nan
    cost = m.detection_cost(_snapshot([1], ["p0"]), det[None], _phones(1.0, [10.0]))
    assert np.isnan(cost).all()  # default camera has no height: no ground-plane fallback


def test_no_phone_held_returns_none_and_empty_detections_work():
    m = _matcher()
    assert m.detection_cost(_snapshot([1, 2], ["", ""]), np.zeros((0, 5)), None) is None
    cost = m.detection_cost(_snapshot([1], ["p0"]), np.zeros((0, 5)), _phones(1.0, [5.0]))
    assert cost.shape == (1, 0)
    with pytest.raises(ValueError, match="det_layouts"):
        m.detection_cost(_snapshot([1], ["p0"]), np.zeros((2, 4)), None)


def test_uses_the_matchers_assignment_and_its_last_reading():
    """A track the tracker has not yet labelled uses the matcher's own assignment; a frame
    without a reading falls back on the phone's latest buffered one, aged."""
    scene = synth_scene(n_people=2, seconds=12, seed=3, outlier_frac=0.0)
    scene.visible[:] = True
    m = _matcher()
    for k in range(len(scene.t)):
        m.update(scene.t[k], [1, 2], scene.layouts[:, k], None, scene.phone_frame(k))
    assert m.assignment == {1: "phone00", 2: "phone01"}
    k = len(scene.t) - 1
    t_next = scene.t[k] + 0.1
    dets = scene.layouts[:, k]
    r = track_range(dets, CAM)
    snap = _snapshot([1, 2], ["", ""], t=t_next)
    cost = m.detection_cost(snap, dets, None)  # no readings this frame: buffered ones
    assert np.isfinite(cost).all()
    if abs(r[0] - r[1]) > 5.0:  # people far apart in range: the swap is vetoed
        assert cost[0, 1] > cost[0, 0] and cost[1, 0] > cost[1, 1]
    late = _snapshot([1, 2], ["", ""], t=t_next + 5.0)  # readings too old
    assert np.isnan(m.detection_cost(late, dets, None)).all()


def test_prevents_a_swap_in_a_tracker_like_assignment():
    """Two people cross; their boxes overlap, so IoU alone is ambiguous. With the phone
    penalty added, the assignment keeps each track on its own person."""
    from trackfuse.association.assignment import linear_assignment

    m = _matcher()
    dets = np.stack([_layout_at_range(6.0, u=650.0), _layout_at_range(15.0, u=640.0)])
    snap = _snapshot([1, 2], ["p0", "p1"])
    iou_cost = np.array([[0.40, 0.45], [0.45, 0.40]])  # IoU alone would swap them
    pen = m.detection_cost(snap, dets, _phones(1.0, [15.3, 6.4]))
    matches, _, _ = linear_assignment(iou_cost + 0.5 * np.nan_to_num(pen))
    assert {tuple(x) for x in matches.tolist()} == {(0, 1), (1, 0)}
    m0, _, _ = linear_assignment(iou_cost)
    assert {tuple(x) for x in m0.tolist()} == {(0, 0), (1, 1)}


def test_only_an_established_assignment_speaks():
    """With detection_min_hold_s, a track's phone counts only once the matcher has kept the
    pair for that long; the snapshot's phone alone (or a fresh match) gives no opinion."""
    scene = synth_scene(n_people=2, seconds=12, seed=3, outlier_frac=0.0)
    scene.visible[:] = True
    m = _matcher(detection_min_hold_s=2.0)
    dets = scene.layouts[:, 0]
    # Nothing assigned yet: the snapshot names phones, but they are not established.
    early = _snapshot([1, 2], ["phone00", "phone01"], t=scene.t[0])
    assert m.detection_cost(early, dets, scene.phone_frame(0)) is None
    first = None
    for k in range(len(scene.t)):
        m.update(scene.t[k], [1, 2], scene.layouts[:, k], None, scene.phone_frame(k))
        if first is None and m.assignment.get(1) == "phone00":
            first = k
            just = _snapshot([1, 2], ["", ""], t=scene.t[k])
            fresh = m.detection_cost(just, scene.layouts[:, k], scene.phone_frame(k))
            assert fresh is None or np.isnan(fresh[0]).all()
    assert first is not None and scene.t[-1] - scene.t[first] > 2.0
    assert m.assignment == {1: "phone00", 2: "phone01"}
    k = len(scene.t) - 1
    late = _snapshot([1, 2], ["", ""], t=scene.t[k])
    assert np.isfinite(m.detection_cost(late, scene.layouts[:, k], scene.phone_frame(k))).all()
    # A phone the matcher gives another track is not established for this one.
    wrong = _snapshot([1, 2], ["phone01", ""], t=scene.t[k])
    assert np.isnan(m.detection_cost(wrong, scene.layouts[:, k], scene.phone_frame(k))[0]).all()
    with pytest.raises(ValueError, match="detection_min_hold_s"):
        MatcherConfig(detection_min_hold_s=-1.0)

"""The tracker on hand-built frames: each event is commented where it happens."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from trackfuse import boxes as bx
from trackfuse.association.assignment import linear_assignment
from trackfuse.fill.base import InfillBatch, Infiller, InfillResult
from trackfuse.fill.classic import LinearInfiller
from trackfuse.tracker import (
    _CXCYWH_TO_XYXY,
    _XYXY_TO_CXCYWH,
    FrameTracks,
    IdentityHook,
    ReidCandidates,
    Tracker,
    TrackerConfig,
    TrackSnapshot,
    _assign,
    _iou,
)
from trackfuse.types import Detections, PhoneFrame, Source, State

W, H = 640, 480
FPS = 10.0


def box(cx: float, cy: float = 240.0, w: float = 40.0, h: float = 100.0) -> list[float]:
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(*rows: tuple[list[float], float], depth: list[float] | None = None) -> Detections:
    if not rows:
        return Detections.empty()
    return Detections(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), depth=depth)


def walker(k: int, x0: float = 100.0, speed: float = 50.0) -> list[float]:
    """A person walking right at `speed` px/s, frame k (0-based) at FPS."""
    return box(x0 + speed * k / FPS)


def make(**kw: object) -> Tracker:
    return Tracker(TrackerConfig(**kw), image_size=(W, H), frame_rate=FPS)


def test_birth_match_and_ids_owned_by_the_instance() -> None:
    trk = make()
    for k in range(5):
        out = trk.update(dets((walker(k), 0.9)))
        # Birth at frame 1 (confirmed at once: the tracker's first frame), then matches.
        assert out.ids.tolist() == [1]
        assert out.states.tolist() == [State.OBSERVED]
        assert out.sources.tolist() == [Source.DETECTED]
        assert out.phone_ids.tolist() == [""]
        assert out.boxes.shape == (1, 4) and out.layouts.shape == (1, 5)
    # A second tracker starts its own ids at 1 (no class-global counter).
    assert make().update(dets((walker(0), 0.9))).ids.tolist() == [1]
    tracks = trk.finalize()
    assert len(tracks) == 1 and tracks[0].frames.tolist() == [1, 2, 3, 4, 5]


def test_tentative_birth_is_confirmed_by_a_second_hit_and_kept_from_its_first_frame() -> None:
    trk = make(min_hits=2)  # confirmed at the second observation
    trk.update(dets((walker(0), 0.9)))
    out = trk.update(dets((walker(1), 0.9), (box(500), 0.9)))
    assert out.ids.tolist() == [1]  # birth of a tentative track: not output yet
    out = trk.update(dets((walker(2), 0.9), (box(500), 0.9)))
    assert sorted(out.ids.tolist()) == [1, 2]  # second hit: confirmed
    tracks = {t.id: t for t in trk.finalize()}
    assert tracks[2].frames.tolist() == [2, 3]  # offline history includes the birth frame


def test_one_frame_false_positive_never_becomes_a_track() -> None:
    trk = make()
    trk.update(dets((walker(0), 0.9)))
    trk.update(dets((walker(1), 0.9), (box(500), 0.95)))  # clutter for one frame
    for k in range(2, 5):
        out = trk.update(dets((walker(k), 0.9)))
        assert out.ids.tolist() == [1]
    assert [t.id for t in trk.finalize()] == [1]


def test_low_score_detection_rescues_a_track_but_starts_none() -> None:
    trk = make()
    for k in range(3):
        trk.update(dets((walker(k), 0.9)))
    # Low-score rescue: partly occluded, score 0.3 (between low 0.1 and high 0.6), matched.
    out = trk.update(dets((walker(3), 0.3), (box(500), 0.3)))
    assert out.ids.tolist() == [1] and out.states.tolist() == [State.OBSERVED]
    # The lone low-score box at x=500 started no track, nor does it later.
    out = trk.update(dets((walker(4), 0.9), (box(500), 0.3)))
    assert out.ids.tolist() == [1]
    # Below low_thresh a detection is ignored: the track goes unmatched (occluded).
    out = trk.update(dets((walker(5), 0.05)))
    assert out.states.tolist() == [State.OCCLUDED]


def test_occlusion_and_recovery_with_the_same_id_then_gap_filled() -> None:
    trk = make(track_buffer_s=1.0)
    states = []
    for k in range(20):
        hidden = 8 <= k < 13  # occluded for 0.5 s (< the 1 s buffer)
        out = trk.update(dets() if hidden else dets((walker(k), 0.9)))
        assert out.ids.tolist() == [1]  # recovery keeps the id
        states.append(int(out.states[0]))
        if hidden:
            assert out.sources.tolist() == [Source.KALMAN]
            # The Kalman prediction keeps walking at ~50 px/s.
            assert abs(out.layouts[0, 0] - walker(k)[0] - 20.0) < 5.0
    assert states[8:13] == [State.OCCLUDED] * 5 and states[13] == State.OBSERVED
    (track,) = trk.finalize(LinearInfiller(max_gap_s=1.0))
    assert track.frames.tolist() == list(range(1, 21))
    assert (track.sources[8:13] == Source.PREDICTED).all()
    assert (track.states[8:13] == State.OCCLUDED).all()
    # The straight line between observations is the walker's true path.
    truth = bx.xyxy_to_cxcywh(np.array([walker(k) for k in range(8, 13)]))
    np.testing.assert_allclose(track.layouts[8:13, :4], truth, atol=3.0)
    # Without an infiller the hidden frames keep their Kalman boxes.
    (plain,) = trk.finalize()
    assert (plain.sources[8:13] == Source.KALMAN).all()


def test_death_after_the_buffer_gives_a_new_id() -> None:
    trk = make(track_buffer_s=1.0, min_hits=2)
    for k in range(5):
        trk.update(dets((walker(k), 0.9)))
    for _ in range(11):  # 1.1 s without a detection: past the buffer, removed
        out = trk.update(dets())
    assert len(out) == 0 and trk.num_active == 0
    out = trk.update(dets((walker(16), 0.9)))
    assert out.ids.tolist() == []  # a new, tentative track
    out = trk.update(dets((walker(17), 0.9)))
    assert out.ids.tolist() == [2]
    tracks = trk.finalize()
    # Trailing lost frames after the last observation are dropped.
    assert [t.frames.tolist() for t in tracks] == [[1, 2, 3, 4, 5], [17, 18]]
    kept = make(track_buffer_s=1.0, keep_trailing_lost=True)
    for k in range(5):
        kept.update(dets((walker(k), 0.9)))
    for _ in range(3):
        kept.update(dets())
    (t,) = kept.finalize()
    assert len(t) == 8 and (t.states[5:] == State.OCCLUDED).all()


def test_buffer_is_in_seconds_not_frames() -> None:
    for fps in (10.0, 30.0):
        for gap_s, survives in ((0.8, True), (1.3, False)):
            trk = Tracker(TrackerConfig(track_buffer_s=1.0), (W, H), fps)
            n_gap = round(gap_s * fps)
            for k in range(int(2 * fps) + n_gap):
                seen = not (fps <= k < fps + n_gap)
                out = trk.update(dets((box(200 + 10 * k / fps), 0.9)) if seen else dets())
            assert (out.ids.tolist() == [1]) == survives, (fps, gap_s)


def test_out_of_view_when_the_prediction_leaves_the_image() -> None:
    trk = make(track_buffer_s=3.0)
    for k in range(15):  # 100 px/s towards the right edge, seen until x = 590
        trk.update(dets((box(450 + 10 * k, w=40), 0.9)))
    seen = []
    for _ in range(8):
        out = trk.update(dets())  # undetected: inside the image occluded, outside out_of_view
        seen.append((float(out.layouts[0, 0]), int(out.states[0])))
    for cx, st in seen:
        inside = (min(cx + 20, W) - max(cx - 20, 0)) / 40.0
        assert st == (State.OUT_OF_VIEW if inside < 0.5 else State.OCCLUDED)
    assert seen[-1][1] == State.OUT_OF_VIEW and seen[0][1] == State.OCCLUDED


def test_irregular_frame_times_use_dt() -> None:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.05, 0.3, 30))
    trk = make()
    speed = 60.0  # px/s
    for k, tk in enumerate(t):
        hidden = 20 <= k < 25
        b = box(100 + speed * tk)
        out = trk.update(dets() if hidden else dets((b, 0.9)), t=float(tk))
        assert out.ids.tolist() == [1]
        assert out.t == pytest.approx(tk)
        if hidden:  # the prediction follows the true path at its real time
            assert abs(out.layouts[0, 0] - (100 + speed * tk)) < 6.0
    with pytest.raises(ValueError, match="backwards"):
        trk.update(dets(), t=float(t[-1]) - 1.0)
    with pytest.raises(ValueError, match="finite"):
        trk.update(dets(), t=float("nan"))


def test_default_t_is_frame_index_over_frame_rate() -> None:
    trk = make()
    outs = [trk.update(dets((walker(k), 0.9))) for k in range(3)]
    assert [o.t for o in outs] == pytest.approx([0.0, 0.1, 0.2])
    assert [o.frame for o in outs] == [1, 2, 3]


def test_bad_and_degenerate_detections() -> None:
    trk = make(min_box_area=10.0)
    out = trk.update(Detections.empty())  # empty frame
    assert len(out) == 0
    # A zero-area box and a tiny box start nothing (dropped before association).
    out = trk.update(dets(([50, 50, 50, 150], 0.9), ([10, 10, 12, 12], 0.9)))
    out = trk.update(dets(([50, 50, 50, 150], 0.9), ([10, 10, 12, 12], 0.9)))
    assert len(out) == 0 and trk.num_active == 0
    with pytest.raises(TypeError, match="Detections"):
        trk.update(np.zeros((1, 4)))  # type: ignore[arg-type]
    # NaN and negative sizes never reach the tracker: Detections rejects them.
    with pytest.raises(ValueError, match="not finite"):
        Detections(np.array([[0, 0, np.nan, 1]]), np.array([0.9]))
    with pytest.raises(ValueError, match="negative size"):
        Detections(np.array([[10, 0, 5, 1]]), np.array([0.9]))
    assert trk.finalize() == []


def test_config_bounds_and_tracker_arguments() -> None:
    with pytest.raises(ValueError, match="high_thresh"):
        TrackerConfig(high_thresh=1.5)
    with pytest.raises(ValueError, match="track_buffer_s"):
        TrackerConfig(track_buffer_s=-1.0)
    with pytest.raises(ValueError, match="low_thresh"):
        TrackerConfig(low_thresh=0.7, high_thresh=0.6)
    with pytest.raises(ValueError, match="observed_box"):
        TrackerConfig(observed_box="mean")
    with pytest.raises(ValueError, match="min_hits"):
        TrackerConfig(min_hits=2.5)
    with pytest.raises(TypeError):
        TrackerConfig(0.5)  # type: ignore[misc]  # keyword-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        TrackerConfig().high_thresh = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError, match="frame_rate"):
        Tracker(frame_rate=0.0)
    with pytest.raises(ValueError, match="image_size"):
        Tracker(image_size=(0, 10))


def test_depth_is_smoothed_per_track() -> None:
    trk = make(depth_smoothing=0.5)
    trk.update(dets((walker(0), 0.9), depth=[4.0]))
    out = trk.update(dets((walker(1), 0.9), depth=[6.0]))
    assert out.layouts[0, 4] == pytest.approx(5.0)  # 0.5 * 4 + 0.5 * 6
    out = trk.update(dets((walker(2), 0.9), depth=[np.nan]))  # unknown depth keeps the old one
    assert out.layouts[0, 4] == pytest.approx(5.0)
    snap = trk.snapshot()
    assert snap.depth_rate[0] == pytest.approx(10.0)  # (5 - 4) m over 0.1 s, first rate
    assert snap.velocities.shape == (1, 4) and snap.foot_points[0, 1] == pytest.approx(290.0)


def test_crossing_people_keep_their_ids() -> None:
    trk = make()
    for k in range(30):
        a = box(100 + 15 * k, cy=200)
        b = box(535 - 15 * k, cy=260)
        out = trk.update(dets((a, 0.9), (b, 0.85)))
    by_x = out.ids[np.argsort(out.layouts[:, 0])]
    assert by_x.tolist() == [2, 1]  # they crossed; each id stayed with its person


def test_fast_assignment_equals_the_shared_solver() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        n, m = rng.integers(0, 7, 2)
        cost = rng.uniform(0, 1.2, (n, m))
        cost[rng.random((n, m)) < 0.5] = np.inf  # forbidden pairs
        r, c = _assign(cost, 0.8)
        ref, _, _ = linear_assignment(cost, 0.8)
        assert len(r) == len(ref)
        assert len(set(r.tolist())) == len(r) and len(set(c.tolist())) == len(c)
        assert (cost[r, c] <= 0.8).all()
        assert cost[r, c].sum() == pytest.approx(cost[ref[:, 0], ref[:, 1]].sum())


@pytest.mark.parametrize("fuse_score", [True, False])
def test_small_frame_path_gives_bit_identical_tracks(monkeypatch, fuse_score: bool) -> None:
    """A seeded crowd (births, misses, crossings, tentative tracks; mostly high scores, so
    that stage 1 is often the whole association) tracked with `_match_small` allowed at any
    size and never: every output array equal to the bit."""
    rng = np.random.default_rng(11)
    people = rng.uniform([50, 150], [590, 330], (6, 2))
    vel = rng.normal(0, 6, (6, 2))
    frames = []
    for k in range(120):
        people += vel
        vel[(people[:, 0] < 30) | (people[:, 0] > 610), 0] *= -1
        rows, scores = [], []
        for cx, cy in people:
            if rng.random() < 0.85:
                rows.append(box(cx + rng.normal(0, 2), cy + rng.normal(0, 2)))
                low = k % 7 == 0 and rng.random() < 0.5  # some frames with low scores
                scores.append(0.3 if low else float(rng.choice([0.95, 0.7])))
        if rng.random() < 0.2:  # clutter
            rows.append(box(rng.uniform(40, 600), rng.uniform(100, 380)))
            scores.append(0.85)
        frames.append(dets(*zip(rows, scores)) if rows else Detections.empty())
    import trackfuse.tracker as tracker_module

    calls = {"n": 0, "hit": 0}
    match_small = tracker_module._match_small

    def counted(*args):  # noqa: ANN002, ANN202
        out = match_small(*args)
        calls["n"] += 1
        calls["hit"] += out is not None
        return out

    monkeypatch.setattr(tracker_module, "_match_small", counted)
    outs = {}
    for name, pairs in (("python", 10**9), ("numpy", 0)):
        monkeypatch.setattr(tracker_module, "_SMALL_PAIRS", pairs)
        trk = make(fuse_score=fuse_score)
        outs[name] = [trk.update(d) for d in frames] + [trk.finalize()]
    assert calls["hit"] > 30 and calls["n"] > calls["hit"]  # both ways taken
    for a, b in zip(outs["python"][:-1], outs["numpy"][:-1]):
        for name in ("ids", "layouts", "states", "sources", "scores"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
    assert len(outs["python"][-1]) == len(outs["numpy"][-1]) > 3
    for a, b in zip(outs["python"][-1], outs["numpy"][-1]):
        assert a.id == b.id
        assert np.array_equal(a.layouts, b.layouts, equal_nan=True)
        assert np.array_equal(a.frames, b.frames)


def test_hot_path_box_conversions_equal_trackfuse_boxes() -> None:
    rng = np.random.default_rng(7)
    c = np.column_stack([rng.uniform(0, 1000, (20, 2)), rng.uniform(0, 300, (20, 2))])
    np.testing.assert_allclose(c @ _CXCYWH_TO_XYXY, bx.cxcywh_to_xyxy(c), atol=1e-9)
    xy = bx.cxcywh_to_xyxy(c)
    np.testing.assert_allclose(xy @ _XYXY_TO_CXCYWH, bx.xyxy_to_cxcywh(xy), atol=1e-9)


def test_hot_path_iou_equals_boxes_iou_matrix() -> None:
    rng = np.random.default_rng(6)
    a = bx.cxcywh_to_xyxy(
        np.column_stack([rng.uniform(0, 100, (8, 2)), rng.uniform(1, 40, (8, 2))])
    )
    b = bx.cxcywh_to_xyxy(
        np.column_stack([rng.uniform(0, 100, (5, 2)), rng.uniform(1, 40, (5, 2))])
    )
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])  # noqa: E731
    np.testing.assert_allclose(_iou(a, area(a), b, area(b)), bx.iou_matrix(a, b), atol=1e-12)


# -- the identity hook, with a tiny rule-based matcher ----------------------------------------


class RangeRule:
    """A phone belongs to the track whose depth is within 0.5 m of the phone's FTM range;
    a young track is the old track that had the phone now closest to it in range."""

    def __init__(self) -> None:
        self.frames_seen = 0
        self.last_phones: PhoneFrame | None = None

    def on_frame(self, snapshot: TrackSnapshot, phones: PhoneFrame | None) -> dict[int, str]:
        self.frames_seen += 1
        self.last_phones = phones
        out: dict[int, str] = {}
        if phones is None or len(phones) == 0:
            return out
        for tid, depth, st in zip(snapshot.ids, snapshot.layouts[:, 4], snapshot.states):
            if st != State.OBSERVED:
                continue
            d = np.abs(phones.ftm[:, 0] - depth)
            if d.min() < 0.5:
                out[int(tid)] = str(phones.ids[np.argmin(d)])
        return out

    def reidentify(self, new_tracks: TrackSnapshot, candidates: ReidCandidates) -> dict[int, int]:
        assert self.last_phones is not None
        out = {}
        for tid, depth in zip(new_tracks.ids, new_tracks.layouts[:, 4]):
            d = np.abs(self.last_phones.ftm[:, 0] - depth)
            phone = str(self.last_phones.ids[np.argmin(d)])
            hit = np.flatnonzero(candidates.phone_ids == phone)
            if d.min() < 0.5 and len(hit):
                out[int(tid)] = int(candidates.ids[hit[0]])
        return out


class Recording(Infiller):
    """A real filler that also keeps the batches it was given."""

    def __init__(self, inner: Infiller) -> None:
        self.inner = inner
        self.batches: list[InfillBatch] = []

    def fill(self, batch: InfillBatch) -> InfillResult:
        self.batches.append(batch)
        return self.inner.fill(batch)


def _phones(t: float, ranges: list[float]) -> PhoneFrame:
    p = len(ranges)
    ftm = np.column_stack([ranges, np.full(p, 0.3)])
    return PhoneFrame(t, [f"p{i}" for i in range(p)], np.zeros((p, 19)), ftm, np.full(p, -50.0))


def test_identity_hook_assigns_phones_and_reidentifies_after_removal() -> None:
    rule = RangeRule()
    assert isinstance(rule, IdentityHook)
    cfg = TrackerConfig(track_buffer_s=1.0, track_buffer_phone_s=1.0)  # (no longer with a phone)
    trk = Tracker(cfg, (W, H), FPS, identity_hook=rule)
    outs: list[FrameTracks] = []
    for k in range(60):
        hidden = 10 <= k < 40  # 3 s behind a wall: past the 1 s buffer, removed
        phones = _phones(k / FPS, [5.0, 12.0])  # p0 at 5 m (our walker), p1 far away
        d = dets() if hidden else dets((walker(k, speed=20.0), 0.9), depth=[5.0])
        outs.append(trk.update(d, phones))
    assert rule.frames_seen == 60
    assert outs[5].phone_ids.tolist() == ["p0"]
    # The new track (born at frame 41) was re-identified as track 1 through its phone.
    assert outs[-1].ids.tolist() == [1]
    assert outs[-1].phone_ids.tolist() == ["p0"]
    recorder = Recording(LinearInfiller(max_gap_s=5.0))
    (track,) = trk.finalize(recorder)
    assert len(recorder.batches) == 1  # one batched call for all gaps
    batch = recorder.batches[0]
    assert batch.phone is not None and batch.phone.shape[:2] == batch.mask.shape
    np.testing.assert_allclose(batch.phone[0, :, 19], 5.0)  # p0's FTM range, every frame
    assert track.id == 1 and track.phone_id == "p0"
    assert track.frames.tolist() == list(range(1, 61))
    # The 3 s gap (Kalman frames while lost, nothing once removed) is filled as predicted.
    assert (track.sources[10:40] == Source.PREDICTED).all()
    assert (track.states[10:40] != State.OBSERVED).all()
    truth = bx.xyxy_to_cxcywh(np.array([walker(k, speed=20.0) for k in range(10, 40)]))
    np.testing.assert_allclose(track.layouts[10:40, 0], truth[:, 0], atol=2.0)
    # Without a filler the frames after the removal have no box and are left out.
    (plain,) = trk.finalize()
    assert plain.id == 1 and 20 < len(plain) < 60


def test_hook_mapping_errors_are_loud() -> None:
    class Bad(RangeRule):
        def reidentify(self, new_tracks: TrackSnapshot, candidates: ReidCandidates) -> dict:
            return {int(new_tracks.ids[0]): 999}

    trk = Tracker(TrackerConfig(track_buffer_s=0.2), (W, H), FPS, identity_hook=Bad())
    with pytest.raises(ValueError, match="not a candidate"):
        for k in range(20):
            hidden = 3 <= k < 8
            trk.update(dets() if hidden else dets((walker(k), 0.9)), _phones(k / FPS, [5.0]))


def test_filled_frames_get_their_state_from_the_filled_box() -> None:
    # keep_trailing_lost keeps the Kalman frames after the person walks out on the right;
    # linear extrapolation then fills them, and those beyond the edge are out_of_view.
    trk = make(track_buffer_s=3.0, keep_trailing_lost=True)
    for k in range(15):
        trk.update(dets((box(450 + 10 * k, w=40), 0.9)))  # 100 px/s, last seen at x = 590
    for _ in range(10):
        trk.update(dets())
    (track,) = trk.finalize(LinearInfiller(extrapolate=True, max_extrapolate_s=2.0))
    tail = slice(15, 25)
    assert (track.sources[tail] == Source.PREDICTED).all()
    cx = track.layouts[tail, 0]
    np.testing.assert_allclose(cx, 590 + 10 * np.arange(1, 11), atol=0.5)  # filtered boxes
    inside = (np.minimum(cx + 20, W) - np.maximum(cx - 20, 0)).clip(0) / 40.0
    expected = np.where(inside < 0.5, State.OUT_OF_VIEW, State.OCCLUDED)
    np.testing.assert_array_equal(track.states[tail], expected)
    assert (expected == State.OUT_OF_VIEW).any() and (expected == State.OCCLUDED).any()

"""Hand-built cases for the metrics: each frame's event is commented."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackfuse.metrics import (
    MatchTable,
    clear_identity,
    hota,
    iou_d,
    iou_d_per_frame,
    mse_t,
    occlusion_recovery,
    phone_identity,
    prepare_sequence,
    undetected_mask,
)
from trackfuse.metrics.evaluate import combine, evaluate_sequence

BOX = np.array([100.0, 100.0, 50.0, 100.0])  # tlwh


def _seq(gt_rows, tr_rows, n, **kw):
    g = np.asarray(gt_rows, dtype=float).reshape(-1, 6)
    t = np.asarray(tr_rows, dtype=float).reshape(-1, 6)
    return prepare_sequence(
        g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6], num_frames=n, **kw
    )


def _row(f, i, box=BOX, dx=0.0):
    return [f, i, box[0] + dx, box[1], box[2], box[3]]


# ---------------------------------------------------------------- HOTA
def test_hota_perfect_tracking_is_one():
    rows = [_row(f, 1) for f in range(1, 6)] + [_row(f, 2, dx=300) for f in range(1, 6)]
    h = hota(_seq(rows, rows, 5)).summary()
    assert h["HOTA"] == pytest.approx(1.0)
    assert h["DetA"] == pytest.approx(1.0) and h["AssA"] == pytest.approx(1.0)
    assert h["LocA"] == pytest.approx(1.0)


def test_hota_id_switch_halves_association():
    gt = [_row(f, 1) for f in range(1, 5)]
    tr = [_row(1, 7), _row(2, 7), _row(3, 8), _row(4, 8)]  # switch 7 -> 8 at frame 3
    h = hota(_seq(gt, tr, 4))
    # every frame is a TP; each of the two pairs has TPA=2, FNA=2, FPA=0 -> 0.5
    np.testing.assert_allclose(h.det_a, 1.0)
    np.testing.assert_allclose(h.ass_a, 0.5)
    assert h.summary()["HOTA"] == pytest.approx(math.sqrt(0.5))


def test_hota_localisation_threshold():
    # IoU of a 50x100 box shifted by 10 px: 40*100 / (2*5000 - 4000) = 2/3
    gt = [_row(1, 1)]
    tr = [_row(1, 1, dx=10)]
    h = hota(_seq(gt, tr, 1))
    iou = 4000 / 6000
    from trackfuse.metrics import ALPHAS

    np.testing.assert_array_equal(h.tp, (ALPHAS <= iou + 1e-12).astype(float))
    assert h.summary()["DetA"] == pytest.approx(np.mean(ALPHAS <= iou))


def test_hota_empty_tracker():
    h = hota(_seq([_row(1, 1)], np.zeros((0, 6)), 1))
    assert h.summary()["HOTA"] == 0.0
    np.testing.assert_array_equal(h.fn, 1.0)


# ---------------------------------------------------------------- preprocessing
def test_preprocess_removes_tracks_on_distractors_and_ignored_gt():
    g = np.array(
        [
            [1, 1, *BOX, 1, 1, 1.0],  # pedestrian: evaluated
            [1, 2, 400, 100, 50, 100, 0, 7, 1.0],  # static person (distractor), consider 0
            [1, 3, 700, 100, 50, 100, 0, 1, 1.0],  # zero-marked pedestrian
            [1, 4, 900, 100, 50, 100, 1, 3, 1.0],  # car: not evaluated, not a distractor
        ]
    )
    t = np.array(
        [
            [1, 10, *BOX],  # on the pedestrian
            [1, 11, 402, 100, 50, 100],  # on the static person: removed
            [1, 12, 700, 100, 50, 100],  # on the zero-marked pedestrian: kept (as TrackEval)
            [1, 13, 900, 100, 50, 100],  # on the car: kept, a false positive
        ]
    )
    seq = prepare_sequence(
        g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6],
        num_frames=1, gt_consider=g[:, 6], gt_classes=g[:, 7],
    )  # fmt: skip
    assert seq.benchmark == "MOT16+"
    assert seq.gt_ids[0].tolist() == [1]
    assert seq.tr_ids[0].tolist() == [10, 12, 13]
    assert seq.removed_tracker_boxes == 1
    # MOT15 (no classes): only the consider flag
    seq15 = prepare_sequence(
        g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6],
        num_frames=1, gt_consider=g[:, 6], gt_classes=np.full(4, -1),
    )  # fmt: skip
    assert seq15.benchmark == "MOT15"
    assert seq15.gt_ids[0].tolist() == [1, 4]
    assert seq15.tr_ids[0].tolist() == [10, 11, 12, 13]


def test_preprocess_mot20_non_mot_vehicle_is_distractor():
    g = np.array([[1, 1, *BOX, 0, 6]])
    t = np.array([[1, 5, *BOX]])
    kw = dict(num_frames=1, gt_consider=g[:, 6], gt_classes=g[:, 7])
    s20 = prepare_sequence(
        g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6], name="MOT20-01", **kw
    )
    s17 = prepare_sequence(
        g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6], name="MOT17-02", **kw
    )
    assert s20.benchmark == "MOT20" and s20.tr_ids[0].size == 0
    assert s17.tr_ids[0].tolist() == [5]


@pytest.mark.parametrize(
    ("tr_rows", "message"),
    [
        ([[1, 1, *BOX], [1, 1, *BOX]], "id 1 appears more than once in frame 1"),
        ([[3, 1, *BOX]], "frame 3 outside 1..2"),
        ([[1, 1, np.nan, 0, 1, 1]], "non-finite box"),
    ],
)
def test_preprocess_rejects_bad_tracker_rows(tr_rows, message):
    t = np.array(tr_rows, dtype=float)
    with pytest.raises(ValueError, match=message) as err:
        prepare_sequence(
            [1], [1], [BOX], t[:, 0], t[:, 1], t[:, 2:6], num_frames=2, tr_source="run/tracks.txt"
        )
    assert "run/tracks.txt" in str(err.value)


def test_preprocess_rejects_unknown_class_when_mot17_forced():
    with pytest.raises(ValueError, match="class 42"):
        prepare_sequence(
            [1], [1], [BOX], [1], [1], [BOX], num_frames=1, gt_classes=[42], benchmark="MOT16+"
        )


# ---------------------------------------------------------------- CLEAR / identity
def test_clear_counts_hand_built():
    gt = [_row(f, 1) for f in range(1, 6)]
    tr = [
        _row(1, 7),  # match
        _row(2, 7),  # match
        # frame 3: miss (no box)
        _row(4, 8),  # switch 7 -> 8 (a match that counts as IDSW)
        _row(5, 8),  # match
        _row(5, 9, dx=400),  # false positive
    ]
    c, m = clear_identity(_seq(gt, tr, 5))
    assert (c.matches, c.fn, c.fp, c.switches, c.gt) == (4, 1, 1, 1, 5)
    assert c.ratios()["MOTA"] == pytest.approx(1 - 3 / 5)
    assert c.ratios()["MOTP"] == pytest.approx(1.0)
    # IDF1: gt 1 best with track 7 or 8 (2 frames each): IDTP 2, IDFN 3, IDFP 2 + 1
    assert c.idtp == 2 and c.idfn == 3 and c.idfp == 3
    assert m.frames.tolist() == [1, 2, 4, 5]
    assert m.track_ids.tolist() == [7, 7, 8, 8]


def test_combine_sums_counts():
    a = evaluate_sequence([1], [1], [BOX], [1], [1], [BOX], num_frames=1, frame_rate=10)
    b = evaluate_sequence([1, 1], [1, 2], [BOX, BOX + [300, 0, 0, 0]], [1], [3], [BOX],
                          num_frames=1, frame_rate=10)  # fmt: skip
    m = combine([a, b]).metrics()
    assert (m["FN"], m["FP"], m["GT_Dets"], m["CLR_TP"]) == (1, 0, 3, 2)
    assert m["MOTA"] == pytest.approx(1 - 1 / 3)
    assert isinstance(m["IDSW"], int)


# ---------------------------------------------------------------- occlusion
def test_occlusion_short_and_long_gaps():
    fr = 10.0  # 10 frames per second: 1 s = 10 frames
    gt = [_row(f, 1) for f in range(1, 31)]
    # detections everywhere except frames 5-7 (0.3 s, short) and 11-25 (1.5 s, long)
    undetected = set(range(5, 8)) | set(range(11, 26))
    det = np.array([[f, *BOX] for f in range(1, 31) if f not in undetected])
    # the track covers the short gap entirely, and 5 frames of the long one (IoU 2/3 there)
    tr = [_row(f, 1) for f in range(1, 31) if f not in undetected or f < 8]
    tr += [_row(f, 1, dx=10) for f in range(11, 16)]
    seq = _seq(gt, tr, 30, frame_rate=fr)
    und = undetected_mask(seq, det[:, 0], det[:, 1:5])
    assert sum(int(u.sum()) for u in und) == 18
    s = occlusion_recovery(seq, und).summary()
    assert s["occluded_boxes_short"] == 3 and s["occluded_boxes_long"] == 15
    assert s["occluded_gaps_short"] == 1 and s["occluded_gaps_long"] == 1
    assert s["occluded_recall_short"] == pytest.approx(1.0)
    assert s["occluded_recall_long"] == pytest.approx(5 / 15)
    assert s["occluded_iou_long"] == pytest.approx(5 * (2 / 3) / 15)
    assert s["occluded_recall"] == pytest.approx(8 / 18)
    # raising the recovery threshold above 2/3 loses the shifted boxes
    s2 = occlusion_recovery(seq, und, iou_threshold=0.7).summary()
    assert s2["occluded_recall_long"] == 0.0


def test_occlusion_no_gaps_is_nan():
    gt = [_row(f, 1) for f in range(1, 4)]
    det = np.array([[f, *BOX] for f in range(1, 4)])
    seq = _seq(gt, gt, 3)
    s = occlusion_recovery(seq, undetected_mask(seq, det[:, 0], det[:, 1:5])).summary()
    assert math.isnan(s["occluded_recall"]) and s["occluded_boxes"] == 0


# ---------------------------------------------------------------- trajectory
def test_mse_t_and_mask():
    true = np.zeros((2, 4, 5))
    pred = np.zeros((2, 4, 5))
    pred[0, 1] = [3, 4, 0, 0, 0]  # squared error 25
    pred[1, 2] = [0, 0, 0, 0, 2]  # squared error 4 (m^2)
    mask = np.zeros((2, 4), bool)
    mask[0, 1] = mask[1, 2] = mask[1, 3] = True
    assert mse_t(pred, true, mask) == pytest.approx((25 + 4 + 0) / 3)
    assert mse_t(pred, true) == pytest.approx(29 / 8)
    assert mse_t(pred, true, mask, dims=slice(0, 4)) == pytest.approx(25 / 3)
    assert mse_t(pred, true, mask, scale=[10, 10, 1, 1, 1]) == pytest.approx((0.25 + 4) / 3)
    assert math.isnan(mse_t(pred, true, np.zeros((2, 4), bool)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 5\)"):
        mse_t(pred[..., :4], true[..., :4])


def test_iou_d_unclamped_and_clamped():
    true = np.array([[50.0, 50.0, 20.0, 40.0, 10.0]])
    same = true.copy()
    far_depth = true.copy()
    far_depth[0, 4] = 5.0  # depth factor 1 - 5/10 = 0.5
    assert iou_d(same, true) == pytest.approx(1.0)
    assert iou_d(far_depth, true) == pytest.approx(0.5)
    away = true.copy()
    away[0, 0] += 1000  # IoU 0
    assert iou_d(away, true) == 0.0
    assert iou_d(away, true, clamped=True) == pytest.approx(0.1 * 1.0)
    very_far = true.copy()
    very_far[0, 4] = 0.5  # depth factor 0.05 -> clamped to 0.1
    assert iou_d_per_frame(very_far, true, clamped=True)[0] == pytest.approx(0.1)
    no_true_depth = true.copy()
    no_true_depth[0, 4] = np.nan
    assert iou_d(same, no_true_depth) == pytest.approx(1.0)  # plain IoU
    no_pred_depth = true.copy()
    no_pred_depth[0, 4] = np.nan
    assert iou_d(no_pred_depth, true) == 0.0


# ---------------------------------------------------------------- phone identity
def test_phone_identity_counts():
    # gt 1 owns phone "a", gt 2 owns "b"; track 10 follows gt 1 over frames 1-4, track 20 gt 2
    matches = MatchTable(
        frames=np.array([1, 2, 3, 4, 1, 2, 3, 4]),
        gt_ids=np.array([1, 1, 1, 1, 2, 2, 2, 2]),
        track_ids=np.array([10, 10, 10, 10, 20, 20, 20, 20]),
        iou=np.ones(8),
    )
    frames = np.array([1, 2, 3, 4, 1, 2, 3, 4, 4])
    tracks = np.array([10, 10, 10, 10, 20, 20, 20, 20, 30])
    phones = np.array(["", "", "a", "a", "a", "b", "b", "b", "b"], dtype=object)
    # track 10: no phone, then the right phone at frame 3 (0.2 s after its start at 10 Hz)
    # track 20: the wrong phone at frame 1, right from frame 2 (0.1 s)
    # track 30: a false-positive box carrying phone b: assigned, not correct
    c = phone_identity(
        frames, tracks, phones, matches, {"a": 1, "b": 2}, frame_rate=10.0,
        owner_gt_frames=matches.frames, owner_gt_ids=matches.gt_ids,
    )  # fmt: skip
    s = c.summary()
    assert s["phone_assigned_track_frames"] == 7
    assert s["phone_correct_track_frames"] == 5
    assert s["phone_IDP"] == pytest.approx(5 / 7)
    assert s["owner_phone_recall"] == pytest.approx(5 / 8)
    assert s["phone_time_to_correct_mean_s"] == pytest.approx(0.15)
    assert s["phone_tracks_with_owner"] == 2 and s["phone_never_correct_tracks"] == 0
    total = (c + c).summary()
    assert total["phone_IDP"] == pytest.approx(5 / 7)
    # every owner frame here is matched to a track: coverage of tracked owner frames is the same
    assert s["owner_phone_recall_tracked"] == pytest.approx(5 / 8)
    # owner gt 1 also at frames 5-6 where nothing tracks it: 5 / 10 of all, 5 / 8 of tracked
    c2 = phone_identity(
        frames, tracks, phones, matches, {"a": 1, "b": 2}, frame_rate=10.0,
        owner_gt_frames=np.r_[matches.frames, 5, 6], owner_gt_ids=np.r_[matches.gt_ids, 1, 1],
    ).summary()  # fmt: skip
    assert c2["owner_phone_recall"] == pytest.approx(5 / 10)
    assert c2["owner_phone_recall_tracked"] == pytest.approx(5 / 8)
    assert c2["phone_owner_frames_tracked"] == 8
    assert total["phone_assigned_track_frames"] == 14

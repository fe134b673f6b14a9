"""MOG2Detector on synthetic static-camera frames: people-shaped blobs walking over a textured
background with sensor noise, a cast shadow, and two people walking side by side."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.boxes import iou_matrix
from trackfuse.detectors import MOG2Config, MOG2Detector

W, H = 320, 240


def _background(rng: np.random.Generator) -> np.ndarray:
    """A textured (blocky, multi-coloured) background, so subtraction is not trivial."""
    coarse = rng.integers(60, 200, size=(H // 8, W // 8, 3)).astype(np.uint8)
    return np.kron(coarse, np.ones((8, 8, 1), dtype=np.uint8))


def _draw_person(img: np.ndarray, x1: int, y1: int, w: int, h: int, colour) -> None:
    """Head (top sixth) narrower than the body: a person-like silhouette in box x1,y1,w,h."""
    head_w = max(2, w // 2)
    hx = x1 + (w - head_w) // 2
    img[y1 : y1 + h // 6, hx : hx + head_w] = colour
    img[y1 + h // 6 : y1 + h, x1 : x1 + w] = colour


def _scene(n_frames: int, seed: int, shadow: bool = False):
    """Frames (n, H, W, 3) and per-frame gt boxes (list of (k, 4) xyxy)."""
    rng = np.random.default_rng(seed)
    bg = _background(rng)
    frames, gts = [], []
    people = [  # x0, y1, w, h, vx (px/frame), colour (BGR)
        (10, 60, 20, 60, 3, (20, 20, 230)),
        (280, 150, 22, 66, -3, (230, 40, 20)),
    ]
    for k in range(n_frames):
        img = bg.copy()
        boxes = []
        for x0, y1, w, h, vx, colour in people:
            x1 = x0 + vx * k
            if shadow:  # a darker copy of the background to the right of the feet
                sy1, sy2 = y1 + h - 10, y1 + h
                sx1, sx2 = np.clip([x1 + w, x1 + w + 30], 0, W)
                img[sy1:sy2, sx1:sx2] = (img[sy1:sy2, sx1:sx2] * 0.6).astype(np.uint8)
            _draw_person(img, x1, y1, w, h, colour)
            boxes.append([x1, y1, x1 + w, y1 + h])
        noise = rng.normal(0.0, 3.0, img.shape)
        frames.append(np.clip(img + noise, 0, 255).astype(np.uint8))
        b = np.asarray(boxes, dtype=np.float64)
        b[:, 0::2] = np.clip(b[:, 0::2], 0, W)
        gts.append(b[(b[:, 2] - b[:, 0]) > 5])
    return frames, gts


def _recall_precision(det: MOG2Detector, frames, gts, start: int):
    tp = n_gt = n_det = 0
    for k, (frame, gt) in enumerate(zip(frames, gts), start=1):
        out = det.detect(frame, k)
        if k <= start:
            continue
        iou = iou_matrix(gt, out.boxes)
        tp += int((iou.max(axis=1) >= 0.5).sum()) if iou.size else 0
        n_gt += len(gt)
        n_det += len(out)
    return tp / n_gt, (tp / n_det if n_det else 0.0)


def test_finds_walking_people_after_warmup():
    frames, gts = _scene(45, seed=0)
    det = MOG2Detector(warmup_frames=20)
    # Warm-up frames return nothing, whatever is in them.
    for k in range(1, 21):
        assert len(det.detect(frames[k - 1], k)) == 0
    recall, precision = _recall_precision(det, frames[20:], gts[20:], start=0)
    assert recall >= 0.95
    assert precision >= 0.95


def test_boxes_are_tight_person_boxes():
    frames, gts = _scene(30, seed=1)
    det = MOG2Detector(warmup_frames=20)
    for k, f in enumerate(frames[:-1], start=1):
        det.detect(f, k)
    out = det.detect(frames[-1], len(frames))
    assert (out.classes == 0).all()
    assert np.isnan(out.depth).all()
    assert ((out.scores > 0) & (out.scores <= 1)).all()
    iou = iou_matrix(gts[-1], out.boxes)
    assert (iou.max(axis=1) >= 0.75).all()


def test_shadow_is_removed():
    frames, gts = _scene(35, seed=2, shadow=True)
    # (No splitting here: it would cut the widened blob and hide the effect.)
    with_removal = MOG2Detector(warmup_frames=20, split_merged=False)
    r_on, _ = _recall_precision(with_removal, frames, gts, start=20)
    # Without shadow detection MOG2 marks the shadow as foreground: boxes widen (IoU drops).
    no_shadow = MOG2Detector(warmup_frames=20, detect_shadows=False, split_merged=False)
    r_off, _ = _recall_precision(no_shadow, frames, gts, start=20)
    assert r_on >= 0.9
    assert r_off < 0.5


def test_merged_pair_is_split():
    rng = np.random.default_rng(3)
    bg = _background(rng)
    det = MOG2Detector(warmup_frames=5)
    det_nosplit = MOG2Detector(warmup_frames=5, split_merged=False)
    for k in range(1, 11):
        img = bg.copy()
        x = 40 + 4 * k
        if k > 5:  # two people shoulder to shoulder (touching): one blob
            _draw_person(img, x, 80, 22, 64, (20, 20, 230))
            _draw_person(img, x + 22, 82, 22, 62, (230, 40, 20))
        frame = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        out, out_nosplit = det.detect(frame, k), det_nosplit.detect(frame, k)
    gt = np.array([[x, 80, x + 22, 144], [x + 22, 82, x + 44, 144]], dtype=np.float64)
    assert len(out_nosplit) == 1  # one merged blob, aspect ~1.5
    assert len(out) == 2
    assert (iou_matrix(gt, out.boxes).max(axis=1) >= 0.6).all()


def test_small_blobs_and_aspect_filters():
    rng = np.random.default_rng(4)
    bg = _background(rng)
    det = MOG2Detector(warmup_frames=3, min_area_px=300.0)
    for k in range(1, 8):
        img = bg.copy()
        img[100:106, 100 + k : 106 + k] = 255  # 6x6 speck: below min_area
        img[20:26, 150 : 150 + 80] = 0  # wide thin bar: aspect 6/80 < min_aspect
        out = det.detect(img, k)
    assert len(out) == 0


def test_bad_input():
    det = MOG2Detector(warmup_frames=1)
    assert len(det.detect(None, 1)) == 0
    assert len(det.detect(np.zeros((0, 0, 3), np.uint8), 1)) == 0
    gray = np.full((H, W), 100, np.uint8)
    assert len(det.detect(gray, 1)) == 0  # grayscale accepted (converted to BGR)
    with pytest.raises(ValueError, match="reset"):
        det.detect(np.zeros((H // 2, W // 2, 3), np.uint8), 2)
    with pytest.raises(TypeError, match="dtype"):
        det.detect(np.zeros((H, W, 3), np.int64), 3)
    with pytest.raises(ValueError, match="NaN"):
        det.detect(np.full((H, W, 3), np.nan, np.float32), 3)
    with pytest.raises(ValueError, match="shape"):
        det.detect(np.zeros((H, W, 2), np.uint8), 3)
    det.reset()
    assert len(det.detect(np.zeros((H // 2, W // 2, 3), np.uint8), 1)) == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"history": 0},
        {"process_scale": 0.0},
        {"min_aspect": 3.0, "max_aspect": 2.0},
        {"split_width_factor": 1.0},
        {"learning_rate": 2.0},
        {"warmup_frames": 0},
        {"var_threshold": 0.0},  # open lower bound
        {"min_area_px": float("nan")},
        {"history": True},  # a bool is not a number of frames
        {"open_kernel_px": 2.5},  # integer field
        {"box_aspect": 0.0},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(ValueError, match="MOG2Config"):
        MOG2Config(**kwargs)


def test_process_scale_maps_boxes_back():
    frames, gts = _scene(35, seed=5)
    det = MOG2Detector(warmup_frames=20, process_scale=0.5, min_area_px=100.0)
    recall, precision = _recall_precision(det, frames, gts, start=20)
    assert recall >= 0.8 and precision >= 0.8


def test_head_cut_at_the_neck_is_reattached():
    rng = np.random.default_rng(7)
    bg = _background(rng)
    det = MOG2Detector(warmup_frames=5)
    det_plain = MOG2Detector(warmup_frames=5, head_gap_fraction=0.0)
    for k in range(1, 11):
        img = bg.copy()
        x = 60 + 4 * k
        if k > 5:
            img[70:82, x + 6 : x + 16] = (20, 200, 20)  # head, 12 px
            img[94:150, x : x + 22] = (20, 20, 230)  # body, 12 px below the head (more
            # than the closing bridges)
        frame = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        out, plain = det.detect(frame, k), det_plain.detect(frame, k)
    assert len(out) == 1
    np.testing.assert_allclose(out.boxes[0, [1, 3]], [70, 150], atol=1)  # head to feet
    assert plain.boxes[:, 1].min() >= 94 - 1  # without it: the body only (the head is small)


def test_people_touching_below_the_shoulders_are_split_at_the_heads():
    rng = np.random.default_rng(8)
    bg = _background(rng)
    det = MOG2Detector(warmup_frames=5, box_aspect=None)
    for k in range(1, 11):
        img = bg.copy()
        x = 50 + 4 * k
        if k > 5:  # two bodies 16 px wide touching (blob 32 x 70: too narrow for the
            # width rule), heads 6 px wide, 10 px apart
            for dx, colour in ((0, (20, 20, 230)), (16, (230, 40, 20))):
                img[60:70, x + dx + 5 : x + dx + 11] = colour
                img[70:130, x + dx : x + dx + 16] = colour
        frame = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        out = det.detect(frame, k)
    gt = np.array([[x, 60, x + 16, 130], [x + 16, 60, x + 32, 130]], dtype=np.float64)
    assert len(out) == 2
    assert (iou_matrix(gt, out.boxes).max(axis=1) >= 0.7).all()


def test_ghost_of_a_person_who_stood_through_the_warmup_is_suppressed():
    rng = np.random.default_rng(9)
    bg = _background(rng)
    frames = []
    for k in range(1, 41):
        img = bg.copy()
        x = 40 if k <= 30 else 40 + 8 * (k - 30)  # stands for 30 frames, then walks off
        _draw_person(img, x, 70, 20, 60, (20, 20, 230))
        frames.append(np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8))
    start = np.array([[40.0, 70.0, 60.0, 130.0]])
    for suppress in (True, False):
        det = MOG2Detector(warmup_frames=20, suppress_ghosts=suppress)
        for k, f in enumerate(frames, start=1):
            out = det.detect(f, k)
        at_start = iou_matrix(start, out.boxes).max(initial=0.0)
        walker = np.array([[120.0, 70.0, 140.0, 130.0]])
        assert iou_matrix(walker, out.boxes).max(initial=0.0) >= 0.5  # the person is found
        if suppress:
            assert at_start < 0.3  # no ghost where the person stood
        else:
            assert at_start >= 0.5  # the ghost is there without suppression

"""HOGDetector on real video (Oxford Town Centre clip, shared data) and on bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from trackfuse.boxes import iou_matrix
from trackfuse.detectors import HOGConfig, HOGDetector

# People in frame 1 of oxford_towncentre_clip_302f.mp4 (1920x1080), labelled by eye for this
# test: (centre x, centre y, height) pixels.
OXFORD_FRAME1_PEOPLE = [
    (1662, 740, 250),  # woman in the red coat, lower right
    (920, 510, 240),  # man pushing a bicycle, centre
    (324, 400, 180),  # woman in black by the shop window, left
    (1680, 200, 160),  # man walking away, upper right
]


def _read(video: Path, index: int) -> np.ndarray:
    cap = cv2.VideoCapture(str(video))
    try:
        cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, frame = cap.read()
    finally:
        cap.release()
    assert ok, f"cannot read frame {index} of {video}"
    return frame


@pytest.fixture(scope="module")
def oxford(shared_data: Path) -> Path:
    path = shared_data / "videos" / "oxford_towncentre_clip_302f.mp4"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return path


def test_finds_the_labelled_people_in_oxford_town_centre(oxford):
    frame = _read(oxford, 0)
    out = HOGDetector().detect(frame, 1)  # searched at 960x540 (max_width default)
    assert len(out) >= 5
    b = out.boxes
    for cx, cy, h in OXFORD_FRAME1_PEOPLE:
        inside = (b[:, 0] <= cx) & (cx <= b[:, 2]) & (b[:, 1] <= cy) & (cy <= b[:, 3])
        heights = b[inside, 3] - b[inside, 1]
        assert ((heights > 0.6 * h) & (heights < 1.6 * h)).any(), (cx, cy, b.tolist())
    # Upright person boxes, inside the image, scores in (0, 1), best first.
    aspect = (b[:, 3] - b[:, 1]) / (b[:, 2] - b[:, 0])
    assert (aspect > 1.5).all()
    assert (b[:, 0] >= 0).all() and (b[:, 2] <= 1920).all() and (b[:, 3] <= 1080).all()
    assert ((out.scores > 0) & (out.scores < 1)).all()
    assert (np.diff(out.scores) <= 0).all()
    assert (out.classes == 0).all()
    # NMS leaves no heavily overlapping pair.
    iou = iou_matrix(b, b) - np.eye(len(b))
    assert iou.max() <= 0.4 + 1e-9


def test_later_frame_and_margin_threshold(oxford):
    frame = _read(oxford, 150)
    loose = HOGDetector().detect(frame, 151)
    strict = HOGDetector(min_margin=1.0).detect(frame, 151)
    assert len(loose) >= 4
    assert len(strict) < len(loose)
    assert (strict.scores >= 1.0 - np.exp(-1.0) - 1e-9).all()


def test_blank_and_bad_frames():
    det = HOGDetector()
    assert len(det.detect(np.full((240, 320, 3), 128, np.uint8), 1)) == 0
    assert len(det.detect(None, 1)) == 0
    assert len(det.detect(np.zeros((0, 5, 3), np.uint8), 1)) == 0
    assert len(det.detect(np.zeros((100, 50, 3), np.uint8), 1)) == 0  # smaller than a window
    assert len(det.detect(np.full((240, 320), 0.5, np.float64), 1)) == 0  # grey float, gray
    with pytest.raises(TypeError, match="dtype"):
        det.detect(np.zeros((240, 320, 3), np.complex64), 1)
    with pytest.raises(TypeError, match="numpy array"):
        det.detect([[0, 0]], 1)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"win_stride": (5, 8)},
        {"scale": 1.0},
        {"nms_iou": 1.5},
        {"process_scale": 0.0},
        {"max_width": 63},
        {"min_margin": float("nan")},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(ValueError, match="HOGConfig"):
        HOGConfig(**kwargs)

"""Frame checks shared by the image detectors, NMS, and the Detector protocol."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.detectors import Detector, HOGDetector, MOG2Detector, as_bgr_uint8, nms
from trackfuse.detectors.depth import HeightPriorDepth, WithDepth
from trackfuse.geometry import CameraModel


@pytest.mark.parametrize(
    ("frame", "expected"),
    [
        (None, None),
        (np.zeros((0, 0, 3), np.uint8), None),
        (np.zeros((5, 0), np.uint8), None),
        (np.full((2, 3), 7, np.uint8), np.full((2, 3, 3), 7, np.uint8)),  # gray -> BGR
        (np.full((2, 3, 1), 7, np.uint8), np.full((2, 3, 3), 7, np.uint8)),
        (np.full((2, 3, 4), 9, np.uint8), np.full((2, 3, 3), 9, np.uint8)),  # alpha dropped
        (np.full((2, 3, 3), 0.5, np.float32), np.full((2, 3, 3), 128, np.uint8)),  # [0, 1]
        (np.full((2, 3, 3), 3.0, np.float64), np.full((2, 3, 3), 255, np.uint8)),  # clipped
        (np.full((2, 3, 3), 65535, np.uint16), np.full((2, 3, 3), 255, np.uint8)),
        (np.ones((2, 3), bool), np.full((2, 3, 3), 255, np.uint8)),
    ],
)
def test_frame_conversion(frame, expected):
    out = as_bgr_uint8(frame)
    if expected is None:
        assert out is None
    else:
        assert out.dtype == np.uint8
        np.testing.assert_array_equal(out, expected)


@pytest.mark.parametrize(
    ("frame", "error", "match"),
    [
        (np.zeros((2, 3, 3), np.int32), TypeError, "dtype"),
        (np.zeros((2, 3, 3), object), TypeError, "dtype"),
        (np.full((2, 3, 3), np.nan), ValueError, "NaN"),
        (np.zeros((2, 3, 5), np.uint8), ValueError, "shape"),
        (np.zeros((2, 3, 3, 1), np.uint8), ValueError, "shape"),
        ("frame.png", TypeError, "numpy array"),
    ],
)
def test_frame_errors(frame, error, match):
    with pytest.raises(error, match=match):
        as_bgr_uint8(frame)


def test_input_frame_is_not_modified():
    frame = np.full((4, 4, 3), 10, np.uint8)
    assert as_bgr_uint8(frame) is frame  # already BGR uint8: no copy (and no change)
    gray = np.full((4, 4), 10, np.uint8)
    as_bgr_uint8(gray)[:] = 0
    assert (gray == 10).all()


def test_nms():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30], [0, 0, 10, 10]], float)
    scores = np.array([0.5, 0.9, -3.0, 0.1])  # negative scores are fine
    np.testing.assert_array_equal(nms(boxes, scores, 0.5), [1, 2])
    np.testing.assert_array_equal(nms(boxes, scores, 1.0), [1, 0, 3, 2])  # nothing suppressed
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).shape == (0,)
    with pytest.raises(ValueError, match="scores"):
        nms(boxes, scores[:2], 0.5)
    with pytest.raises(ValueError, match="iou_threshold"):
        nms(boxes, scores, 1.5)


def test_detectors_satisfy_the_protocol():
    cam = CameraModel(500.0, 500.0, 320.0, 240.0)
    for det in (HOGDetector(), MOG2Detector(), WithDepth(HOGDetector(), HeightPriorDepth(cam))):
        assert isinstance(det, Detector)

"""Streaming: a tracker/pipeline without whole-run history keeps bounded state."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.fill.classic import LinearInfiller
from trackfuse.pipeline import Pipeline
from trackfuse.tracker import Tracker, TrackerConfig
from trackfuse.types import Detections


def _run(keep: bool, n: int = 120) -> tuple[Pipeline, list]:
    tracker = Tracker(TrackerConfig(keep_history=keep), image_size=(640, 480), frame_rate=10.0)
    pipe = Pipeline(None, tracker, None, LinearInfiller(max_gap_s=2.0))
    results = []
    for k in range(1, n + 1):
        x = 50.0 + 2.0 * k
        boxes = np.array([[x, 100.0, x + 40.0, 200.0]]) if k % 7 else np.zeros((0, 4))
        results.append(pipe.step(Detections(boxes, np.full(len(boxes), 0.9)), None))
    results += pipe.flush()
    return pipe, results


def test_streaming_pipeline_gives_the_same_per_frame_results_without_history() -> None:
    kept, with_hist = _run(True)
    streamed, without = _run(False)
    assert len(with_hist) == len(without)
    for a, b in zip(with_hist, without):
        assert a.frame == b.frame
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_allclose(a.boxes, b.boxes)
    assert streamed.tracker._hist == [] and streamed._times == [] and not streamed._extended
    assert len(kept.tracker._hist) == 120
    with pytest.raises(RuntimeError, match="keep_history"):
        streamed.finish()
    assert len(kept.finish()) == 1

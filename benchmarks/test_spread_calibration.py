"""benchmarks.spread_calibration on a small simulated scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from trackfuse.sim import simulate_scene, write_scene

    scene = simulate_scene("campus", 4, 150, render=False)
    return write_scene(scene, tmp_path_factory.mktemp("scene") / "campus-4", video=False)


def test_spread_calibration_benchmark_scores_predicted_boxes(scene_dir: Path) -> None:
    """benchmarks.spread_calibration: |cx error| / spread of predicted boxes matched to the
    ground truth, finite and positive, split by the distance from a detection."""
    from benchmarks.spread_calibration import ratios

    r = ratios(scene_dir, "pdr", 5)
    both = np.asarray(r["near"] + r["far"])
    assert len(both) > 0 and np.isfinite(both).all() and (both >= 0).all()
    assert len(r["near"]) > 0  # PDR fills short gaps too

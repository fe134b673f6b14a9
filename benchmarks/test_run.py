"""The benchmark harness's pieces: the shared post-process, score mapping, the density
detections, and (when the peers' venv exists) one peer run in its subprocess."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# benchmarks/ is a top-level folder of the repository, not an installed package
_REPO = str(Path(__file__).resolve().parents[1])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)

from benchmarks import run as bench  # noqa: E402


def test_interpolate_tracks_fills_short_gaps_only():
    frames = np.array([1, 4, 30, 5, 6])
    ids = np.array([1, 1, 1, 2, 2])
    tlwh = np.array([[0, 0, 10, 10], [30, 0, 10, 10], [0, 0, 10, 10], [5, 5, 5, 5], [6, 6, 5, 5]])
    f, i, b = bench.interpolate_tracks(frames, ids, tlwh.astype(float), max_gap=20)
    one = np.argsort(f[i == 1])
    assert f[i == 1][one].tolist() == [1, 2, 3, 4, 30]  # 2-frame gap filled, 25-frame gap not
    np.testing.assert_allclose(b[i == 1][one][1:3, 0], [10.0, 20.0])  # linear in left
    assert sorted(f[i == 2].tolist()) == [5, 6]  # no gap


def test_map_scores():
    s = np.array([-1.0, 50.0, 140.0])
    np.testing.assert_allclose(bench.map_scores(s, "div100"), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(bench.map_scores(s, "minmax"), [0.0, 51 / 141, 1.0])
    np.testing.assert_allclose(bench.map_scores(s, "clip"), [0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="score map"):
        bench.map_scores(s, "bogus")


def test_density_detections_reach_the_target(shared_data):
    for target in (5, 20, 45):
        f, tlwh, scores = bench.density_detections(target, 100, seed=0)
        per_frame = len(f) / 100
        assert target <= per_frame < target + 8
        assert tlwh.shape == (len(f), 4) and (tlwh[:, 2:] > 0).all()
    f1, b1, _ = bench.density_detections(10, 100, seed=3)
    f2, b2, _ = bench.density_detections(10, 100, seed=3)
    np.testing.assert_array_equal(b1, b2)  # seeded


@pytest.mark.skipif(not bench.PEERS_PYTHON.is_file(), reason="peers' venv not set up")
def test_peer_worker_tracks_a_walking_box():
    n = 20
    frames = np.arange(1, n + 1)
    tlwh = np.stack([100 + 3 * frames, np.full(n, 100), np.full(n, 40), np.full(n, 90)], 1)
    (f, i, b), ms = bench.run_peer(
        "bytetrack", frames, tlwh.astype(float), np.full(n, 0.9), n, 30.0, bench.PEERS_PYTHON
    )
    assert len(ms) == n and (ms >= 0).all()
    assert len(np.unique(i)) == 1 and len(f) >= n - 2  # one id, confirmed after a frame or two
    np.testing.assert_allclose(b, tlwh[f - 1], atol=1.0)


def test_markdown_reports_failures_and_ratios():
    res = {
        "environment": {"machine": "x", "date": "d"},
        "peers_skipped": None,
        "public_scores": "div100",
        "trackers": ["trackfuse", "bytetrack"],
        "accuracy": {
            "MOT15-FRCNN": {
                "trackfuse": {"combined": None, "errors": {"KITTI-13": "boom"}},
                "bytetrack": {
                    "combined": dict(
                        HOTA=0.366, DetA=0.379, AssA=0.357, MOTA=0.32, IDF1=0.472, IDSW=537
                    ),
                },  # fmt: skip
            }
        },
        "speed": [
            {
                "boxes_per_frame": 5.8,
                "trackfuse_median_ms": 0.1,
                "bytetrack_median_ms": 0.2,
                "trackfuse_over_bytetrack": 0.5,
            },
            {"boxes_per_frame": 45.0, "trackfuse_median_ms": None, "bytetrack_median_ms": 1.0},
        ],  # fmt: skip
    }
    md = bench.to_markdown(res)
    assert "failed on KITTI-13" in md
    assert "| MOT15-FRCNN | bytetrack | 36.6 | 37.9 | 35.7 | 32.0 | 47.2 | 537 |" in md
    assert "| 5.8 | 0.100 | 0.200 | 0.50 |" in md
    assert "| 45.0 | failed | 1.000 | - |" in md


@pytest.mark.slow
def test_bench_quick_end_to_end(shared_data, tmp_path):
    rc = bench.main(["--out", str(tmp_path), "--quick", "--no-peers", "--repeats", "1"])
    assert rc == 0
    import json

    res = json.loads((tmp_path / "bench.json").read_text())
    assert set(res["accuracy"]) == {"MOT15-public", "MOT15-FRCNN"}
    assert 0 < res["accuracy"]["MOT15-FRCNN"]["trackfuse"]["combined"]["HOTA"] < 1
    assert res["speed"][0]["trackfuse_median_ms"] > 0
    assert (tmp_path / "bench.md").read_text().startswith("# trackfuse benchmark")

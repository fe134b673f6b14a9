"""trackfuse.experiments.motion_cue: window labels and the owner-vs-others AUC end to end."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from trackfuse.experiments import motion_cue as mc
from trackfuse.types import State, Track


def _track(tid: int, frames: np.ndarray, cx: float) -> Track:
    n = len(frames)
    lay = np.stack([np.full(n, cx), np.full(n, 300.0), np.full(n, 40.0), np.full(n, 100.0),
                    np.full(n, 8.0)], -1)  # fmt: skip
    return Track(tid, frames, lay, np.ones(n), np.full(n, int(State.OBSERVED)), np.zeros(n))


def test_window_people_takes_the_majority_person() -> None:
    f = np.arange(1, 21)
    # gt person 7 at x=100 throughout; person 9 at x=400 from frame 11 on
    g_frames = np.r_[f, f[10:]]
    g_ids = np.r_[np.full(20, 7), np.full(10, 9)]
    left = np.r_[np.full(20, 80.0), np.full(10, 380.0)]
    tlwh = np.c_[left, np.full(30, 250.0), np.full(30, 40.0), np.full(30, 100.0)]
    gt = SimpleNamespace(frames=g_frames, ids=g_ids, tlwh=tlwh, consider=np.ones(30),
                         classes=np.ones(30, np.int64))  # fmt: skip
    seq = SimpleNamespace(gt=gt, info=SimpleNamespace(seq_length=20, frame_rate=10.0))
    a = _track(1, f, 100.0)  # on person 7
    b = _track(2, f, 400.0)  # on nobody for frames 1-10, then on person 9
    lab = mc.window_people(seq, [a, b], np.array([0, 10, 20]))
    assert lab.tolist() == [[7, 7], [-1, 9]]


def test_motion_cue_on_a_short_scene(tmp_path) -> None:  # noqa: ANN001
    from trackfuse.experiments.outofview import scene_folder

    _, folder = scene_folder(tmp_path / "w", "campus", 1000000, 200)
    assert mc.main(["--out", str(tmp_path / "o"), "--sequences", str(folder)]) == 0
    res = json.loads((tmp_path / "o" / "motion_cue.json").read_text())
    assert set(res) == {name for name, _ in mc.ROWS}
    assert all(r["pairs"] > 0 and 0.0 <= r["auc"] <= 1.0 for r in res.values())
    assert "| default |" in (tmp_path / "o" / "motion_cue.md").read_text()


def test_motion_cue_needs_a_corpus_or_sequences(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit):
        mc.main(["--out", str(tmp_path)])

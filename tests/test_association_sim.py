"""PhoneMatcher on a scene from the simulator (trackfuse.sim: its own sensor model), read
back through trackfuse.io.datasets, with ground-truth boxes as perfect tracks; and the same
sequence without camera.json (the default camera, with a warning)."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

import trackfuse.geometry as geo
from trackfuse import boxes as bx
from trackfuse.association.matcher import MatcherConfig, PhoneMatcher
from trackfuse.io.datasets import Sequence
from trackfuse.sim.scene import simulate_scene, write_scene


@pytest.fixture(scope="module")
def sim_seq(tmp_path_factory):
    # the online matcher's regression on the FTM model it was tuned on (the simulator's legacy
    # iid model); on the correlated default this scene gives IDP 0.754 (docs/results.md)
    from trackfuse.sim.scene import SimConfig
    from trackfuse.sim.sensors import SensorConfig

    out = tmp_path_factory.mktemp("assoc") / "campus-7"
    cfg = SimConfig(sensors=SensorConfig(ftm_model="legacy"))
    write_scene(simulate_scene("campus", 7, frames=200, render=False, config=cfg), out, video=False)
    return out


def _idp(seq: Sequence) -> tuple[float, int]:
    n = seq.info.seq_length
    times = np.array([seq.frame_time(k) for k in range(1, n + 1)])
    series = seq.phones().on_frames(times)
    gt, dep = seq.gt, seq.gt_depth
    depth = {(int(f), int(i)): float(d) for f, i, d in zip(dep.frames, dep.ids, dep.depth)}
    rng = np.random.default_rng(0)
    owner_of = {g: p for p, g in seq.owners.items()}
    m = PhoneMatcher(
        MatcherConfig(),
        camera=seq.camera,
        image_size=seq.info.image_size,
        frame_rate=seq.info.frame_rate,
    )
    correct = total = 0
    for k in range(1, n + 1):
        sel = (gt.frames == k) & (np.nan_to_num(gt.visibility, nan=1.0) >= 0.1) & gt.consider
        ids = gt.ids[sel]
        d = np.array([depth.get((k, int(i)), np.nan) for i in ids])
        d *= 1 + 0.08 * rng.normal(size=len(d))  # the simulator's detector depth noise
        out = m.update(
            times[k - 1], ids, bx.tlwh_to_layout(gt.tlwh[sel], d), None, series.frame(k - 1)
        )
        for tid, pid in out.items():
            total += 1
            correct += owner_of.get(tid) == pid
    return correct / max(total, 1), total


def test_simulated_campus_scene(sim_seq):
    seq = Sequence.open(sim_seq)
    assert seq.camera is not None and seq.owners
    idp, total = _idp(seq)
    assert total > 100
    assert idp >= 0.8


def test_sequence_without_camera_json_uses_the_default_camera(sim_seq, tmp_path):
    bare = tmp_path / "no-camera"
    shutil.copytree(sim_seq, bare)
    (bare / "camera.json").unlink()
    seq = Sequence.open(bare)
    assert seq.camera is None
    geo._warned_default = False
    with pytest.warns(UserWarning, match="default camera"):
        idp, total = _idp(seq)
    assert total > 100 and idp >= 0.6  # the depth still gives most of the range
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, not every time
        geo.resolve_camera(None, (1280, 720))

"""The occlusion-recovery evaluation: hidden-span IoU-D, the tables and targets, the MOT17
derivation (on the shared data, skipped when absent) and the command line."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from trackfuse import boxes as bx
from trackfuse.compare import RunConfig, hidden_iou_d, run_config, targets, write_table
from trackfuse.experiments.recovery import Mot17Derivation, derive_mot17
from trackfuse.io import datasets as ds
from trackfuse.types import Source, State, Track


def _gt_sequence(tmp_path: Path) -> ds.Sequence:
    frames = np.repeat(np.arange(1, 11), 2)
    ids = np.tile([1, 2], 10)
    x = np.where(ids == 1, 10.0, 300.0) + 5.0 * frames
    tlwh = np.stack([x, np.full(20, 50.0), np.full(20, 40.0), np.full(20, 100.0)], axis=1)
    gt = ds.GroundTruth(frames, ids, tlwh, np.ones(20, bool), np.ones(20, np.int64), np.ones(20))
    depth = ds.DepthTable(frames, ids, np.where(ids == 1, 5.0, 8.0))
    ds.write_sequence(tmp_path / "s", ds.SeqInfo("s", 10.0, 10, 640, 480), gt=gt, gt_depth=depth)
    return ds.Sequence.open(tmp_path / "s")


def _track_of(seq: ds.Sequence, gid: int, shift: float, depth: float, hidden: slice) -> Track:
    g = seq.gt.subset(seq.gt.ids == gid)
    lay = bx.tlwh_to_layout(g.tlwh + [shift, 0, 0, 0], np.full(len(g.frames), depth))
    src = np.zeros(len(g.frames), np.int8)
    src[hidden] = Source.PREDICTED
    st = np.where(src == Source.PREDICTED, State.OCCLUDED, State.OBSERVED).astype(np.int8)
    lay[src == 0] = bx.tlwh_to_layout(g.tlwh, np.full(len(g.frames), depth))[src == 0]
    return Track(gid, g.frames, lay, np.ones(len(g.frames)), st, src)


def test_hidden_iou_d_scores_predicted_frames_against_the_followed_person(tmp_path: Path) -> None:
    seq = _gt_sequence(tmp_path)
    exact = _track_of(seq, 1, 0.0, 5.0, slice(4, 7))
    val, n = hidden_iou_d(seq, [exact])
    assert n == 3 and val == pytest.approx(1.0)
    # box shifted by half its width: IoU 1/3; depth off by 20 %: factor 0.8
    off = _track_of(seq, 1, 20.0, 5.0, slice(4, 7))
    off.layouts[4:7, 4] = 6.25
    val, n = hidden_iou_d(seq, [off])
    assert val == pytest.approx((1 / 3) * 0.8, rel=1e-6)
    # a track that follows nobody (no observed box on a person) scores 0 at its predictions
    stray = _track_of(seq, 1, 400.0, 5.0, slice(4, 7))
    stray.layouts[:, 0] += 400.0
    val, n = hidden_iou_d(seq, [stray, exact])
    assert n == 6 and val == pytest.approx(0.5)
    # a track without predicted frames adds nothing
    plain = _track_of(seq, 2, 0.0, 8.0, slice(0, 0))
    assert hidden_iou_d(seq, [plain]) == (pytest.approx(np.nan, nan_ok=True), 0)
    seq.close()


def test_tables_and_targets_say_what_ran_and_by_how_much_targets_are_missed() -> None:
    rows = [
        {"name": "camera + linear", "HOTA": 0.5, "IDF1": 0.5, "IDSW": 10,
         "occluded_recall_long": 0.1, "fps": 900.0},
        {"name": "camera + phones", "HOTA": 0.6, "IDF1": 0.65, "IDSW": 4,
         "occluded_recall_long": 0.4, "fps": 90.0},
        {"name": "camera + phones + LTrajDiff", "skipped": "no checkpoint"},
    ]  # fmt: skip
    table = write_table(rows, ("HOTA", "IDF1", "IDSW"))
    assert "| camera + phones | 0.600 | 0.650 | 4 |" in table
    assert "not run: no checkpoint" in table
    lines = targets(rows)
    assert "+15.0 points" in lines[0] and "met" in lines[0]
    assert "ratio 0.40" in lines[1] and "met" in lines[1]
    assert "missed by 0.300" in lines[2]
    assert "met" in lines[3]


def test_derive_mot17_makes_a_camera_plus_phones_sequence(
    shared_data: Path, tmp_path: Path
) -> None:
    src = shared_data / "MOT17" / "train" / "MOT17-09-FRCNN"
    if not src.is_dir():
        pytest.skip(f"{src} not in the shared data")
    cfg = Mot17Derivation(max_frames=120)
    out = derive_mot17(src, tmp_path / "m09", seed=3, config=cfg)
    seq = ds.Sequence.open(out)
    assert seq.info.frame_rate == 10.0 and seq.info.seq_length == 120
    person = seq.gt.consider & (seq.gt.classes == 1)
    assert 0 < len(seq.det.frames) < int(person.sum())  # misses + occlusions removed boxes
    assert np.isfinite(seq.det.depth).all() and (seq.det.depth > 0).all()
    assert seq.owners and set(seq.owners.values()) <= set(seq.gt.ids.tolist())
    assert seq.imu is not None and seq.wifi is not None
    # every phone reports only while its person is in the ground truth
    for pid, gid in seq.owners.items():
        fr = seq.gt.frames[seq.gt.ids == gid]
        t = seq.wifi.t[seq.wifi.phone_ids == pid]
        assert t.min() >= (fr.min() - 1) / 10 - 0.2 and t.max() <= (fr.max() - 1) / 10 + 0.2
    # deterministic
    again = derive_mot17(src, tmp_path / "m09b", seed=3, config=cfg)
    for f in ("det/det.txt", "phones/wifi.csv", "phones/owners.csv"):
        assert (out / f).read_bytes() == (again / f).read_bytes()
    seq.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        row = run_config(out, RunConfig("camera + phones", True, "linear"))
    assert 0.0 < row["HOTA"] < 1.0 and row["fps"] > 0


def test_recovery_command_writes_its_tables(tmp_path: Path) -> None:
    from trackfuse.cli import main

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["experiments", "recovery", "--out", str(tmp_path / "r"), "--n-sim", "1",
                   "--frames", "60", "--mot17", "none"])  # fmt: skip
    assert rc == 0
    res = json.loads((tmp_path / "r" / "recovery.json").read_text())
    rows = res["sim campus"]
    assert [r["name"] for r in rows][:6] == [
        "camera-only", "camera + linear", "camera + kalman", "camera + linear + motion stitching",
        "camera + phones", "camera + phones + PDR",
    ]  # fmt: skip
    md = (tmp_path / "r" / "recovery.md").read_text()
    assert "Targets (campus)" in md and (tmp_path / "r" / "recovery.png").is_file()
    with pytest.raises(SystemExit):
        main(["experiments", "recovery", "--out", str(tmp_path / "x"), "--n-sim", "-1"])

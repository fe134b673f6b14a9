"""Simulated scenes end to end: determinism, the written folder, motmetrics, CLI, corpus."""

from __future__ import annotations

import json
import time

import motmetrics as mm
import numpy as np
import pytest

from trackfuse import boxes as bx
from trackfuse.cli import main
from trackfuse.io import datasets as ds
from trackfuse.sim import (
    corpus_seeds,
    scene_statistics,
    simulate_corpus,
    simulate_scene,
    write_scene,
)
from trackfuse.sim.scene import SimConfig
from trackfuse.sim.world import PRESETS

TEXT_FILES = (
    "seqinfo.ini",
    "camera.json",
    "gt/gt.txt",
    "gt/depth.txt",
    "det/det.txt",
    "phones/imu.csv",
    "phones/wifi.csv",
    "phones/owners.csv",
    "sim.json",
)


@pytest.fixture(scope="module")
def campus_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("campus") / "campus-7"
    scene = simulate_scene("campus", 7, frames=300, render=False)
    write_scene(scene, out, video=False)
    return scene, out


@pytest.mark.parametrize("preset", PRESETS)
def test_same_seed_gives_identical_files(tmp_path, preset):
    for sub in ("a", "b"):
        write_scene(
            simulate_scene(preset, 3, frames=60, render=False), tmp_path / sub / "seq", video=False
        )
    for name in TEXT_FILES:
        assert (tmp_path / "a" / "seq" / name).read_bytes() == (
            tmp_path / "b" / "seq" / name
        ).read_bytes(), name
    other = tmp_path / "c" / "seq"
    write_scene(simulate_scene(preset, 4, frames=60, render=False), other, video=False)
    assert (other / "gt/gt.txt").read_bytes() != (tmp_path / "a" / "seq" / "gt/gt.txt").read_bytes()


def test_folder_reads_back_with_the_spec_meaning(campus_folder):
    scene, out = campus_folder
    seq = ds.Sequence.open(out)
    assert (
        seq.info.seq_length == 300 and seq.info.frame_rate == 10 and seq.image_size == (1280, 720)
    )
    assert seq.info.video is None and not seq.has_frames  # --no-video
    cam = json.loads((out / "camera.json").read_text())
    assert set(cam) == {"fx", "fy", "cx", "cy", "height_m", "pitch_deg"}
    assert 3.2 <= cam["height_m"] <= 4.0 and 14 <= cam["pitch_deg"] <= 20
    gt = seq.gt
    # One gt row per person and frame in view; ids are person index + 1; all pedestrians.
    assert len(gt) == int(scene.gt.in_view.sum())
    assert set(np.unique(gt.ids)) <= set(range(1, scene.world.people.n + 1))
    assert (gt.classes == 1).all() and gt.consider.all()
    assert ((gt.visibility >= 0) & (gt.visibility <= 1)).all()
    # Depth for every gt row, hidden ones included.
    assert len(seq.gt_depth) == len(gt)
    np.testing.assert_allclose(
        seq.gt_depth.lookup(gt.frames, gt.ids), scene.gt.depth[gt.frames - 1, gt.ids - 1], atol=1e-3
    )
    assert (gt.visibility == 0).any()  # somebody is fully hidden at some point
    # det.txt carries a depth column; detections stay inside the image.
    det = seq.det
    assert np.isfinite(det.depth).all()
    assert (det.tlwh[:, 0] >= 0).all() and (det.tlwh[:, 0] + det.tlwh[:, 2] <= 1280 + 1e-6).all()
    # Phones: owners name gt ids; every phone reports all through the scene.
    assert 3 <= len(seq.owners) <= 5
    stream = seq.phones()
    assert sorted(stream.phone_ids.tolist()) == sorted(seq.owners)
    meta = json.loads((out / "sim.json").read_text())
    for pid, gt_id in seq.owners.items():
        assert meta["phones"][pid]["gt_id"] == gt_id
        t = seq.imu.phone(pid).t
        assert t.min() < 0.2 and t.max() > 29.5 and np.diff(np.sort(t)).max() < 0.05
        w = seq.wifi.phone(pid).t
        assert len(w) > 45  # 90 readings at 3 Hz, less dropouts and outages
    # The phones are resampled onto frames with the recorded clock corrections.
    offsets = {pid: meta["phones"][pid]["clock_offset_s"] for pid in seq.owners}
    series = stream.on_frames(seq.frame_times(), clock_offset=offsets)
    assert np.isfinite(series.imu).all(axis=-1).mean() > 0.99


def test_phones_report_while_their_person_is_hidden(campus_folder):
    scene, _ = campus_folder
    hidden_frames = 0
    for pid, gt_id in scene.owners.items():
        hidden = ~scene.gt.in_view[:, gt_id - 1] | (scene.gt.visibility[:, gt_id - 1] == 0)
        sig = scene.phones[pid]
        t_frames = np.flatnonzero(hidden) / 10.0
        t_imu = sig.imu_t + sig.clock_offset_s
        nearest = np.abs(t_imu[np.searchsorted(t_imu, t_frames).clip(0, len(t_imu) - 1)] - t_frames)
        assert (nearest < 0.05).all()
        hidden_frames += len(t_frames)
    assert hidden_frames > 0


def test_motmetrics_reads_gt_against_det(campus_folder):
    scene, out = campus_folder
    gt = ds.read_gt(out / "gt" / "gt.txt")
    det = ds.read_det(out / "det" / "det.txt")
    acc = mm.MOTAccumulator(auto_id=False)
    for k in range(1, 301):
        g = gt.frame(k)
        d = det.frame(k)
        iou = bx.iou_matrix(bx.tlwh_to_xyxy(g.tlwh), d.boxes)
        dist = np.where(iou >= 0.5, 1.0 - iou, np.nan)  # NaN: may not pair
        acc.update(g.ids.tolist(), [k * 1000 + i for i in range(len(d))], dist, frameid=k)
    summary = mm.metrics.create().compute(
        acc, metrics=["num_frames", "recall", "precision"], name="sim"
    )
    stats = scene_statistics(scene)
    assert int(summary["num_frames"].iloc[0]) == 300
    # Box jitter moves a few true detections below IoU 0.5, so recall is a little lower.
    assert summary["recall"].iloc[0] == pytest.approx(stats["det_recall"], abs=0.08)
    assert summary["precision"].iloc[0] > 0.8


def test_statistics_are_sensible(campus_folder):
    scene, _ = campus_folder
    s = scene_statistics(scene)
    assert 0.0 < s["vis_below_0_5"] < 0.8
    assert s["occlusion_gap_mean_frames"] > 1
    assert 0.3 < s["det_recall"] < 1.0 and s["det_precision"] > 0.8
    assert 2.0 < s["wifi_rate_hz"] < 3.1 and abs(s["imu_rate_hz"] - 50) < 0.5
    # the default FTM model, "correlated": multipath 0.5 m + white 0.25 m (a few gross
    # outliers make the plain std unstable, so the robust spread), reported std 2.5 x 0.25 m
    assert scene.config.sensors.ftm_model == "correlated"
    assert 0.4 < s["ftm_err_robust_std_m"] < 0.9
    assert 0.45 < s["ftm_std_reported_mean_m"] < 0.8


def test_presets_match_the_issue():
    for seed in range(3):
        campus = simulate_scene("campus", seed, frames=20, render=False)
        assert 4 <= campus.world.people.n <= 8 and 3 <= len(campus.phones) <= 5
        assert campus.world.camera.is_static and {"wall", "pillar"} <= set(
            campus.world.occluders.kind
        )
        crowd = simulate_scene("crowd", seed, frames=20, render=False)
        assert 15 <= crowd.world.people.n <= 30 and 2 <= len(crowd.phones) <= 4
        street = simulate_scene("street", seed, frames=50, render=False)
        assert not street.world.camera.is_static and "car" in street.world.occluders.kind
        assert np.diff(street.world.camera.position[:, 0]).min() > 0  # driving forward
    # Walking speeds in 0.8-1.6 m/s; people pause.
    sc = simulate_scene("campus", 1, frames=600, render=False)
    v = np.linalg.norm(np.diff(sc.world.people.positions, axis=0), axis=-1) / 0.02
    moving = v[v > 0.5]
    assert np.percentile(moving, 95) <= 1.65
    assert (v < 0.05).mean() > 0.02


def test_sixty_second_campus_scene_is_fast(tmp_path):
    t0 = time.perf_counter()
    scene = simulate_scene("campus", 0, frames=600, render=False)
    write_scene(scene, tmp_path / "c", video=False)
    elapsed = time.perf_counter() - t0
    assert elapsed < 15.0, f"600-frame campus scene took {elapsed:.1f} s"


def test_bad_arguments():
    with pytest.raises(ValueError, match="preset"):
        simulate_scene("mall", 0)
    with pytest.raises(ValueError, match="seed"):
        simulate_scene("campus", -1)
    with pytest.raises(ValueError, match="frames"):
        simulate_scene("campus", 0, frames=0)
    for kwargs, field in (({"frame_rate": 0.0}, "frame_rate"), ({"width": 8}, "width")):
        with pytest.raises(ValueError, match=f"SimConfig.{field}"):
            SimConfig(**kwargs)
    scene = simulate_scene("campus", 0, frames=5, render=False)
    with pytest.raises(ValueError, match="render=False"):
        write_scene(scene, "/nonexistent/never", video=True)


def test_cli_simulate_and_corpus(tmp_path, capsys):
    out = tmp_path / "crowd"
    assert (
        main(
            [
                "simulate",
                str(out),
                "--preset",
                "crowd",
                "--seed",
                "2",
                "--frames",
                "30",
                "--no-video",
            ]
        )
        == 0
    )
    assert ds.Sequence.open(out).info.seq_length == 30
    assert "vis_below_0_5" in capsys.readouterr().out
    assert (
        main(
            [
                "simulate-corpus",
                str(tmp_path / "corpus"),
                "--split",
                "val",
                "--n",
                "2",
                "--frames",
                "10",
            ]
        )
        == 0
    )
    index = json.loads((tmp_path / "corpus" / "val" / "corpus.json").read_text())
    assert [e["seed"] for e in index["scenes"]] == corpus_seeds("val", 2)
    assert [e["preset"] for e in index["scenes"]] == ["campus", "street"]
    for e in index["scenes"]:
        assert (tmp_path / "corpus" / "val" / e["folder"] / "gt" / "gt.txt").is_file()
    with pytest.raises(SystemExit):
        main(["simulate-corpus", str(tmp_path), "--split", "dev", "--n", "1"])


def test_corpus_splits_have_disjoint_seeds(tmp_path):
    seeds = {s: set(corpus_seeds(s, 5000)) for s in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["val"] & seeds["test"])
    assert not (seeds["train"] & seeds["test"])
    with pytest.raises(ValueError, match="split"):
        corpus_seeds("dev", 1)
    folders = simulate_corpus(tmp_path, "test", 1, frames=5, presets=["crowd"], progress=False)
    assert folders[0].name == "crowd-2000000"
    before = (folders[0] / "gt" / "gt.txt").stat().st_mtime_ns
    simulate_corpus(tmp_path, "test", 1, frames=5, presets=["crowd"], progress=False)  # resumes
    assert (folders[0] / "gt" / "gt.txt").stat().st_mtime_ns == before
    simulate_corpus(
        tmp_path, "test", 1, frames=8, presets=["crowd"], progress=False
    )  # other frames
    assert ds.Sequence.open(folders[0]).info.seq_length == 8


def test_random_north_corpus_turns_only_the_compass(tmp_path) -> None:
    """`random_north` (simulate-corpus --random-north): the same scene but for the
    magnetometer and quaternion columns; a plain scene in the folder is not reused."""
    from trackfuse.channels import MAG, QUAT
    from trackfuse.sim.corpus import north_offset_deg

    plain = simulate_corpus(tmp_path / "a", "test", 1, frames=20, presets=["campus"],
                            progress=False)[0]  # fmt: skip
    turned = simulate_corpus(tmp_path / "b", "test", 1, frames=20, presets=["campus"],
                             progress=False, random_north=True)[0]  # fmt: skip
    for name in ("gt/gt.txt", "det/det.txt", "phones/wifi.csv"):
        assert (plain / name).read_text() == (turned / name).read_text()
    a = np.genfromtxt(plain / "phones" / "imu.csv", delimiter=",", skip_header=1)[:, 2:]
    b = np.genfromtxt(turned / "phones" / "imu.csv", delimiter=",", skip_header=1)[:, 2:]
    compass = set(range(19)[MAG]) | set(range(19)[QUAT])
    other = [c for c in range(19) if c not in compass]
    np.testing.assert_array_equal(a[:, other], b[:, other])
    assert not np.allclose(a[:, MAG], b[:, MAG], atol=1.0)
    meta = json.loads((turned / "sim.json").read_text())
    assert meta["config"]["sensors"]["north_offset_deg"] == north_offset_deg(2_000_000)
    index = json.loads((turned.parent / "corpus.json").read_text())
    assert index["random_north"] and index["scenes"][0]["north_offset_deg"] != 0
    # a plain scene where a turned one is asked for is rewritten, not kept
    again = simulate_corpus(tmp_path / "a", "test", 1, frames=20, presets=["campus"],
                            progress=False, random_north=True)[0]  # fmt: skip
    assert (again / "phones" / "imu.csv").read_text() == (turned / "phones" / "imu.csv").read_text()


# -- the FTM error model (issue 14) ------------------------------------------------------------
#: sha256[:16] of campus seed 5, 80 frames, as the simulator wrote it before the FTM model was
#: a choice (sim.json without the two keys the choice added)
LEGACY_CAMPUS_5_80 = {
    "seqinfo.ini": "5bda2a73360fc2f4",
    "camera.json": "1e89e68e84723ecf",
    "gt/gt.txt": "4acc61b881e9a959",
    "gt/depth.txt": "7ebde5f079ff0b9a",
    "det/det.txt": "e8f4e46e0e601c5c",
    "phones/imu.csv": "add454ccb0c499ee",
    "phones/wifi.csv": "106d5cf13e790cf0",
    "phones/owners.csv": "ad2c4e1180e25831",
    "sim.json": "4c3fa6870866e571",
}


def _sha(folder, name: str) -> str:
    import hashlib

    data = (folder / name).read_bytes()
    if name == "sim.json":
        meta = json.loads(data)
        assert meta["config"]["sensors"].pop("ftm_model") == "legacy"
        assert meta["config"]["sensors"].pop("ftm_error") is None
        data = (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode()
    return hashlib.sha256(data).hexdigest()[:16]


def test_legacy_ftm_model_writes_the_old_simulators_files(tmp_path):
    from trackfuse.sim.sensors import SensorConfig

    cfg = SimConfig(sensors=SensorConfig(ftm_model="legacy"))
    out = write_scene(simulate_scene("campus", 5, 80, render=False, config=cfg),
                      tmp_path / "seq", video=False)  # fmt: skip
    assert {name: _sha(out, name) for name in TEXT_FILES} == LEGACY_CAMPUS_5_80
    # the default model changes the FTM readings only
    new = write_scene(simulate_scene("campus", 5, 80, render=False), tmp_path / "new",
                      video=False)  # fmt: skip
    for name in ("gt/gt.txt", "det/det.txt", "phones/imu.csv", "phones/owners.csv"):
        assert (new / name).read_bytes() == (out / name).read_bytes(), name
    assert (new / "phones/wifi.csv").read_bytes() != (out / "phones/wifi.csv").read_bytes()


def test_cli_and_corpus_choose_the_ftm_model(tmp_path, capsys):
    seqs = {}
    for model in ("legacy", "uncalibrated-correlated"):
        seqs[model] = tmp_path / model
        argv = ["simulate", str(seqs[model]), "--seed", "1", "--frames", "50", "--no-video",
                "--ftm-model", model]  # fmt: skip
        assert main(argv) == 0
        meta = json.loads((seqs[model] / "sim.json").read_text())
        assert meta["config"]["sensors"]["ftm_model"] == model
    assert "FTM model uncalibrated-correlated" in capsys.readouterr().out
    a, b = seqs["legacy"], seqs["uncalibrated-correlated"]
    assert (a / "det/det.txt").read_bytes() == (b / "det/det.txt").read_bytes()
    ra = ds.Sequence.open(a).phones().wifi.ftm_range
    rb = ds.Sequence.open(b).phones().wifi.ftm_range
    # uncalibrated phones read 1.5-2.5 m long (legacy: unbiased but for NLOS)
    assert 0.8 < np.median(rb) - np.median(ra) < 3.0
    with pytest.raises(SystemExit):
        main(["simulate", str(tmp_path / "x"), "--ftm-model", "gaussian", "--no-video"])
    assert "invalid choice: 'gaussian'" in capsys.readouterr().err
    # a corpus records the model; a folder of another model is rewritten, not kept
    kw = {"frames": 5, "presets": ["crowd"], "progress": False}
    legacy = simulate_corpus(tmp_path / "c", "test", 1, ftm_model="legacy", **kw)[0]
    wifi_legacy = (legacy / "phones/wifi.csv").read_text()
    index = json.loads((legacy.parent / "corpus.json").read_text())
    assert index["ftm_model"] == "legacy"
    simulate_corpus(tmp_path / "c", "test", 1, **kw)
    assert json.loads((legacy / "sim.json").read_text())["config"]["sensors"]["ftm_model"] == (
        "correlated"
    )
    assert (legacy / "phones/wifi.csv").read_text() != wifi_legacy
    assert main(["simulate-corpus", str(tmp_path / "d"), "--split", "val", "--n", "1",
                 "--frames", "5", "--ftm-model", "calibrated-iid"]) == 0  # fmt: skip
    assert json.loads((tmp_path / "d/val/corpus.json").read_text())["ftm_model"] == "calibrated-iid"
    with pytest.raises(ValueError, match="unknown FTM model 'x'"):
        simulate_corpus(tmp_path / "e", "test", 1, ftm_model="x", **kw)

"""The pipeline's online heading calibration feeding its infill batches
(`PipelineConfig.heading_bearing`), on a short simulated campus scene with a random north."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trackfuse.channels import BEARING_PHONE_CHANNELS, N_PHONE, PHONE_CHANNELS, QUAT
from trackfuse.fill.base import InfillBatch, InfillResult
from trackfuse.fill.classic import LinearInfiller
from trackfuse.fill.pdr import PhoneBridgeInfiller
from trackfuse.heading import bearing_from_features, wrap_deg
from trackfuse.pipeline import Pipeline, PipelineConfig

FRAMES = 300  # 30 s at 10 Hz: phones reach the trusted walking seconds well inside it
NORTH_OFFSET_DEG = 123.0  # the phones' north, far from the camera's


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    """(the scene in memory, its sequence folder)."""
    from trackfuse.sim.scene import SimConfig, simulate_scene, write_scene

    base = SimConfig()
    cfg = dataclasses.replace(
        base, sensors=dataclasses.replace(base.sensors, north_offset_deg=NORTH_OFFSET_DEG)
    )
    scene = simulate_scene("campus", 3, FRAMES, render=False, config=cfg)
    folder = tmp_path_factory.mktemp("heading_fill") / "campus-3"
    write_scene(scene, folder, video=False)
    return scene, folder


class Recording(PhoneBridgeInfiller):
    """PDR that keeps every batch's phone array and times, tagged online or offline."""

    def __init__(self, **kw: Any) -> None:  # noqa: ANN401
        super().__init__(**kw)
        self.phase = "online"
        self.seen: list[tuple[str, np.ndarray | None, np.ndarray, np.ndarray]] = []

    def fill(self, batch: InfillBatch) -> InfillResult:
        ph = None if batch.phone is None else batch.phone.copy()
        self.seen.append((self.phase, ph, batch.times.copy(), batch.valid.copy()))
        return super().fill(batch)


class RejectsBearing(LinearInfiller):
    """A filler that refuses phone arrays wider than PHONE_CHANNELS (as a learned model
    trained on 22 channels may)."""

    def fill(self, batch: InfillBatch) -> InfillResult:
        if batch.phone is not None and batch.phone.shape[2] != N_PHONE:
            raise ValueError(f"phone has {batch.phone.shape[2]} channels, expected {N_PHONE}")
        return super().fill(batch)


def run(folder: Path, infiller: Any, **config: Any) -> tuple[Pipeline, list]:  # noqa: ANN401
    """The pipeline on det.txt with phones, `infiller`, PipelineConfig(**config); the infiller's
    `phase` (when it has one) is "offline" during `finish`."""
    from trackfuse.association.matcher import PhoneMatcher
    from trackfuse.detectors.factory import make_detector
    from trackfuse.io.datasets import Sequence
    from trackfuse.tracker import Tracker

    seq = Sequence.open(folder)
    try:
        info = seq.info
        tracker = Tracker(image_size=info.image_size, frame_rate=info.frame_rate)
        matcher = PhoneMatcher(
            camera=seq.camera, image_size=info.image_size, frame_rate=info.frame_rate
        )
        pipe = Pipeline(make_detector("file", seq), tracker, matcher, infiller,
                        config=PipelineConfig(**config), camera=seq.camera)  # fmt: skip
        series = seq.phone_series()
        times = seq.frame_times()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            for k in range(1, info.seq_length + 1):
                pipe.step(None, series.frame(k - 1), float(times[k - 1]))
            pipe.flush()
            if hasattr(infiller, "phase"):
                infiller.phase = "offline"
            tracks = pipe.finish()
    finally:
        seq.close()
    return pipe, tracks


def same_tracks(a: list, b: list) -> bool:
    if [t.id for t in a] != [t.id for t in b]:
        return False
    for x, y in zip(a, b):
        if x.phone_id != y.phone_id:
            return False
        for f in ("frames", "layouts", "scores", "states", "sources", "spread"):
            u, v = getattr(x, f), getattr(y, f)
            if (u is None) != (v is None) or (u is not None and not np.array_equal(u, v, True)):
                return False
    return True


def pdr(scene_dir: tuple[Any, Path], cls: type = PhoneBridgeInfiller) -> Any:  # noqa: ANN401
    from trackfuse.io.datasets import Sequence

    seq = Sequence.open(scene_dir[1])
    cam = seq.camera
    seq.close()
    return cls(camera=cam, max_gap_s=15.0)


@pytest.fixture(scope="module")
def heading_on(scene_dir: tuple[Any, Path]) -> tuple[Pipeline, list, Recording]:
    rec = pdr(scene_dir, Recording)
    pipe, tracks = run(scene_dir[1], rec, heading_bearing=True)
    return pipe, tracks, rec


@pytest.fixture(scope="module")
def heading_off(scene_dir: tuple[Any, Path]) -> tuple[Pipeline, list, Recording]:
    rec = pdr(scene_dir, Recording)
    pipe, tracks = run(scene_dir[1], rec, heading_bearing=False)
    return pipe, tracks, rec


def test_batches_carry_the_bearing_once_phones_have_walked(heading_on) -> None:
    pipe, _, rec = heading_on
    online = [s for s in rec.seen if s[0] == "online"]
    offline = [s for s in rec.seen if s[0] == "offline"]
    assert online and offline
    # every batch of a run with phones has the 24 BEARING_PHONE_CHANNELS, online and offline
    assert all(s[1] is not None and s[1].shape[2] == len(BEARING_PHONE_CHANNELS) for s in rec.seen)
    first = None
    for _, ph, times, _ in online:
        b = bearing_from_features(ph)
        if np.isfinite(b).any():
            first = float(times[np.isfinite(b)].min()) if first is None else first
    # none before a phone has heading_min_walk_s (5 s) of matched walking, but some after
    assert first is not None and first >= PipelineConfig().heading_min_walk_s
    assert any(np.isfinite(bearing_from_features(s[1])).any() for s in offline)
    cal = pipe.heading_calibration(trusted_only=True)
    assert np.isfinite(cal.offset_deg).sum() >= 2  # at least two phones trusted by the end
    assert pipe.heading_ms and float(np.mean(pipe.heading_ms)) < 20.0


def test_bearing_agrees_with_the_true_direction_of_walking(heading_on, scene_dir) -> None:
    """Each finite bearing cell of every batch with a reading against its owner's true
    direction of walking (the phone told apart by its quaternion; frames where the owner
    walks steadily)."""
    from trackfuse.experiments.outofview import true_bearing_deg
    from trackfuse.io.datasets import Sequence

    scene, folder = scene_dir
    _, _, rec = heading_on
    seq = Sequence.open(folder)
    series = seq.phone_series()
    seq.close()
    ids = [str(p) for p in series.phone_ids.tolist()]
    owner = np.array([scene.owners[p] - 1 for p in ids])
    truth, speed = true_bearing_deg(scene)
    errs = []
    for _, ph, times, valid in rec.seen:
        b = bearing_from_features(ph)
        for i, j in zip(*np.nonzero(np.isfinite(b) & valid)):
            k = int(round(times[i, j] * scene.world.frame_rate))
            q = ph[i, j, QUAT]
            if not np.isfinite(q).all() or k >= len(truth):
                continue  # a bearing held ahead of the newest reading
            hit = np.flatnonzero(np.all(np.abs(series.imu[k, :, QUAT] - q) < 1e-9, axis=1))
            if len(hit) != 1 or speed[k, owner[hit[0]]] < 0.8:
                continue
            errs.append(abs(float(wrap_deg(b[i, j] - truth[k, owner[hit[0]]]))))
    errs = np.asarray(errs)
    assert len(errs) > 200
    assert np.quantile(errs, 0.9) < 15.0  # measured: median 1.6, p90 3.8 degrees


def test_end_of_run_offsets_are_near_the_truth(heading_on, scene_dir) -> None:
    """The estimate the offline fills get (trusted phones, end of run) against the simulator's
    offsets (north + holding yaw, `trackfuse.experiments.heading`'s truth); the online labels
    include the matcher's early mistakes, so the bound is loose (ten 90 s scenes: median
    bearing error 2.3 degrees, docs/heading.md)."""
    from trackfuse.experiments.heading import holding_pose, holding_yaw_deg, north_truth_deg

    scene, _ = scene_dir
    pipe, _, _ = heading_on
    cal = pipe.heading_calibration(trusted_only=True)
    north = north_truth_deg(scene)
    errs = []
    for pid, off in zip(cal.phone_ids, cal.offset_deg):
        if np.isfinite(off):
            j = int(pid.split("_")[1]) - 1
            errs.append(abs(float(wrap_deg(off - north - holding_yaw_deg(holding_pose(scene, j))))))
    assert len(errs) >= 3
    assert max(errs) < 25.0 and np.median(errs) < 15.0
    # the untrusted ones carry no offset, so no bearing
    full = pipe.heading_calibration()
    assert len(full.phone_ids) == len(cal.phone_ids) == len(scene.owners)
    assert np.isfinite(full.offset_deg).sum() >= len(errs)


def test_heading_off_gives_22_channels_and_no_estimator(heading_off) -> None:
    pipe, tracks, rec = heading_off
    assert rec.seen and all(s[1].shape[2] == len(PHONE_CHANNELS) for s in rec.seen)
    assert pipe.heading_calibration() is None and pipe.heading_ms == []
    assert tracks


def test_untrusted_bearings_change_nothing(scene_dir, heading_off) -> None:
    """With every bearing NaN (no phone's std can be 0) and the spread gate of heading off,
    the 24-channel batches fill exactly as the 22-channel ones: the heading-off outputs are
    those of the pipeline without it."""
    _, off_tracks, _ = heading_off
    rec = pdr(scene_dir, Recording)
    _, tracks = run(scene_dir[1], rec, heading_bearing=True, heading_max_std_deg=0.0,
                    heading_max_spread_frac=0.5)  # fmt: skip
    assert all(s[1].shape[2] == len(BEARING_PHONE_CHANNELS) for s in rec.seen)
    assert not any(np.isfinite(bearing_from_features(s[1])).any() for s in rec.seen)
    assert same_tracks(tracks, off_tracks)


def test_a_filler_that_rejects_the_bearing_gets_22_channels(scene_dir) -> None:
    inf_on = RejectsBearing(max_gap_s=15.0)
    with pytest.warns(RuntimeWarning, match="bearing channels"):
        _, on = run(scene_dir[1], inf_on, heading_bearing=True)
    _, off = run(scene_dir[1], RejectsBearing(max_gap_s=15.0), heading_bearing=False)
    assert same_tracks(on, off)


def test_pipeline_config_heading_fields_are_checked() -> None:
    with pytest.raises(ValueError):
        PipelineConfig(heading_max_std_deg=-1.0)
    with pytest.raises(ValueError):
        PipelineConfig(heading_sample_s=-0.1)
    assert PipelineConfig().heading_bearing is True  # measured better: docs/heading.md


def test_exit_spells_and_truth_frame(scene_dir) -> None:
    """The out-of-view experiment's truth: spells after an in-view frame, and the people's
    level-frame positions where the ground-truth boxes' feet put them."""
    from trackfuse.experiments.outofview import exit_spells, level_positions
    from trackfuse.heading import track_ground
    from trackfuse.io.datasets import Sequence

    v = np.array([0, 0, 1, 1, 0, 0, 1, 0], bool)
    assert exit_spells(v) == [(4, 6), (7, 8)]
    assert exit_spells(np.zeros(4, bool)) == []
    scene, folder = scene_dir
    seq = Sequence.open(folder)
    cam = seq.camera
    seq.close()
    pos = level_positions(scene)
    f, n = np.nonzero(scene.gt.in_view & (scene.gt.visibility > 0.5))
    tl = scene.gt.tlwh[f, n]
    lay = np.column_stack([tl[:, 0] + tl[:, 2] / 2, tl[:, 1] + tl[:, 3] / 2, tl[:, 2:],
                           np.full(len(f), np.nan)])  # fmt: skip
    d = np.hypot(*(track_ground(lay, cam) - pos[f, n]).T)
    assert len(d) > 100 and np.median(d) < 0.5  # the feet lie about a body radius in front


def test_frames_ahead_of_the_newest_reading_hold_the_last_bearing() -> None:
    """An extension's frames past the newest phone reading (no orientation) keep the window's
    last bearing; a window without a phone gets none."""
    from trackfuse.heading import CameraNorth, HeadingCalibration, HeadingConfig
    from trackfuse.pipeline import _batch_with_bearing

    t = np.arange(6) * 0.1
    ph = np.full((6, N_PHONE), np.nan)
    ph[:4, QUAT] = [1.0, 0.0, 0.0, 0.0]  # readings on the first four frames only
    lay = np.tile([600.0, 300.0, 50.0, 120.0, 8.0], (6, 1))
    mask = np.r_[True, True, np.zeros(4, bool)]
    batch = InfillBatch.pack([(lay, mask, t, ph), (lay, mask, t, ph)], phone_channels=N_PHONE)
    axis = np.array([[0.0, 1.0, 0.0]])  # phone-frame y: bearing 0 under the identity
    cal = HeadingCalibration(["p"], np.array([30.0]), np.array([2.0]), np.array([20.0]), [[]],
                             np.array([[0.0, 0.0, 1.0]]), CameraNorth(None, None, None),
                             HeadingConfig(), axis)  # fmt: skip
    out = _batch_with_bearing(batch, cal, ["p", None])
    b = bearing_from_features(out.phone)
    assert out.phone.shape[2] == len(BEARING_PHONE_CHANNELS)
    np.testing.assert_allclose(b[0], -30.0, atol=1e-9)  # read on 0-3, held on 4-5
    assert np.isnan(b[1]).all()

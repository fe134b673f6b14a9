"""The bearing channels (trackfuse.channels.BEARING_CHANNELS): the phone's calibrated direction
of walking relative to the camera as predictor input, in the PDR filler and in windows."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.channels import BEARING_PHONE_CHANNELS, PHONE_CHANNELS
from trackfuse.geometry import CameraModel, foot_to_ground, ground_to_image
from trackfuse.heading import bearing_features, bearing_from_features, wrap_deg

DT = 0.1


def test_bearing_features_round_trip_and_missing() -> None:
    deg = np.array([[0.0, 90.0, -135.0, np.nan]])
    f = bearing_features(deg)
    assert f.shape == (1, 4, 2)
    np.testing.assert_allclose(f[0, 1], [1.0, 0.0], atol=1e-12)  # 90: to the right, +x
    phone = np.concatenate([np.zeros((1, 4, len(PHONE_CHANNELS))), f], axis=-1)
    back = bearing_from_features(phone)
    np.testing.assert_allclose(back[0, :3], deg[0, :3], atol=1e-9)
    assert np.isnan(back[0, 3])
    assert bearing_from_features(phone[..., :22]) is None  # no bearing columns
    by_name = bearing_from_features(f, ("bearing_sin", "bearing_cos"))
    np.testing.assert_allclose(by_name[0, :3], deg[0, :3], atol=1e-9)
    assert bearing_from_features(f, ("acc_x", "acc_y")) is None
    assert bearing_from_features(None) is None


def _one_box_batch() -> tuple:
    from trackfuse.fill.base import InfillBatch

    cam = CameraModel(800.0, 800.0, 640.0, 360.0, height_m=3.5, pitch_deg=17.0)
    t = np.arange(50) * DT
    truth = np.array([-2.0, 10.0]) + 1.3 * t[:, None] * np.array(
        [np.sin(np.radians(60)), np.cos(np.radians(60))]
    )
    u, v, _ = ground_to_image(truth[:, 0], truth[:, 1], np.zeros(50), cam)
    _, v_head, _ = ground_to_image(truth[:, 0], truth[:, 1], np.full(50, 1.7), cam)
    h = v - v_head
    lay = np.stack([u, v - h / 2, h / 3, h, truth[:, 1]], -1)[None]
    mask = np.zeros((1, 50), bool)
    mask[0, 0] = True
    phone22 = np.full((1, 50, 22), np.nan)
    phone24 = np.concatenate([phone22, bearing_features(np.full((1, 50), 60.0))], axis=-1)
    b22 = InfillBatch(lay, mask, t[None], np.ones((1, 50), bool), phone22)
    b24 = InfillBatch(lay, mask, t[None], np.ones((1, 50), bool), phone24)
    return cam, truth, b22, b24


def test_pdr_fill_reads_the_bearing_columns() -> None:
    from trackfuse.fill.pdr import PhoneBridgeInfiller

    cam, truth, b22, b24 = _one_box_batch()
    pdr = PhoneBridgeInfiller(camera=cam, max_extrapolate_s=10.0)
    held = pdr.fill(b22).layouts
    walked = pdr.fill(b24).layouts
    np.testing.assert_array_equal(walked, pdr.fill_with_heading(b24, np.full((1, 50), 60.0))[0])
    fx, fz, _ = foot_to_ground(walked[0, :, 0], walked[0, :, 1] + walked[0, :, 3] / 2, cam)
    assert np.hypot(fx - truth[:, 0], fz - truth[:, 1]).max() < 0.05
    hx, hz, _ = foot_to_ground(held[0, :, 0], held[0, :, 1] + held[0, :, 3] / 2, cam)
    assert np.hypot(hx - truth[:, 0], hz - truth[:, 1])[-1] > 5.0  # 22 channels: held still


def test_windows_carry_the_calibrated_bearing(tmp_path) -> None:
    """A random-north simulated scene: the windows' bearing follows the true direction of
    walking (the scene's compass north is turned, so the raw compass would be far off)."""
    from dataclasses import replace

    from trackfuse.heading import track_ground
    from trackfuse.predictor.windows import WindowConfig, windows_from_sequence
    from trackfuse.sim import SimConfig
    from trackfuse.sim.scene import simulate_scene, write_scene  # noqa: I001

    base = SimConfig()
    cfg = replace(base, sensors=replace(base.sensors, north_offset_deg=123.0))
    scene = simulate_scene("campus", 5, 400, render=False, config=cfg)
    write_scene(scene, tmp_path / "s", video=False)
    w = windows_from_sequence(tmp_path / "s", WindowConfig(channels=BEARING_PHONE_CHANNELS))
    plain = windows_from_sequence(tmp_path / "s", WindowConfig())
    assert w.channels == BEARING_PHONE_CHANNELS and len(w) == len(plain) > 0
    np.testing.assert_array_equal(w.phone[..., :22], plain.phone)
    cam = w.row_cameras()[0]
    errs = []
    for i in range(len(w)):
        g = track_ground(w.layouts[i], cam)
        d = g[10:] - g[:-10]
        walking = np.hypot(d[:, 0], d[:, 1]) > 0.6
        truth = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
        bear = bearing_from_features(w.phone[i : i + 1])[0][5:-5]
        ok = walking & np.isfinite(bear)
        errs.append(np.abs(wrap_deg(bear[ok] - truth[ok])))
    e = np.concatenate(errs)
    assert len(e) > 200 and np.median(e) < 10.0
    with pytest.raises(ValueError, match="unknown channels"):
        WindowConfig(channels=("bearing_tan",))


def test_predictor_takes_24_channel_batches(tmp_path) -> None:
    """A checkpoint trained without the bearing ignores it in a 24-channel batch; one trained
    with it takes a 22-channel batch with the bearing unknown."""
    import torch

    from trackfuse.predictor.checkpoint import load_checkpoint
    from trackfuse.predictor.infiller import PredictorInfiller
    from trackfuse.predictor.train import TrainConfig, train
    from trackfuse.predictor.windows import Windows, synthetic_windows

    torch.set_num_threads(1)
    w22 = synthetic_windows(4, seed=1, frames=70)
    bear = bearing_features(np.random.default_rng(0).uniform(-180, 180, w22.phone.shape[:2]))
    w24 = Windows(w22.layouts, w22.camera, np.concatenate([w22.phone, bear], -1), w22.times,
                  w22.scene, w22.person, w22.start, w22.scenes, BEARING_PHONE_CHANNELS,
                  w22.image_size)  # fmt: skip
    _, _, b22, b24 = _one_box_batch()
    tiny = {"d_model": 16, "d_ff": 32, "diffusion_steps": 20}
    for w in (w22, w24):
        path = tmp_path / f"m{len(w.channels)}.pt"
        train("ltrajdiff", w, w, model_overrides=tiny, cfg=TrainConfig(epochs=1, batch_size=16),
              out=path, progress=False)  # fmt: skip
        ckpt = load_checkpoint(path)
        a = PredictorInfiller(ckpt, steps=2, seed=0).fill(b22).layouts
        b = PredictorInfiller(ckpt, steps=2, seed=0).fill(b24).layouts
        assert np.isfinite(a[0, 1:, :4]).all()
        if w is w22:
            np.testing.assert_array_equal(a, b)
        else:
            assert not np.array_equal(a, b)  # the bearing is read


@pytest.mark.parametrize(
    ("flag", "kw"),
    [
        ("--no-heading-bearing", {"heading_bearing": False}),
        ("--relink-ghosts", {"relink_ghosts": True}),
    ],
)
def test_track_cli_heading_switches(tmp_path, flag, kw) -> None:
    """`trackfuse track --no-heading-bearing` is `track_sequence(heading_bearing=False)`, and
    `--relink-ghosts` is `track_sequence(relink_ghosts=True)`."""
    from dataclasses import replace

    from trackfuse.cli import main
    from trackfuse.run import track_sequence
    from trackfuse.sim import SimConfig
    from trackfuse.sim.scene import simulate_scene, write_scene

    base = SimConfig()
    cfg = replace(base, sensors=replace(base.sensors, north_offset_deg=-70.0))
    write_scene(simulate_scene("campus", 4, 200, render=False, config=cfg), tmp_path / "s",
                video=False)  # fmt: skip
    args = ["track", str(tmp_path / "s"), "--detector", "file", "--infill", "pdr",
            "--calibrate", "off", "--no-progress", "--out"]  # fmt: skip
    assert main([*args, str(tmp_path / "cli"), flag]) == 0
    track_sequence(tmp_path / "s", tmp_path / "api", detector="file", infill="pdr",
                   calibrate="off", progress=False, **kw)  # fmt: skip
    cli = (tmp_path / "cli" / "tracks.txt").read_text()
    assert cli and cli == (tmp_path / "api" / "tracks.txt").read_text()

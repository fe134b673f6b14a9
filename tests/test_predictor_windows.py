"""Windows and normalisation of the predictor (trackfuse.predictor.windows / normalize)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trackfuse.channels import IMU_CHANNELS, PHONE_CHANNELS
from trackfuse.predictor.normalize import Normalizer, anchor_of
from trackfuse.predictor.windows import (
    WindowConfig,
    Windows,
    cut_windows,
    load_windows,
    split_by_scene,
    subsample_step,
    synthetic_windows,
    windows_from_sequence,
    write_synthetic_sequence,
)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"length": 1}, "outside"),
        ({"stride": 0}, "outside"),
        ({"length": 10, "stride": 11}, "stride"),
        ({"channels": ("acc_x", "nope")}, "unknown channels"),
        ({"channels": ("acc_x", "acc_x")}, "duplicates"),
        ({"min_visibility": 1.5}, "outside"),
    ],
)
def test_window_config_bounds(kwargs: dict, error: str) -> None:
    with pytest.raises(ValueError, match=error):
        WindowConfig(**kwargs)


def test_cut_windows_never_straddles_an_out_of_view_gap() -> None:
    # frames 1..60, then out of view 61..69, then 70..130: two runs
    frames = np.r_[np.arange(1, 61), np.arange(70, 131)]
    starts = cut_windows(frames, None, None, None, None, length=50, stride=10)
    for s in starts:
        assert np.all(np.diff(frames[s : s + 50]) == 1)
    assert [int(frames[s]) for s in starts] == [1, 11, 70, 80]
    assert cut_windows(np.arange(1, 30), None, None, None, None, length=50, stride=10) == []


def test_subsample_step() -> None:
    assert subsample_step(10.0, 10.0) == 1
    assert subsample_step(30.0, 10.0) == 3
    with pytest.raises(ValueError, match="not an integer multiple"):
        subsample_step(25.0, 10.0)
    with pytest.raises(ValueError, match="positive"):
        subsample_step(float("nan"), 10.0)


def test_windows_from_sequence_folder(tmp_path) -> None:
    seq = write_synthetic_sequence(tmp_path / "s10", n_people=3, frames=120, seed=4)
    w = windows_from_sequence(seq, WindowConfig())
    ref = synthetic_windows(3, frames=120, seed=4)
    assert len(w) == len(ref) == 3 * 8  # starts 1, 11, ..., 71 for each of 3 people
    np.testing.assert_allclose(w.layouts, ref.layouts, atol=1e-6)  # gt boxes + depth
    assert w.phone.shape == (24, 50, len(PHONE_CHANNELS))
    np.testing.assert_allclose(w.times[0], np.arange(50) * 0.1, atol=1e-9)
    assert set(w.person.tolist()) == {1, 2, 3}
    np.testing.assert_array_equal(w.camera, ref.camera)


def test_mixed_frame_rates_and_short_sequences(tmp_path) -> None:
    s30 = write_synthetic_sequence(tmp_path / "s30", n_people=2, frames=300, frame_rate_hz=30.0)
    w = windows_from_sequence(s30, WindowConfig())
    np.testing.assert_allclose(np.diff(w.times, axis=1), 0.1, atol=1e-9)  # every 3rd frame
    assert w.start[1] - w.start[0] == 30  # start frames in the sequence's own numbering
    s25 = write_synthetic_sequence(tmp_path / "s25", n_people=2, frames=300, frame_rate_hz=25.0)
    with pytest.warns(UserWarning, match="25 Hz is not an integer multiple.*resampled"):
        w25 = windows_from_sequence(s25, WindowConfig())
    assert len(w25) > 0
    np.testing.assert_allclose(np.diff(w25.times, axis=1), 0.1, atol=1e-9)  # the model's grid
    assert np.isfinite(w25.layouts).all() and np.isfinite(w25.phone).any()
    assert w25.start.max() <= 300  # start frames in the 25-Hz numbering
    short = write_synthetic_sequence(tmp_path / "short", n_people=2, frames=30)
    assert len(windows_from_sequence(short, WindowConfig())) == 0
    with pytest.raises(ValueError, match="no window of 50 frames"):
        load_windows(short, WindowConfig())
    with pytest.warns(UserWarning, match="s25"):  # a mixed-rate data set: each on the grid
        mixed = load_windows(tmp_path, WindowConfig())
    assert len(mixed) == len(w) + len(w25)
    import shutil

    shutil.rmtree(s25)
    both = load_windows(tmp_path, WindowConfig())  # a folder of folders; the short one adds none
    assert len(both) == len(w)
    assert both.scenes == ("s30",)


def test_missing_parts_are_clear_errors(tmp_path) -> None:
    seq = write_synthetic_sequence(tmp_path / "s", n_people=1, frames=60)
    (seq / "gt" / "depth.txt").unlink()
    with pytest.raises(FileNotFoundError, match="depth"):
        windows_from_sequence(seq, WindowConfig())
    with pytest.raises(FileNotFoundError, match="no sequence folders"):
        load_windows(tmp_path / "s" / "gt", WindowConfig())


def test_channel_selection_and_split() -> None:
    w = synthetic_windows(4, seed=0)
    imu = w.select_channels(IMU_CHANNELS)
    assert imu.phone.shape[-1] == 19
    np.testing.assert_array_equal(imu.phone, w.phone[:, :, :19])
    with pytest.raises(KeyError, match="not in these windows"):
        imu.select_channels(("rssi_dbm",))
    both = Windows.concatenate([w, synthetic_windows(2, seed=1)])
    tr, va = split_by_scene(both, 0.5, seed=0)
    assert len(tr) + len(va) == len(both)
    assert not set(tr.scene.tolist()) & set(va.scene.tolist())


def test_groups_are_people_seen_together() -> None:
    w = synthetic_windows(3, seed=0)
    g = w.group
    for gid in np.unique(g):
        assert len(set(w.start[g == gid].tolist())) == 1
        assert (g == gid).sum() == 3


def test_anchor_is_last_seen_box_and_relative_layouts() -> None:
    lay = torch.arange(2 * 4 * 5, dtype=torch.float64).reshape(2, 4, 5)
    mask = torch.tensor([[True, False, True, False], [False, False, False, False]])
    a = anchor_of(lay, mask)
    torch.testing.assert_close(a[0], lay[0, 2])
    assert torch.isnan(a[1]).all()  # no seen frame: no anchor (documented)
    w = synthetic_windows(6, seed=3)
    norm = Normalizer.fit(w, seed=0)
    lay = torch.as_tensor(w.layouts)
    m = torch.zeros(len(w), 50, dtype=torch.bool)
    m[:, 7] = True
    x, anchor = norm.layouts_to_model(lay, m)
    assert torch.all(x[:, 7] == 0)  # the anchor frame is the origin
    shifted, _ = norm.layouts_to_model(lay + torch.tensor([100.0, -50.0, 0, 0, 2.0]), m)
    torch.testing.assert_close(shifted, x)  # translation-invariant in image and depth
    torch.testing.assert_close(norm.layouts_from_model(x, anchor), lay)


def test_normalizer_phone_nan_and_roundtrip() -> None:
    w = synthetic_windows(4, seed=0)
    norm = Normalizer.fit(w)
    ph = torch.as_tensor(w.phone)
    z = norm.phone_to_model(ph)
    assert torch.isfinite(z).all()
    nan_rows = torch.isnan(ph)
    assert nan_rows.any() and torch.all(z[nan_rows] == 0)  # missing -> the training mean
    finite = torch.where(nan_rows, torch.zeros_like(ph), ph)
    assert abs(float(z[~nan_rows].mean())) < 0.2
    back = Normalizer.from_dict(norm.to_dict())
    np.testing.assert_array_equal(back.layout_scale, norm.layout_scale)
    assert back.channels == norm.channels
    with pytest.raises(ValueError, match="trained on 22"):
        norm.phone_to_model(finite[:, :, :19])
    sub = norm.with_channels(("ftm_range_m", "rssi_dbm"))
    assert sub.phone_mean.shape == (2,)
    with pytest.raises(ValueError, match="positive"):
        Normalizer(np.array([1, 1, 1, 1, 0.0]), np.zeros(1), np.ones(1), ("acc_x",))


def test_resample_track_interpolates_in_time_and_keeps_gaps() -> None:
    """25 Hz rows -> a 10 Hz grid: layouts linear in time, grid frames inside an out-of-view
    gap dropped, a grid frame next to a hidden row hidden; nearest rows for the phone."""
    from trackfuse.predictor.windows import resample_track

    frames = np.r_[1:51, 76:101]  # 2 s, a 1-s gap, 1 s
    times = (frames - 1) / 25.0
    lay = np.stack([10 * times, 5 + 0 * times, 20 + times, 40 + 0 * times, 8 - times], axis=1)
    seen = np.ones(len(frames), bool)
    seen[10] = False  # frame 11, t = 0.4 s exactly a grid time; and around it
    k, tg, out, sn, near = resample_track(frames, times, lay, seen, 10.0)
    assert k[0] == 0 and tg[0] == 0.0
    np.testing.assert_allclose(out[:, 0], 10 * tg, atol=1e-9)  # linear in time
    np.testing.assert_allclose(out[:, 4], 8 - tg, atol=1e-9)
    # grid times in the gap (frames 51-75: t in (1.96, 3.0)) are absent; both sides kept
    assert not ((tg > 1.96 + 1e-9) & (tg < 3.0 - 1e-9)).any()
    assert np.isclose(tg, 1.9).any() and np.isclose(tg, 3.0).any()
    assert (np.diff(k)[tg[1:] <= 1.96] == 1).all()  # consecutive within a run
    assert not sn[np.isclose(tg, 0.4)].any()  # on the hidden row itself
    assert sn[np.isclose(tg, 0.5)].all()  # between frames 13 and 14, both seen
    np.testing.assert_allclose(times[near], tg, atol=0.5 / 25 + 1e-9)  # nearest row

"""Phone files and their resampling onto frame times (trackfuse.io.phones)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from trackfuse.channels import IMU_HEADER, QUAT, WIFI_HEADER
from trackfuse.io.phones import (
    ImuTable,
    PhoneStream,
    WifiTable,
    read_imu,
    read_owners,
    read_wifi,
    write_imu,
    write_owners,
    write_wifi,
)

SEED = 7
IMU_HEAD = ",".join(IMU_HEADER) + "\n"
WIFI_HEAD = ",".join(WIFI_HEADER) + "\n"


def _imu_row(t: object, pid: str, fill: str = "1") -> str:
    return f"{t},{pid}," + ",".join([fill] * 19) + "\n"


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------ files
def test_imu_round_trip_with_missing_channels(tmp_path: Path) -> None:
    rng = np.random.default_rng(SEED)
    v = rng.normal(size=(50, 19))
    v[rng.uniform(size=v.shape) < 0.1] = np.nan
    t = np.sort(rng.uniform(0, 5, 50))
    ids = np.array(["a", "phone 2"])[rng.integers(0, 2, 50)]
    imu = ImuTable(t, ids, v)
    write_imu(tmp_path / "imu.csv", imu)
    text = (tmp_path / "imu.csv").read_text()
    assert text.startswith(IMU_HEAD) and ",," in text  # NaN is an empty cell
    back = read_imu(tmp_path / "imu.csv")
    ref = imu.sorted()
    np.testing.assert_array_equal(back.t, ref.t)
    np.testing.assert_array_equal(back.phone_ids, ref.phone_ids)
    np.testing.assert_array_equal(back.values, ref.values)


def test_wifi_round_trip(tmp_path: Path) -> None:
    w = WifiTable(
        [0.0, 0.3, 0.31],
        ["a", "b", "a"],
        [3.5, np.nan, 4.25],
        [0.5, np.nan, 1.0],
        [-40, -60, np.nan],
    )
    write_wifi(tmp_path / "wifi.csv", w)
    assert (tmp_path / "wifi.csv").read_text().splitlines()[2] == "0.3,b,,,-60"
    back = read_wifi(tmp_path / "wifi.csv")
    np.testing.assert_array_equal(back.values, w.values)
    assert back.phone_ids.tolist() == ["a", "b", "a"]


def test_owners_round_trip(tmp_path: Path) -> None:
    write_owners(tmp_path / "owners.csv", {"p2": 5, "p1": 3})
    assert (tmp_path / "owners.csv").read_text() == "phone_id,gt_id\np1,3\np2,5\n"
    assert read_owners(tmp_path / "owners.csv") == {"p1": 3, "p2": 5}


def test_out_of_order_rows_are_sorted(tmp_path: Path) -> None:
    p = _write(
        tmp_path, "imu.csv", IMU_HEAD + _imu_row(0.5, "b") + _imu_row(0.1, "a") + _imu_row(0.2, "b")
    )
    imu = read_imu(p)
    assert imu.t.tolist() == [0.1, 0.2, 0.5] and imu.phone_ids.tolist() == ["a", "b", "b"]


def test_duplicate_timestamps_keep_last(tmp_path: Path) -> None:
    text = IMU_HEAD + _imu_row(0.1, "a", "1") + _imu_row(0.1, "b", "5") + _imu_row(0.1, "a", "2")
    with pytest.warns(UserWarning, match="1 rows repeat a \\(phone_id, t\\) pair; kept the last"):
        imu = read_imu(_write(tmp_path, "imu.csv", text))
    assert imu.phone_ids.tolist() == ["a", "b"]
    np.testing.assert_array_equal(imu.values[:, 0], [2.0, 5.0])


def test_empty_file_with_header(tmp_path: Path) -> None:
    assert len(read_wifi(_write(tmp_path, "wifi.csv", WIFI_HEAD))) == 0
    assert len(read_imu(_write(tmp_path, "imu.csv", IMU_HEAD))) == 0


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("wifi.csv", "", r"wifi.csv:1: missing header row"),
        (
            "wifi.csv",
            "t,phone_id,ftm_range_m,rssi_dbm\n",
            r"wifi.csv:1: header .* \(missing \['ftm_std_m'\]\)",
        ),
        ("wifi.csv", "t,phone_id,ftm_std_m,ftm_range_m,rssi_dbm\n", r"columns in the wrong order"),
        (
            "wifi.csv",
            WIFI_HEAD + "0,a,1,1,-40\n0.1,a,1,1\n",
            r"wifi.csv:3: row has 4 fields, expected 5",
        ),
        ("wifi.csv", WIFI_HEAD + "0,a,1,1,-40\n0.1,a,1,1,-40,9\n", r"wifi.csv:3: row has 6 fields"),
        (
            "wifi.csv",
            WIFI_HEAD + "0,a,1,1,-40\n,a,1,1,-40\n",
            r"wifi.csv:3: field 't' must be a finite time",
        ),
        ("wifi.csv", WIFI_HEAD + "nan,a,1,1,-40\n", r"wifi.csv:2: field 't' must be a finite time"),
        ("wifi.csv", WIFI_HEAD + "inf,a,1,1,-40\n", r"wifi.csv:2: field 't' must be a finite time"),
        (
            "wifi.csv",
            WIFI_HEAD + "0,a,1,1,-40\n1,a,1,x1,-40\n",
            r"wifi.csv:3: field 'ftm_std_m' is not a number: 'x1'",
        ),
        (
            "wifi.csv",
            WIFI_HEAD + "0,a,1,1,-40\n\n1,a,1,1,-inf\n",
            r"wifi.csv:4: field 'rssi_dbm' is infinite",
        ),
        ("wifi.csv", WIFI_HEAD + "0,,1,1,-40\n", r"wifi.csv:2: field 'phone_id' is empty"),
        (
            "imu.csv",
            IMU_HEAD + _imu_row("0.0", "a") + _imu_row("zero", "a"),
            r"imu.csv:3: field 't' is not a number: 'zero'",
        ),
        (
            "owners.csv",
            "phone_id,gt_id\np1,1\np1,2\n",
            r"owners.csv:3: field 'phone_id': 'p1' is listed twice",
        ),
        (
            "owners.csv",
            "phone_id,gt_id\np1,one\n",
            r"owners.csv:2: field 'gt_id' is not an integer",
        ),
        ("owners.csv", "phone,gt\n", r"owners.csv:1: header"),
    ],
)
def test_bad_phone_files(tmp_path: Path, name: str, text: str, message: str) -> None:
    reader = {"wifi.csv": read_wifi, "imu.csv": read_imu, "owners.csv": read_owners}[name]
    with pytest.raises(ValueError, match=message):
        reader(_write(tmp_path, name, text))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: ImuTable([0.0], ["a"], np.zeros((1, 18))),
            r"ImuTable.values must have shape \(1, 19\)",
        ),
        (
            lambda: ImuTable([np.nan], ["a"], np.zeros((1, 19))),
            r"ImuTable.t\[0\] = nan is not finite",
        ),
        (lambda: ImuTable([0.0], ["a,b"], np.zeros((1, 19))), "without commas"),
        (
            lambda: WifiTable([0.0], ["a"], [np.inf], [0.0], [0.0]),
            "WifiTable.ftm_range.* is infinite",
        ),
        (
            lambda: WifiTable([0.0, 1.0], ["a"], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]),
            r"phone_ids must have shape \(2,\)",
        ),
    ],
)
def test_table_validation(build: Callable[[], object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()


# ------------------------------------------------------------------------------ resampling
def _brute_imu_means(t: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Reference: a plain loop over frames (the implementation under test has none)."""
    out = np.full((len(lo), v.shape[1]), np.nan)
    for k in range(len(lo)):
        rows = v[(t >= lo[k]) & (t < hi[k])]
        for c in range(v.shape[1]):
            col = rows[:, c][np.isfinite(rows[:, c])]
            if len(col):
                out[k, c] = col.mean()
    return out


def test_imu_interval_means_match_brute_force() -> None:
    rng = np.random.default_rng(SEED)
    n = 2000
    t = rng.uniform(0, 40, n)
    t = t[(t < 12) | (t > 14)]  # a 2 s dropout
    v = rng.normal(size=(len(t), 19))
    v[:, QUAT] = np.abs(v[:, QUAT])  # w >= 0 already: quats only get renormalised
    v[rng.uniform(size=v.shape) < 0.05] = np.nan
    frames = np.cumsum(rng.uniform(0.05, 0.15, 300))  # irregular frame times
    stream = PhoneStream(ImuTable(t, ["p"] * len(t), v), None)
    s = stream.on_frames(frames, imu_fill_nearest=False)
    mid = (frames[:-1] + frames[1:]) / 2
    lo = np.r_[frames[0] - (mid[0] - frames[0]), mid]
    hi = np.r_[mid, frames[-1] + (frames[-1] - mid[-1])]
    ref = _brute_imu_means(t, v, lo, hi)
    q = ref[:, QUAT]
    ref[:, QUAT] = q / np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(s.imu[:, 0], ref, rtol=1e-12, atol=1e-12, equal_nan=True)
    gap = (frames > 12.2) & (frames < 13.8)
    assert gap.any() and np.isnan(s.imu[gap, 0]).all() and (s.imu_count[gap, 0] == 0).all()
    np.testing.assert_array_equal(
        s.imu_count[:, 0], [((t >= a) & (t < b)).sum() for a, b in zip(lo, hi)]
    )


def test_imu_interval_cap_leaves_samples_between_intervals_out() -> None:
    rng = np.random.default_rng(SEED + 1)
    t = np.sort(rng.uniform(0, 10, 3000))
    v = rng.normal(size=(len(t), 19))
    frames = np.arange(0, 10, 0.5)
    s = PhoneStream(ImuTable(t, ["p"] * len(t), v), None).on_frames(
        frames, frame_interval_s=0.1, imu_fill_nearest=False
    )
    ref = _brute_imu_means(t, v, frames - 0.05, frames + 0.05)
    np.testing.assert_allclose(s.imu[:, 0, :15], ref[:, :15], rtol=1e-12, atol=1e-12)


def test_imu_regular_frames_use_half_interval_edges() -> None:
    # 10 Hz frames; samples at 0.049 (frame 0.0's interval [-0.05, 0.05)) and 0.05 (frame 0.1's)
    t = np.array([0.0, 0.049, 0.05, 0.1])
    v = np.zeros((4, 19))
    v[:, 0] = [1.0, 3.0, 10.0, 20.0]
    s = PhoneStream(ImuTable(t, ["p"] * 4, v), None).on_frames([0.0, 0.1])
    np.testing.assert_allclose(s.imu[:, 0, 0], [2.0, 15.0])
    np.testing.assert_array_equal(s.imu_count[:, 0], [2, 2])


def test_imu_nearest_fallback_within_one_interval() -> None:
    v = np.ones((2, 19))
    v[1, 0] = 5.0
    imu = ImuTable([0.0, 0.36], ["p", "p"], v)
    frames = np.arange(0, 1.0, 0.1)  # 0.0 .. 0.9
    near = PhoneStream(imu, None).on_frames(frames)
    none = PhoneStream(imu, None).on_frames(frames, imu_fill_nearest=False)
    # frame 0.1: sample 0.0 is one interval away -> taken; 0.2: nearest sample 0.36 is 0.16 s
    # away (> 0.1) -> NaN; 0.3 takes 0.36 (0.06 s); 0.4 has 0.36 in its interval [0.35, 0.45);
    # 0.5: 0.14 s -> NaN
    np.testing.assert_array_equal(
        near.imu[:, 0, 0], [1, 1, np.nan, 5, 5, np.nan, np.nan, np.nan, np.nan, np.nan]
    )
    np.testing.assert_array_equal(none.imu[:, 0, 0], [1, np.nan, np.nan, np.nan, 5] + [np.nan] * 5)


def test_quaternion_mean_is_sign_invariant_and_unit() -> None:
    q = np.array([0.9, 0.1, 0.3, 0.3])
    q /= np.linalg.norm(q)
    v = np.zeros((2, 19))
    v[0, QUAT], v[1, QUAT] = q, -q  # the same rotation twice
    s = PhoneStream(ImuTable([0.0, 0.01], ["p", "p"], v), None).on_frames([0.0, 0.1])
    np.testing.assert_allclose(s.imu[0, 0, QUAT], q, atol=1e-12)


def _wifi_stream() -> PhoneStream:
    t = np.array([0.0, 0.3, 0.6, 2.0])
    return PhoneStream(
        None,
        WifiTable(
            t, ["p"] * 4, [1.0, 2.0, 3.0, 10.0], [0.1, 0.2, 0.3, 1.0], [-40, -41, np.nan, -50]
        ),
    )


def test_wifi_hold_reports_age_and_limits_it() -> None:
    frames = np.round(np.arange(0, 3.05, 0.1), 10)
    s = _wifi_stream().on_frames(frames, max_wifi_age_s=0.5)
    i = {round(f, 1): k for k, f in enumerate(frames)}
    assert s.ftm[i[0.2], 0].tolist() == [1.0, 0.1] and s.wifi_age[i[0.2], 0] == pytest.approx(0.2)
    assert s.ftm[i[0.3], 0, 0] == 2.0 and s.wifi_age[i[0.3], 0] == pytest.approx(0.0)
    assert s.ftm[i[1.1], 0, 0] == 3.0 and s.wifi_age[i[1.1], 0] == pytest.approx(0.5)
    assert np.isnan(s.ftm[i[1.2], 0]).all() and np.isnan(s.wifi_age[i[1.2], 0])
    # RSSI is held from its own latest finite reading (0.6 had none)
    assert s.rssi[i[0.7], 0] == -41 and np.isnan(s.rssi[i[0.9], 0])
    assert s.ftm[i[2.4], 0, 0] == 10.0 and np.isnan(s.ftm[i[2.6], 0, 0])
    longer = _wifi_stream().on_frames(frames, max_wifi_age_s=2.0)
    assert longer.ftm[i[1.2], 0, 0] == 3.0 and longer.wifi_age[i[1.2], 0] == pytest.approx(0.6)


def test_wifi_hold_is_causal() -> None:
    s = _wifi_stream().on_frames([-0.1, 0.29])
    assert np.isnan(s.ftm[0, 0, 0])  # nothing before the first reading
    assert s.ftm[1, 0, 0] == 1.0  # 0.3 is still in the future


def test_wifi_linear_interpolation_and_no_extrapolation() -> None:
    frames = np.array([-0.6, -0.4, 0.15, 0.45, 1.3, 1.6, 2.4, 2.6])
    s = _wifi_stream().on_frames(frames, max_wifi_age_s=0.5)
    expected = [np.nan, 1.0, 1.5, 2.5, np.nan, 3.0 + 7 * 1.0 / 1.4, 10.0, np.nan]
    # -0.4: before the first reading, within 0.5 s: held constant (no extrapolation);
    # 1.3: 0.7 s from both 0.6 and 2.0 -> NaN; 1.6: 0.4 s from 2.0 -> interpolated
    np.testing.assert_allclose(s.ftm_linear[:, 0, 0], expected, rtol=1e-12)
    f = s.frame(5, linear=True)
    assert f.wifi_age[0] == 0.0 and f.ftm[0, 0] == pytest.approx(expected[5])


def test_clock_offset_sign_and_per_phone_dict() -> None:
    v = np.zeros((2, 19))
    v[:, 0] = [1.0, 2.0]
    imu = ImuTable([1.0, 1.0], ["a", "b"], v)
    wifi = WifiTable([1.0], ["a"], [5.0], [0.1], [-40.0])
    stream = PhoneStream(imu, wifi)
    frames = np.round(np.arange(0, 3, 0.1), 10)
    k15 = int(np.argmin(np.abs(frames - 1.5)))
    # camera time = phone time + offset: a phone reading at t=1.0 with offset +0.5 lands at 1.5
    s = stream.on_frames(frames, clock_offset={"a": 0.5}, imu_fill_nearest=False)
    assert s.imu[k15, 0, 0] == 1.0 and np.isnan(s.imu[k15, 1, 0])
    assert s.imu[10, 1, 0] == 2.0  # phone b unshifted (missing from the dict: 0)
    assert np.isnan(s.ftm[k15 - 1, 0, 0]) and s.ftm[k15, 0, 0] == 5.0
    s2 = stream.on_frames(frames, clock_offset=-0.5, imu_fill_nearest=False)
    assert s2.imu[5, 0, 0] == 1.0 and s2.imu[5, 1, 0] == 2.0
    assert (
        PhoneStream(imu, wifi, clock_offset=-0.5)
        .on_frames(frames, imu_fill_nearest=False)
        .imu[5, 0, 0]
        == 1.0
    )
    with pytest.warns(UserWarning, match=r"clock_offset names phones without data: \['zz'\]"):
        s3 = stream.on_frames(frames, clock_offset={"zz": 1.0, "a": 0.5}, imu_fill_nearest=False)
    np.testing.assert_array_equal(s3.imu, s.imu)
    with pytest.raises(ValueError, match="clock_offset must be finite"):
        stream.on_frames(frames, clock_offset={"a": np.nan})


def test_series_frame_and_features() -> None:
    rng = np.random.default_rng(SEED)
    imu = ImuTable(np.arange(0, 2, 0.02), ["a", "b"] * 50, rng.normal(size=(100, 19)))
    s = PhoneStream(imu, _wifi_stream().wifi).on_frames(np.arange(0, 2, 0.1))
    assert s.phone_ids.tolist() == ["a", "b", "p"]
    f = s.frame(3)
    assert f.imu.shape == (3, 19) and f.t == pytest.approx(0.3)
    np.testing.assert_array_equal(f.features(), s.features()[3])
    assert s.features().shape == (20, 3, 22)
    assert np.isnan(s.imu[:, 2]).all() and np.isnan(s.ftm[:, :2]).all()


@pytest.mark.parametrize(
    ("times", "message"),
    [
        ([0.0, 0.0], "strictly increasing"),
        ([0.0, np.nan], "finite"),
        ([1.0], "single frame time needs frame_interval_s"),
    ],
)
def test_bad_frame_times(times: list[float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _wifi_stream().on_frames(
            times
        ) if message != "single frame time needs frame_interval_s" else PhoneStream(
            ImuTable([0.0], ["a"], np.zeros((1, 19))), None
        ).on_frames(times)


def test_resampling_is_fast() -> None:
    rng = np.random.default_rng(SEED)
    n, p = 30_000, 3  # 10 minutes of 50 Hz IMU for 3 phones
    t = np.tile(np.arange(n) / 50.0, p) + rng.uniform(0, 0.01, n * p)
    ids = np.repeat([f"p{i}" for i in range(p)], n)
    stream = PhoneStream(ImuTable(t, ids, rng.normal(size=(n * p, 19))), None)
    start = time.perf_counter()
    s = stream.on_frames(np.arange(6000) / 10.0)
    assert time.perf_counter() - start < 2.0
    assert (s.imu_count[1:-1] >= 4).all()

"""The phone dead-reckoning gap filler (trackfuse.fill.pdr) on synthetic walkers: a camera on a
pole, a person walking on the ground plane, boxes projected through the same pinhole, and a
phone whose gyroscope reads the person's turn rate about its own gravity direction."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trackfuse.channels import GRAV, GYR, LIN, N_PHONE
from trackfuse.fill.base import InfillBatch
from trackfuse.fill.classic import LinearInfiller
from trackfuse.fill.pdr import (
    BRIDGE,
    EXTRAPOLATE,
    LINEAR,
    PhoneBridgeInfiller,
    foot_to_ground,
    ground_to_image,
)
from trackfuse.fill.registry import make_infiller
from trackfuse.geometry import CameraModel

CAM = CameraModel(fx=800.0, fy=800.0, cx=640.0, cy=360.0, height_m=3.5, pitch_deg=17.0)
HEIGHT_M, WIDTH_M = 1.7, 0.5


def _walk(times: np.ndarray, turns: list[tuple[float, float, float]], start, heading0, speed):
    """Ground path with turns (t_start, duration, angle rad) at constant speed.

    Returns positions (T, 2) metres and the frame-interval mean yaw rate (T,) rad/s."""

    def theta(t):
        th = np.full_like(t, heading0, dtype=float)
        for t0, dur, ang in turns:
            th += ang * np.clip((t - t0) / dur, 0.0, 1.0)
        return th

    fine = np.arange(times[0] - 1.0, times[-1] + 1.0, 0.001)
    th = theta(fine)
    x = start[0] + np.cumsum(speed * np.cos(th)) * 0.001
    z = start[1] + np.cumsum(speed * np.sin(th)) * 0.001
    pos = np.stack([np.interp(times, fine, x), np.interp(times, fine, z)], -1)
    half = 0.05  # the 10 fps frame interval, halved
    rate = (theta(times + half) - theta(times - half)) / (2 * half)
    return pos, rate


def _boxes(pos: np.ndarray) -> np.ndarray:
    """(T, 2) ground positions -> (T, 5) layouts of an upright person."""
    x, z = pos[:, 0], pos[:, 1]
    u, v_foot, _ = ground_to_image(x, z, np.zeros_like(x), CAM)
    _, v_head, _ = ground_to_image(x, z, np.full_like(x, HEIGHT_M), CAM)
    _, _, zmid = ground_to_image(x, z, np.full_like(x, HEIGHT_M / 2), CAM)
    h = v_foot - v_head
    return np.stack([u, v_foot - h / 2, WIDTH_M * CAM.fx / zmid, h, zmid], -1)


def _phone(rate: np.ndarray, hold: Rotation | None = None, sign: float = 1.0) -> np.ndarray:
    """(T, 22) phone features: gravity up and the yaw rate about it, in a held phone's frame;
    gait channels missing (a flat speed profile)."""
    hold = Rotation.identity() if hold is None else hold
    ph = np.full((len(rate), N_PHONE), np.nan)
    up = np.array([0.0, 0.0, 9.81])
    ph[:, GRAV] = hold.apply(up, inverse=True)
    ph[:, GYR] = sign * hold.apply(np.outer(rate, [0.0, 0.0, 1.0]), inverse=True)
    ph[:, LIN] = np.nan
    return ph


def _batch(lay, mask, times, phone=None, valid=None) -> InfillBatch:
    lay = np.asarray(lay)[None] if np.ndim(lay) == 2 else np.asarray(lay)
    mask = np.asarray(mask)[None] if np.ndim(mask) == 1 else np.asarray(mask)
    times = np.broadcast_to(times, mask.shape).copy()
    valid = np.ones(mask.shape, bool) if valid is None else np.asarray(valid).reshape(mask.shape)
    if phone is not None and np.ndim(phone) == 2:
        phone = phone[None]
    hidden_nan = np.where(mask[..., None], lay, np.nan)  # fillers must not read hidden boxes
    return InfillBatch(hidden_nan, mask, times, valid, phone, (1280.0, 720.0))


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (N, >=4) [cx, cy, w, h] boxes."""
    a0, a1 = a[:, :2] - a[:, 2:4] / 2, a[:, :2] + a[:, 2:4] / 2
    b0, b1 = b[:, :2] - b[:, 2:4] / 2, b[:, :2] + b[:, 2:4] / 2
    inter = np.prod(np.clip(np.minimum(a1, b1) - np.maximum(a0, b0), 0, None), axis=1)
    union = np.prod(a[:, 2:4], 1) + np.prod(b[:, 2:4], 1) - inter
    return np.nan_to_num(inter / union)


def _l_turn(t_turn=4.0, angle=np.pi / 2):
    """A walker crossing the view (+x, 6 m away... 12 m deep), turning by `angle` at t_turn
    while hidden: frames 0..79 at 10 fps, hidden 25..59."""
    times = np.arange(80) / 10.0
    pos, rate = _walk(times, [(t_turn, 0.6, angle)], start=(-4.0, 10.0), heading0=0.0, speed=1.3)
    mask = np.ones(80, bool)
    mask[25:60] = False
    return times, pos, rate, mask


def test_geometry_round_trip() -> None:
    x, z = np.array([-3.0, 0.0, 4.0]), np.array([6.0, 12.0, 25.0])
    u, v, _ = ground_to_image(x, z, np.zeros(3), CAM)
    gx, gz, _ = foot_to_ground(u, v, CAM)
    np.testing.assert_allclose(np.c_[gx, gz], np.c_[x, z], atol=1e-9)
    # Above the horizon: no ground point.
    assert np.isnan(foot_to_ground(np.array([640.0]), np.array([0.0]), CAM)[0]).all()


def test_straight_walker_matches_linear_and_the_truth() -> None:
    times = np.arange(60) / 10.0
    pos, rate = _walk(times, [], start=(-3.0, 12.0), heading0=0.0, speed=1.2)  # across the view
    truth = _boxes(pos)
    mask = np.ones(60, bool)
    mask[15:45] = False
    b = _batch(truth, mask, times, _phone(rate))
    pdr = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0)
    out, spread, method = pdr.fill_with_methods(b)
    lin = LinearInfiller(max_gap_s=10.0).fill(b).layouts
    assert (method[0, 15:45] == BRIDGE).all()
    np.testing.assert_allclose(out[0, 15:45, :4], lin[0, 15:45, :4], atol=2.0)  # pixels
    np.testing.assert_allclose(out[0, 15:45, :4], truth[15:45, :4], atol=0.05)
    np.testing.assert_array_equal(out[0, mask], truth[mask])  # seen frames unchanged


@pytest.mark.parametrize(
    "hold",
    [None, Rotation.from_euler("xyz", [70, 10, 30], degrees=True)],
    ids=["flat", "tilted"],
)
@pytest.mark.parametrize("angle", [np.pi / 2, -np.pi / 2], ids=["left", "right"])
def test_l_turn_behind_a_wall_is_recovered_linear_is_not(hold, angle) -> None:
    times, pos, rate, mask = _l_turn(angle=angle)
    truth = _boxes(pos)
    b = _batch(truth, mask, times, _phone(rate, hold))
    out, _, method = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill_with_methods(b)
    lin = LinearInfiller(max_gap_s=10.0).fill(b).layouts
    gap = ~mask
    assert (method[0, gap] == BRIDGE).all()
    iou_pdr, iou_lin = _iou(out[0, gap], truth[gap]), _iou(lin[0, gap], truth[gap])
    assert (iou_pdr >= 0.5).all() and iou_pdr.mean() > 0.85  # the corner is recovered
    assert (iou_lin >= 0.5).mean() < 0.6  # the straight line cuts it


def test_noisy_boxes_are_averaged_by_the_least_squares_fit() -> None:
    """Detector-like jitter (4 % of the box on the centre, 5 % on the size): the fit over the
    seen frames around the gap still follows the corner."""
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    rng = np.random.default_rng(3)
    noisy = truth.copy()
    noisy[:, :2] += rng.normal(0, 0.04, (80, 2)) * truth[:, 2:4]
    noisy[:, 2:4] *= np.exp(rng.normal(0, 0.05, (80, 2)))
    b = _batch(noisy, mask, times, _phone(rate))
    out, _, method = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill_with_methods(b)
    lin = LinearInfiller(max_gap_s=10.0).fill(b).layouts
    gap = ~mask
    assert (method[0, gap] == BRIDGE).all()
    hit_pdr = (_iou(out[0, gap], truth[gap]) >= 0.5).mean()
    hit_lin = (_iou(lin[0, gap], truth[gap]) >= 0.5).mean()
    assert hit_pdr >= 0.9 and hit_pdr > hit_lin + 0.3


def test_axes_convention_of_the_phone_does_not_matter() -> None:
    """Every vector sensor in another (right-handed) axis order: gyr . up is unchanged."""
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    phone = _phone(rate, Rotation.from_euler("xyz", [20, -35, 60], degrees=True))
    perm = phone.copy()
    for sl in (GRAV, GYR):
        perm[:, sl] = phone[:, sl][:, [1, 2, 0]]
    pdr = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0)
    a = pdr.fill(_batch(truth, mask, times, phone)).layouts
    b = pdr.fill(_batch(truth, mask, times, perm)).layouts
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("how", ["gyro_sign", "gravity_down"])
def test_flipped_yaw_sign_is_calibrated_from_the_camera(how) -> None:
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    phone = _phone(rate, sign=-1.0) if how == "gyro_sign" else _phone(rate)
    if how == "gravity_down":
        phone[:, GRAV] *= -1.0
    b = _batch(truth, mask, times, phone)
    out = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill(b).layouts
    iou = _iou(out[0, ~mask], truth[~mask])
    assert (iou >= 0.5).all()


def test_gyro_in_degrees_falls_back_to_linear() -> None:
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    phone = _phone(rate)
    phone[:, GYR] *= 180.0 / np.pi
    b = _batch(truth, mask, times, phone)
    out, _, method = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill_with_methods(b)
    lin = LinearInfiller(max_gap_s=10.0, extrapolate=True, max_extrapolate_s=3.0).fill(b)
    assert (method[0, ~mask] == LINEAR).all()
    np.testing.assert_allclose(out, lin.layouts, equal_nan=True)


def test_nan_phone_or_no_camera_is_linear() -> None:
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    mask[70:] = False  # a tail too
    lin = LinearInfiller(max_gap_s=10.0, extrapolate=True, max_extrapolate_s=3.0)
    for camera, phone in [
        (CAM, np.full((80, N_PHONE), np.nan)),
        (CAM, None),
        (None, _phone(rate)),
        (CameraModel(800.0, 800.0, 640.0, 360.0), _phone(rate)),  # no height: no ground
    ]:
        b = _batch(truth, mask, times, phone)
        out, spread, method = PhoneBridgeInfiller(camera=camera, max_gap_s=10.0).fill_with_methods(
            b
        )
        np.testing.assert_allclose(out, lin.fill(b).layouts, equal_nan=True)
        assert set(np.unique(method[0, ~mask])) == {LINEAR}
        assert np.isfinite(spread[0, ~mask]).all()


def test_make_infiller_pdr() -> None:
    pdr = make_infiller("pdr", max_gap_s=8.0, camera=CAM)
    assert isinstance(pdr, PhoneBridgeInfiller) and pdr.camera is CAM and pdr.max_gap_s == 8.0
    assert isinstance(make_infiller("PDR"), PhoneBridgeInfiller)  # no camera: linear inside
    with pytest.raises(ValueError, match="pdr"):
        make_infiller("dead-reckoning")


def test_no_seen_frame_gives_nan_and_padding_stays_nan() -> None:
    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    lay = np.stack([truth, truth])
    masks = np.stack([np.zeros(80, bool), mask])
    valid = np.ones((2, 80), bool)
    valid[1, 75:] = False  # padding
    t2 = np.stack([times, np.where(np.arange(80) < 75, times, times[74])])
    b = _batch(lay, masks, t2, np.stack([_phone(rate)] * 2), valid)
    res = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill(b)
    assert np.isnan(res.layouts[0]).all()
    assert np.isnan(res.layouts[1, 75:]).all() and np.isnan(res.spread[1, 75:]).all()
    assert np.isfinite(res.layouts[1, :75]).all()


def test_spread_grows_with_time_from_the_seen_frames() -> None:
    times = np.arange(60) / 10.0
    pos, rate = _walk(times, [], start=(-3.0, 12.0), heading0=0.0, speed=1.2)
    truth = _boxes(pos)
    mask = np.zeros(60, bool)
    mask[:20] = True  # seen, then walks on hidden: the tail is extrapolated
    mask[5:10] = False  # a short bridge in between
    b = _batch(truth, mask, times, _phone(rate))
    res = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0, max_extrapolate_s=3.0)
    out, spread, method = res.fill_with_methods(b)
    assert (spread[0, mask] == 0).all()
    tail = np.arange(20, 50)
    assert (method[0, tail] == EXTRAPOLATE).all()
    assert (np.diff(spread[0, tail, 0]) > 0).all()  # grows since the last seen frame
    assert np.isnan(out[0, 51:]).all()  # beyond max_extrapolate_s
    bridge = spread[0, 5:10, 0]
    assert bridge.argmax() == 2  # a bridge is least certain in its middle
    # The straight walker is extrapolated on its ground line.
    np.testing.assert_allclose(out[0, tail, 0], truth[tail, 0], atol=1.0)


def test_extrapolation_turns_with_a_calibrated_gyro() -> None:
    """A walker turns while seen (calibrates the sign, here flipped), then turns again hidden."""
    times = np.arange(90) / 10.0
    turns = [(1.5, 1.0, np.pi / 2), (5.0, 1.0, -np.pi / 2)]
    pos, rate = _walk(times, turns, start=(-5.0, 8.0), heading0=0.0, speed=1.2)
    truth = _boxes(pos)
    mask = np.zeros(90, bool)
    mask[:45] = True  # hidden from 4.5 s on, 0.5 s before the second turn
    b = _batch(truth, mask, times, _phone(rate, sign=-1.0))
    pdr = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0, max_extrapolate_s=3.0)
    out, _, method = pdr.fill_with_methods(b)
    tail = np.arange(45, 75)
    assert (method[0, tail] == EXTRAPOLATE).all()
    iou_pdr = _iou(out[0, tail], truth[tail])
    straight = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0, max_extrapolate_s=3.0)
    ph = _phone(rate, sign=-1.0)
    ph[45:, GYR] = 0.0  # the same without the hidden turn
    iou_straight = _iou(straight.fill(_batch(truth, mask, times, ph)).layouts[0, tail], truth[tail])
    assert iou_pdr.mean() > iou_straight.mean() + 0.1
    assert (iou_pdr >= 0.5).all()


def test_batched_equals_one_by_one_with_irregular_times() -> None:
    rng = np.random.default_rng(1)
    times = np.cumsum(np.r_[0.0, rng.uniform(0.07, 0.13, 79)])
    cases = []
    for angle, hidden in [(np.pi / 2, (25, 60)), (-np.pi / 3, (30, 50)), (0.0, (10, 40))]:
        pos, rate = _walk(times, [(times[40], 0.6, angle)], (-4.0, 10.0), 0.0, 1.3)
        # interval-mean rates on irregular frames: from the turn profile
        mask = np.ones(80, bool)
        mask[slice(*hidden)] = False
        cases.append((_boxes(pos), mask, _phone(rate)))
    pdr = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0)
    lay = np.stack([c[0] for c in cases])
    masks = np.stack([c[1] for c in cases])
    phones = np.stack([c[2] for c in cases])
    together = pdr.fill(_batch(lay, masks, times, phones))
    for i, (truth, mask, phone) in enumerate(cases):
        alone = pdr.fill(_batch(truth, mask, times, phone))
        np.testing.assert_allclose(together.layouts[i], alone.layouts[0], equal_nan=True)
        np.testing.assert_allclose(together.spread[i], alone.spread[0], equal_nan=True)
        assert (_iou(together.layouts[i, ~mask], truth[~mask]) >= 0.5).all()


def test_phone_missing_inside_the_gap_falls_back() -> None:
    times, pos, rate, mask = _l_turn()
    phone = _phone(rate)
    phone[30:55, GYR] = np.nan  # the phone is silent for most of the gap
    b = _batch(_boxes(pos), mask, times, phone)
    _, _, method = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill_with_methods(b)
    assert (method[0, ~mask] == LINEAR).all()


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ValueError):
        PhoneBridgeInfiller(yaw_gains=(0.0, 1.0))
    with pytest.raises(ValueError):
        PhoneBridgeInfiller(max_gap_s=-1.0)
    with pytest.raises(TypeError):
        PhoneBridgeInfiller(camera="camera.json")  # type: ignore[arg-type]


def test_kalman_fallback_fills_interior_gaps_like_the_kalman_filler() -> None:
    from trackfuse.fill.classic import KalmanInfiller

    times, pos, rate, mask = _l_turn()
    truth = _boxes(pos)
    b = _batch(truth, mask, times, None)  # no phone: every hidden span is the fallback's
    out = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0, fallback="kalman").fill(b).layouts
    ks = KalmanInfiller(max_gap_s=10.0).fill(b).layouts
    inner = np.isfinite(ks[..., :4]).all(axis=2) & ~b.mask
    assert inner.any()
    np.testing.assert_allclose(out[inner], ks[inner])
    lin = PhoneBridgeInfiller(camera=CAM, max_gap_s=10.0).fill(b).layouts
    assert not np.allclose(out[inner], lin[inner])
    with pytest.raises(ValueError, match="fallback"):
        PhoneBridgeInfiller(fallback="spline")


def test_row_nanmedian_is_numpys_nanmedian() -> None:
    """The fast per-row median (the bridge's and the learned matching function's) equals
    np.nanmedian(axis=-1) exactly, all-NaN rows and infinities included, for 2-D and 3-D."""
    import warnings

    from trackfuse.numeric import row_nanmedian

    rng = np.random.default_rng(0)
    for k in range(100):
        shape = (rng.integers(1, 30), rng.integers(1, 50))
        a = rng.normal(size=shape if k % 2 else (rng.integers(1, 4), *shape))
        a[rng.random(a.shape) < rng.random()] = np.nan
        a[rng.random(a.shape) < 0.02] = np.inf
        a[rng.random(a.shape) < 0.02] = -np.inf
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = np.nanmedian(a, axis=-1)
        np.testing.assert_array_equal(row_nanmedian(a), ref)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for a in (np.array([3.0, np.nan, 1.0, 2.0]), np.full(3, np.nan), np.zeros((2, 0)),
                  np.zeros(0)):  # fmt: skip
            np.testing.assert_array_equal(row_nanmedian(a), np.nanmedian(a, axis=-1))

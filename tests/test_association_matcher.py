"""PhoneMatcher on scenes synthesised here: people walking (with stops and turns) on a ground
plane, seen by a pinhole camera, each carrying (or not) a phone that reports FTM range with
noise and outliers and an IMU gait signal in a random orientation."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from trackfuse.association.matcher import MatcherConfig, PhoneMatcher, phone_frame_from_arrays
from trackfuse.geometry import CameraModel
from trackfuse.types import PhoneFrame, State

CAM = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, height_m=3.0, pitch_deg=8.0)
FPS = 10.0
G = 9.80665


@dataclass
class Scene:
    t: np.ndarray  # (T,)
    layouts: np.ndarray  # (N, T, 5)
    visible: np.ndarray  # (N, T) bool
    phone_of: dict[int, str]  # person index -> phone id (people without phones absent)
    imu: np.ndarray  # (N, T, 19) phone signals per person (NaN for people without phones)
    ftm: np.ndarray  # (N, T, 2)
    rssi: np.ndarray  # (N, T)
    age: np.ndarray  # (N, T)

    def phone_frame(self, k: int) -> PhoneFrame:
        people = sorted(self.phone_of)
        return PhoneFrame(
            self.t[k],
            [self.phone_of[i] for i in people],
            self.imu[people, k],
            self.ftm[people, k],
            self.rssi[people, k],
            self.age[people, k],
        )


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w, x, y, z)."""
    w = np.sqrt(np.maximum(0.0, 1.0 + r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2])) / 2.0
    x = np.sqrt(np.maximum(0.0, 1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2])) / 2.0
    y = np.sqrt(np.maximum(0.0, 1.0 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2])) / 2.0
    z = np.sqrt(np.maximum(0.0, 1.0 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2])) / 2.0
    x = np.copysign(x, r[..., 2, 1] - r[..., 1, 2])
    y = np.copysign(y, r[..., 0, 2] - r[..., 2, 0])
    z = np.copysign(z, r[..., 1, 0] - r[..., 0, 1])
    return np.stack([w, x, y, z], -1)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def walk_paths(
    n: int, t: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground paths (x right, z forward; metres) with walking segments, stops and turns.

    Returns positions (N, T, 2), headings (N, T) radians and walking flags (N, T)."""
    dt = t[1] - t[0]
    pos = np.zeros((n, len(t), 2))
    head = np.zeros((n, len(t)))
    walking = np.zeros((n, len(t)), dtype=bool)
    for i in range(n):
        p = np.array([rng.uniform(-6, 6), rng.uniform(7, 24)])
        psi = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(1.0, 1.6)
        k = 0
        while k < len(t):
            seg = int(rng.uniform(2.0, 6.0) / dt)
            walk = rng.random() > 0.3
            omega = rng.choice([0.0, 0.0, 0.6, -0.6])
            for kk in range(k, min(k + seg, len(t))):
                centre = np.array([0.0, 15.0])
                if walk and np.linalg.norm(p - centre) > 8.0:  # steer back into the scene
                    want = np.arctan2(*(centre - p)[::-1])
                    psi += np.clip(np.angle(np.exp(1j * (want - psi))), -0.8 * dt, 0.8 * dt) * 2
                elif walk:
                    psi += omega * dt
                if walk:
                    p = p + speed * dt * np.array([np.cos(psi), np.sin(psi)])
                pos[i, kk], head[i, kk], walking[i, kk] = p, psi, walk
            k += seg
    return pos, head, walking


def synth_scene(
    n_people: int = 6,
    seconds: float = 40.0,
    seed: int = 0,
    n_phones: int | None = None,
    ftm_noise_m: float = 1.0,
    clock_offset_s: float = 0.0,
    outlier_frac: float = 0.05,
) -> Scene:
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FPS)) / FPS
    n_phones = n_people if n_phones is None else n_phones
    # phones sample the same paths, shifted by their clock offset (phone time = camera + off)
    t_fine = np.arange(int((seconds + 2) * FPS)) / FPS - 1.0
    pos_f, head_f, walk_f = walk_paths(n_people, t_fine, rng)
    cam_idx = np.arange(len(t)) + int(round(1.0 * FPS))
    ph_idx = np.clip(cam_idx + int(round(clock_offset_s * FPS)), 0, len(t_fine) - 1)

    pos = pos_f[:, cam_idx]
    th = np.deg2rad(CAM.pitch_deg)
    # body centre 0.9 m above the ground: level frame y (down) = height - 0.9
    y_lvl = CAM.height_m - 0.9

    def camera_frame(p: np.ndarray) -> np.ndarray:
        x, z = p[..., 0], p[..., 1]
        yc = np.cos(th) * y_lvl - np.sin(th) * z
        zc = np.sin(th) * y_lvl + np.cos(th) * z
        return np.stack([x, np.broadcast_to(yc, x.shape), zc], -1)

    pc = camera_frame(pos)
    u = CAM.fx * pc[..., 0] / pc[..., 2] + CAM.cx
    v = CAM.fy * pc[..., 1] / pc[..., 2] + CAM.cy
    depth = pc[..., 2] * (1 + 0.03 * rng.normal(size=u.shape))
    layouts = np.stack([u, v, 0.45 * CAM.fx / pc[..., 2], 1.75 * CAM.fy / pc[..., 2], depth], -1)
    visible = (u > 0) & (u < 1280) & (pc[..., 2] > 1.0)

    # phone-side truth at phone-clock times
    pr = np.linalg.norm(camera_frame(pos_f[:, ph_idx]), axis=-1)  # (N, T)
    n_t = len(t)
    ftm = np.full((n_people, n_t, 2), np.nan)
    age = np.full((n_people, n_t), np.nan)
    rssi = np.full((n_people, n_t), np.nan)
    imu = np.full((n_people, n_t, 19), np.nan)
    phone_of: dict[int, str] = {}
    for i in range(n_phones):
        phone_of[i] = f"phone{i:02d}"
        # Wi-Fi at ~3 Hz, held between readings
        last = -1
        meas = np.nan
        std = np.nan
        rs = np.nan
        for k in range(n_t):
            if k == 0 or rng.random() < 0.3:
                last = k
                err = rng.normal(0, ftm_noise_m)
                if rng.random() < outlier_frac:
                    err += rng.uniform(3, 12)  # non-line-of-sight
                meas = pr[i, k] + err
                std = ftm_noise_m * rng.uniform(0.6, 1.4)
                rs = -40 - 20 * np.log10(pr[i, k]) + rng.normal(0, 4)
            ftm[i, k] = meas, std
            rssi[i, k] = rs
            age[i, k] = (k - last) / FPS
        # IMU: phone held in a random, fixed orientation relative to the body
        r0 = random_rotation(rng)
        psi = head_f[i, ph_idx]
        r_pw = _rot_z(psi) @ r0  # phone -> world (z up)
        w = walk_f[i, ph_idx]
        f_step = rng.uniform(1.6, 2.1)
        phase = 2 * np.pi * f_step * t_fine[ph_idx]
        amp = rng.uniform(1.5, 3.0)
        lin_w = np.zeros((n_t, 3))
        fwd = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], -1)
        lin_w += (w * amp * np.sin(phase))[:, None] * np.array([0.0, 0.0, 1.0])
        lin_w += (w * 0.4 * amp * np.sin(phase / 2))[:, None] * fwd
        lin_w += rng.normal(0, 0.15, size=lin_w.shape)
        yaw_rate = np.gradient(np.unwrap(psi), 1 / FPS)
        gyr_w = np.zeros((n_t, 3))
        gyr_w[:, 2] = yaw_rate
        gyr_w += rng.normal(0, 0.05, size=gyr_w.shape)
        to_phone = np.transpose(r_pw, (0, 2, 1))
        lin = np.einsum("tij,tj->ti", to_phone, lin_w)
        grav = np.einsum("tij,j->ti", to_phone, np.array([0.0, 0.0, G]))
        gyr = np.einsum("tij,tj->ti", to_phone, gyr_w)
        imu[i, :, 0:3] = lin + grav
        imu[i, :, 3:6] = gyr
        imu[i, :, 6:9] = np.einsum("tij,j->ti", to_phone, np.array([0.0, 20.0, -40.0]))
        imu[i, :, 9:12] = grav
        imu[i, :, 12:15] = lin
        imu[i, :, 15:19] = _quat_from_matrix(r_pw)
    return Scene(t, layouts, visible, phone_of, imu, ftm, rssi, age)


def run_gt_tracks(
    scene: Scene, config: MatcherConfig, camera: CameraModel | None = CAM
) -> tuple[float, int, PhoneMatcher]:
    """Feed perfect tracks (person index + 1 = track id) and return IDP and matched count."""
    m = PhoneMatcher(config, camera=camera, image_size=(1280, 720), frame_rate=FPS)
    correct = total = 0
    for k in range(len(scene.t)):
        alive = np.flatnonzero(scene.visible[:, k])
        ids = alive + 1
        out = m.update(
            scene.t[k], ids, scene.layouts[alive, k], np.zeros(len(ids), int), scene.phone_frame(k)
        )
        for tid, pid in out.items():
            total += 1
            correct += scene.phone_of.get(tid - 1) == pid
    return correct / max(total, 1), total, m


def test_idp_on_six_walkers():
    scene = synth_scene(n_people=6, seconds=40, seed=1)
    idp, total, _ = run_gt_tracks(scene, MatcherConfig(window_frames=10))
    assert total > 0.7 * scene.visible.sum()  # most track-frames get a phone
    assert idp >= 0.95


def test_evidence_memory_beats_per_window_decisions():
    # ViTag's plain per-window Hungarian (no memory, no hysteresis, no unmatched cost) against
    # the decaying evidence, on short windows where one window says little
    scene = synth_scene(n_people=8, seconds=30, seed=2, ftm_noise_m=2.0)
    vitag = MatcherConfig(
        window_frames=3, evidence_half_life_s=0.0, accept_score=0.0, hysteresis=0.0
    )
    idp_window, n_window, _ = run_gt_tracks(scene, vitag)
    idp_memory, n_memory, _ = run_gt_tracks(scene, MatcherConfig(window_frames=3))
    assert n_memory >= 0.8 * n_window  # comparable coverage
    assert idp_memory >= idp_window + 0.05
    assert idp_memory >= 0.9


def test_clock_offset_half_second_keeps_identities():
    scene = synth_scene(n_people=6, seconds=40, seed=3, clock_offset_s=0.5)
    idp, _, _ = run_gt_tracks(scene, MatcherConfig(window_frames=10))
    assert idp >= 0.9


def test_passers_by_without_phones_stay_unmatched_mostly():
    # 8 people, 4 phones: the 4 passers-by must not steal phones
    scene = synth_scene(n_people=8, seconds=40, seed=4, n_phones=4)
    idp, total, _ = run_gt_tracks(scene, MatcherConfig(window_frames=10))
    assert idp >= 0.9
    owners_frames = scene.visible[:4].sum()
    assert total <= owners_frames * 1.05  # no (or few) phones given to passers-by


def test_phone_that_never_reports_gets_no_track():
    scene = synth_scene(n_people=4, seconds=20, seed=5)
    scene.ftm[2] = np.nan
    scene.imu[2] = np.nan
    scene.rssi[2] = np.nan
    _, _, m = run_gt_tracks(scene, MatcherConfig(window_frames=10))
    assert "phone02" not in m.assignment.values()
    assert m.evidence(3, "phone02") == 0.0


def test_nan_and_negative_ftm_are_no_evidence_not_a_match():
    scene = synth_scene(n_people=4, seconds=20, seed=6)
    bad = np.random.default_rng(0).random(scene.ftm.shape[:2]) < 0.3
    scene.ftm[bad, 0] = np.where(np.random.default_rng(1).random(bad.sum()) < 0.5, np.nan, -3.0)
    idp, total, _ = run_gt_tracks(scene, MatcherConfig(window_frames=10))
    assert total > 0 and idp >= 0.9


def test_hidden_person_keeps_phone_and_reidentifies_after_long_gap():
    """The mechanism at a low evidence threshold (the default `reid_score` 20 waits longer
    than these 3 s: tests/test_association_hook.py)."""
    scene = synth_scene(n_people=4, seconds=40, seed=7)
    scene.visible[:] = True
    m = PhoneMatcher(
        MatcherConfig(window_frames=10, reid_score=3.0), camera=CAM, image_size=(1280, 720),
        frame_rate=FPS,
    )  # fmt: skip
    gap = (150, 300)  # person 0 hidden for 15 s (longer than any track buffer)
    new_id = 100
    reid: dict[int, int] = {}
    for k in range(len(scene.t)):
        people = [i for i in range(4) if not (i == 0 and gap[0] <= k < gap[1])]
        ids = [(new_id if (i == 0 and k >= gap[1]) else i + 1) for i in people]
        ids = [reid.get(x, x) for x in ids]
        out = m.update(scene.t[k], ids, scene.layouts[people, k], None, scene.phone_frame(k))
        if k == gap[0] - 1:
            assert out.get(1) == "phone00"
        if gap[0] <= k < gap[1]:
            assert "phone00" not in out.values()  # the phone's person is hidden: no track
            assert m.last_owner("phone00") == 1
        if gap[1] <= k < gap[1] + 30 and new_id not in reid:
            reid.update(m.reidentify_ids([new_id], [1]))
    assert reid == {new_id: 1}
    assert m.assignment.get(1) == "phone00"


def test_reidentify_refuses_without_evidence():
    scene = synth_scene(n_people=3, seconds=10, seed=8)
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    for k in range(50):
        m.update(scene.t[k], [1, 2, 3], scene.layouts[:, k], None, scene.phone_frame(k))
    # new track 9 with no evidence at all; lost track 1 has a phone
    assert m.reidentify_ids([9], [1]) == {}
    assert m.reidentify_ids([], [1]) == {}


def test_one_phone_per_track_and_states_gate_evidence():
    scene = synth_scene(n_people=5, seconds=20, seed=9)
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    for k in range(len(scene.t)):
        states = np.zeros(5, int)
        states[4] = State.OCCLUDED  # never observed: layout is a guess, gives no evidence
        out = m.update(
            scene.t[k], np.arange(1, 6), scene.layouts[:, k], states, scene.phone_frame(k)
        )
        assert len(set(out.values())) == len(out)
    assert m.evidence(5, "phone04") == 0.0
    assert 5 not in m.assignment


def test_phones_appear_and_disappear():
    scene = synth_scene(n_people=4, seconds=30, seed=10)
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    correct = total = 0
    for k in range(len(scene.t)):
        frame = scene.phone_frame(k)
        keep = np.ones(len(frame), bool)
        if 100 <= k < 200:
            keep[1] = False  # phone01 goes silent for 10 s
        if k < 50:
            keep[3] = False  # phone03 joins late
        out = m.update(scene.t[k], np.arange(1, 5), scene.layouts[:, k], None, frame[keep])
        for tid, pid in out.items():
            total += 1
            correct += pid == f"phone{tid - 1:02d}"
    assert correct / total >= 0.95
    assert m.assignment.get(2) == "phone01" and m.assignment.get(4) == "phone03"


def test_no_phones_and_no_tracks():
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    assert m.update(0.0, [], np.zeros((0, 5)), None, None) == {}
    assert m.update(0.1, [1], [[640, 360, 50, 100, 10.0]], None, PhoneFrame.empty(0.1)) == {}
    assert m.update(0.2, [], np.zeros((0, 5)), None, PhoneFrame.empty(0.2)) == {}


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"track_ids": [1, 2], "layouts": np.zeros((1, 5))}, ValueError),
        ({"track_ids": [1, 1], "layouts": np.ones((2, 5))}, ValueError),
        ({"track_ids": [1], "layouts": np.ones((1, 4))}, ValueError),
        ({"track_ids": [1], "layouts": np.ones((1, 5)), "states": [0, 0]}, ValueError),
        ({"track_ids": [1], "layouts": np.ones((1, 5)), "phones": {"a": 1}}, TypeError),
    ],
)
def test_update_rejects_bad_input(kwargs, error):
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    with pytest.raises(error):
        m.update(0.0, **kwargs)


def test_time_must_increase():
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    m.update(1.0, [], np.zeros((0, 5)))
    with pytest.raises(ValueError, match="increase"):
        m.update(1.0, [], np.zeros((0, 5)))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("window_frames", 0),
        ("accept_score", -1.0),
        ("gate_cost", 0.0),
        ("weight_rssi", -0.1),
        ("weight_learned", -1.0),
        ("null_learned", 0.0),
        ("birth_range_sigmas", 0.0),
        ("gate_min_frames", 0),
        ("competition", 1.5),
        ("nlos_excess_m", -0.5),
        ("nlos_bias_m", float("nan")),
    ],
)
def test_config_bounds(field, value):
    with pytest.raises(ValueError, match=field):
        MatcherConfig(**{field: value})


def test_duplicate_phone_ids_are_merged_with_warning():
    imu = np.ones((3, 19))
    ftm = np.array([[10.0, 1.0], [12.0, 1.0], [5.0, 0.5]])
    with pytest.warns(UserWarning, match="duplicate phone ids"):
        f = phone_frame_from_arrays(1.0, ["a", "a", "b"], imu, ftm, [np.nan, -50.0, -60.0])
    assert f.ids.tolist() == ["a", "b"]
    np.testing.assert_allclose(f.ftm[0], [11.0, 1.0])
    np.testing.assert_allclose(f.rssi, [-50.0, -60.0])
    with pytest.raises(ValueError, match="unique"):
        PhoneFrame(1.0, ["a", "a"], imu[:2], ftm[:2], [0.0, 0.0])


def test_no_camera_falls_back_with_one_warning():
    import trackfuse.geometry as geo

    geo._warned_default = False
    with pytest.warns(UserWarning, match="default camera"):
        m = PhoneMatcher(MatcherConfig(), camera=None, image_size=(1280, 720), frame_rate=FPS)
    assert m.camera.fx == 1280 and m.camera.cx == 640 and m.camera.cy == 360
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PhoneMatcher(MatcherConfig(), camera=None, image_size=(1280, 720), frame_rate=FPS)
    # and it still matches on a synthetic scene (depth gives range; intrinsics only the angle)
    scene = synth_scene(n_people=4, seconds=20, seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        idp, total, _ = run_gt_tracks(scene, MatcherConfig(), camera=None)
    assert total > 0 and idp >= 0.9


def _twin_scene(seed: int) -> Scene:
    """Person 0 carries phone00; person 1 walks person 0's path 12 % further from the camera
    (1-3 m in range, identical motion), so only the range tells them apart, and weakly."""
    scene = synth_scene(n_people=2, seconds=30, seed=seed, n_phones=1)
    scene.layouts[1] = scene.layouts[0]
    scene.layouts[1, :, 0] += 150.0
    scene.layouts[1, :, 4] *= 1.12
    scene.visible[:] = True
    return scene


def test_competition_explains_away_a_lookalike():
    scene = _twin_scene(12)
    ev = {}
    for comp in (0.0, 0.8):
        _, _, m = run_gt_tracks(scene, MatcherConfig(competition=comp))
        ev[comp] = (m.evidence(1, "phone00"), m.evidence(2, "phone00"))
        assert m.assignment.get(1) == "phone00"
    assert ev[0.8][1] < ev[0.0][1]  # the lookalike gains less with competition
    assert ev[0.8][0] - ev[0.8][1] > ev[0.0][0] - ev[0.0][1]


def test_hidden_owner_keeps_its_phone_from_a_lookalike():
    # the lookalike (6 % further, same motion) shows up only while the owner is hidden: with
    # no rival in view it gains evidence, but the hidden owner's claim holds the phone
    scene = synth_scene(n_people=2, seconds=30, seed=13, n_phones=1)
    scene.layouts[1] = scene.layouts[0]
    scene.layouts[1, :, 0] += 150.0
    scene.layouts[1, :, 4] *= 1.06
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    stolen = 0
    for k in range(len(scene.t)):
        people = [0] if k < 150 else ([1] if k < 200 else [0, 1])  # owner hidden for 5 s
        out = m.update(scene.t[k], np.array(people) + 1, scene.layouts[people, k], None,
                       scene.phone_frame(k))  # fmt: skip
        if k == 149:
            assert out == {1: "phone00"}
        if 150 <= k < 200:
            stolen += out.get(2) == "phone00"
        if k == 199:  # enough to take a free phone: only the claim stops it
            assert m.evidence(2, "phone00") > m.config.accept_score
    assert stolen == 0
    assert m.assignment == {1: "phone00"}  # back under its id, it has its phone again


def test_gate_releases_a_phone_when_the_track_jumps_to_someone_far_away():
    # a tracker identity swap onto a person 8 m further: the phone must leave within ~1 s
    # (the window's mean loss crosses gate_cost), not wait for the evidence to decay
    scene = synth_scene(n_people=1, seconds=20, seed=14)
    scene.visible[:] = True
    m = PhoneMatcher(MatcherConfig(), camera=CAM, image_size=(1280, 720), frame_rate=FPS)
    released_at = None
    for k in range(len(scene.t)):
        lay = scene.layouts[:, k].copy()
        if k >= 100:
            lay[:, 4] += 8.0
        out = m.update(scene.t[k], [1], lay, None, scene.phone_frame(k))
        if k == 99:
            assert out == {1: "phone00"}
        if k >= 100 and released_at is None and not out:
            released_at = k
    assert released_at is not None and released_at - 100 <= 10

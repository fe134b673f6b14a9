"""association.phone_paths: one hidden owner path per phone, offsets, abstention, cuts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trackfuse.association import phone_paths as pp
from trackfuse.association.offline import PhoneTables
from trackfuse.geometry import CameraModel
from trackfuse.types import State, Track

CAM = CameraModel.default(1000, 600)  # boxes at the principal point: range == depth


def track(tid: int, frames: np.ndarray, depth: np.ndarray) -> Track:
    n = len(frames)
    lay = np.stack([np.full(n, 500.0), np.full(n, 300.0), np.full(n, 40.0),
                    np.full(n, 100.0), depth], -1)  # fmt: skip
    return Track(tid, frames, lay, np.ones(n), np.full(n, int(State.OBSERVED)), np.zeros(n))


def tables(fps: float, n_frames: int, ranges: dict[str, np.ndarray]) -> PhoneTables:
    p = len(ranges)
    ftm = np.full((p, n_frames, 2), np.nan)
    for j, r in enumerate(ranges.values()):
        ftm[j, :, 0] = r
        ftm[j, :, 1] = 0.5
    return PhoneTables(list(ranges), np.arange(n_frames) / fps, np.full((p, n_frames, 19), np.nan),
                       ftm, np.full((p, n_frames), np.nan), np.zeros((p, n_frames)))  # fmt: skip


def people(fps: float, seconds: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three people's true ranges (3, F): walking towards, away, and across at 8 m."""
    t = np.arange(int(seconds * fps)) / fps
    r = np.stack([14.0 - 0.3 * t, 4.0 + 0.35 * t, 8.0 + 0.5 * np.sin(t / 3)])
    rng = np.random.default_rng(seed)
    return t, r, rng.normal(0.0, 1.0, r.shape)


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_phone_goes_to_its_owner_with_its_offset(fps: float) -> None:
    t, r, noise = people(fps, 30.0)
    f = np.arange(1, len(t) + 1)
    trs = [track(i + 1, f, r[i] * np.exp(0.03 * noise[i])) for i in range(3)]
    rng = np.random.default_rng(1)
    # phone of person 0, 2 m long (uncalibrated) with white noise
    ph = tables(fps, len(t), {"p0": r[0] + 2.0 + rng.normal(0, 0.3, len(t))})
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps)
    assert abs(post.offset_m[0] - 2.0) < 0.4
    got = pp.assign_from_posteriors(trs, post, frame_rate=fps)
    assert got == {1: "p0"}
    assert post.track_scores()[0, 0] > 0.9


def test_offset_beyond_3m_is_recovered() -> None:
    """A phone 3.5 m long (the harsh end of uncalibrated Android RTT) lies inside the default
    offset grid (to 4 m): its offset is estimated and its owner found."""
    fps = 10.0
    t, r, noise = people(fps, 30.0)
    f = np.arange(1, len(t) + 1)
    trs = [track(i + 1, f, r[i] * np.exp(0.03 * noise[i])) for i in range(3)]
    rng = np.random.default_rng(2)
    ph = tables(fps, len(t), {"p0": r[0] + 3.5 + rng.normal(0, 0.3, len(t))})
    assert pp.PathConfig().offset_range_m[1] >= 4.0
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps)
    assert abs(post.offset_m[0] - 3.5) < 0.4
    assert pp.assign_from_posteriors(trs, post, frame_rate=fps) == {1: "p0"}


def test_walking_pair_abstains() -> None:
    """Physics alone (learned_weight 0) on a noiseless phone: neither of the pair leads."""
    fps = 10.0
    t, r, noise = people(fps, 30.0)
    f = np.arange(1, len(t) + 1)
    # two people walking side by side: the same range
    trs = [track(1, f, r[0] * np.exp(0.03 * noise[0])), track(2, f, r[0] * np.exp(0.03 * noise[1]))]
    ph = tables(fps, len(t), {"p0": r[0] + 1.0})
    cfg = pp.PathConfig(learned_weight=0.0)
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps, config=cfg)
    sc = post.track_scores()[:, 0]
    assert abs(sc[0] - sc[1]) < 0.4 and sc.max() < 0.75
    assert pp.assign_from_posteriors(trs, post, cfg, frame_rate=fps, accept=0.8) == {}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_walking_pair_unlabelled_at_the_defaults(seed: int) -> None:
    """With the learned term (the default) and a phone with white FTM noise, a walking pair
    at one range gets no window label and neither track reaches the track-wide accept."""
    fps = 10.0
    t, r, noise = people(fps, 30.0, seed=seed)
    f = np.arange(1, len(t) + 1)
    trs = [track(1, f, r[0] * np.exp(0.03 * noise[0])), track(2, f, r[0] * np.exp(0.03 * noise[1]))]
    rng = np.random.default_rng(100 + seed)
    ph = tables(fps, len(t), {"p0": r[0] + 1.0 + rng.normal(0.0, 0.3, len(t))})
    cfg = pp.PathConfig()
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps, config=cfg)
    assert post.track_scores()[:, 0].max() < cfg.accept
    labelled = pp.label_windows(trs, post, cfg.window_accept, cfg.window_track_accept)
    assert all(not tr.phone_id and (tr.phones is None or not np.any(tr.phones != ""))
               for tr in labelled)  # fmt: skip


def test_fragments_of_one_person_share_the_phone() -> None:
    fps = 10.0
    t, r, noise = people(fps, 40.0)
    n = len(t)
    a, b = np.arange(1, 151), np.arange(201, n + 1)  # the owner lost for 5 s
    trs = [track(1, a, r[0, a - 1]), track(2, b, r[0, b - 1]),
           track(3, np.arange(1, n + 1), r[1])]  # fmt: skip
    ph = tables(fps, n, {"p0": r[0] + 0.2})
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps)
    got = pp.assign_from_posteriors(trs, post, frame_rate=fps)
    assert got == {1: "p0", 2: "p0"}


def test_swap_inside_a_track_is_cut() -> None:
    fps = 10.0
    t, r, _ = people(fps, 40.0)
    n = len(t)
    f = np.arange(1, n + 1)
    half = n // 2
    # the tracker swapped persons 0 and 1 halfway: track 1 = 0 then 1, track 2 = 1 then 0
    d1 = np.r_[r[0, :half], r[1, half:]]
    d2 = np.r_[r[1, :half], r[0, half:]]
    trs = [track(1, f, d1), track(2, f, d2)]
    ph = tables(fps, n, {"p0": r[0] + 1.5})
    post = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps)
    cuts = pp.split_points(post, accept=0.8, min_windows=3)
    assert set(cuts) == {1, 2}
    for rows in cuts.values():
        assert len(rows) == 1 and abs(rows[0] - half) <= fps  # within a window
    pieces = pp.split_tracks(trs, cuts, next_id=10)
    assert sorted(p.id for p in pieces) == [1, 2, 10, 11]
    post2 = pp.phone_posteriors(pieces, ph, CAM, frame_rate=fps)
    got = pp.assign_from_posteriors(pieces, post2, frame_rate=fps)
    by_id = {p.id: p for p in pieces}
    owner = {tid for tid, ph_id in got.items() if ph_id == "p0"}
    # the owner's two pieces: track 1's first half and track 2's second half
    assert owner == {1, 11}
    assert by_id[11].frames[0] > half - fps


def test_no_phones_or_no_tracks() -> None:
    t, r, _ = people(10.0, 5.0)
    f = np.arange(1, len(t) + 1)
    empty = tables(10.0, len(t), {})
    post = pp.phone_posteriors([track(1, f, r[0])], empty, CAM, frame_rate=10.0)
    assert pp.assign_from_posteriors([track(1, f, r[0])], post) == {}
    post = pp.phone_posteriors([], tables(10.0, len(t), {"p": r[0]}), CAM, frame_rate=10.0)
    assert post.post.shape[2] == 1 and pp.assign_from_posteriors([], post) == {}


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="offset_range_m"):
        pp.PathConfig(offset_range_m=(3.0, 1.0))
    with pytest.raises(ValueError, match="accept"):
        pp.PathConfig(accept=1.5)


def test_pipeline_offline_method_is_checked() -> None:
    from trackfuse.pipeline import PipelineConfig

    assert PipelineConfig().offline_method == "hybrid"
    with pytest.raises(ValueError, match="offline_method"):
        PipelineConfig(offline_method="greedy")


def test_learned_term_is_used() -> None:
    """learned_weight > 0 (the default, 3) adds association.learned_match's evidence
    (shipped weights); 0 leaves it out."""
    fps = 10.0
    t, r, noise = people(fps, 20.0)
    f = np.arange(1, len(t) + 1)
    trs = [track(i + 1, f, r[i] * np.exp(0.03 * noise[i])) for i in range(3)]
    ph = tables(fps, len(t), {"p0": r[0] + 0.5})
    assert pp.PathConfig().learned_weight == 3.0
    a = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps, config=pp.PathConfig(learned_weight=0.0))
    b = pp.phone_posteriors(trs, ph, CAM, frame_rate=fps)
    assert not np.allclose(a.log_evidence, b.log_evidence)
    assert pp.assign_from_posteriors(trs, b, frame_rate=fps) == {1: "p0"}


def test_join_veto_is_bounded_and_on_by_default() -> None:
    assert pp.PathConfig().join_veto == 0.2
    with pytest.raises(ValueError, match="join_veto"):
        pp.PathConfig(join_veto=1.5)


def _jittered(fps: float, seconds: float, speed: float, jitter: float, seed: int) -> np.ndarray:
    """(1, F, 2) ground positions of one person walking at `speed` m/s along x, each frame
    jittered by `jitter` m per axis (a far person's monocular ground position)."""
    t = np.arange(int(seconds * fps)) / fps
    rng = np.random.default_rng(seed)
    xy = np.stack([speed * t, np.full_like(t, 20.0)], -1) + rng.normal(0, jitter, (len(t), 2))
    return xy[None]


def test_smoothed_positions_estimate_the_jitter() -> None:
    pos = _jittered(30.0, 20.0, 0.0, 0.4, seed=3)
    pos[0, 100:130] = np.nan  # an unobserved stretch stays unobserved
    sm, noise = pp._smoothed_positions(pos, 30)
    assert noise.shape == (1,) and 0.32 < noise[0] < 0.48
    assert np.isnan(sm[0, 100:130]).all() and np.isfinite(sm[0, 200:500]).all()
    assert np.nanstd(sm[0, 200:500, 0]) < 0.4 * np.nanstd(pos[0, 200:500, 0])


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_standing_far_person_keeps_its_standing_phone(fps: float) -> None:
    """Jitter of 0.4 m per frame makes a standing person 'walk' at the raw 1 s baseline; with
    the smoothed, noise-aware speed (`motion_smooth`, `speed_noise_aware`) a standing phone
    fits the standing person, and still not a walking one."""
    n = int(30 * fps)
    times = np.arange(n) / fps
    p_p = np.full((1, n), 0.03)  # the phone's moving probability: standing
    p_turn = np.full((1, n), np.nan)
    edges = pp._window_edges(n, fps, 1.0)
    stand = _jittered(fps, 30.0, 0.0, 0.4, seed=1)
    walk = _jittered(fps, 30.0, 1.3, 0.4, seed=2)
    pos = np.concatenate([stand, walk])
    raw = pp._motion_llr(pos, times, p_p, p_turn, fps, edges, pp.PathConfig(turn_weight=0.0))
    cfg = pp.PathConfig(turn_weight=0.0, motion_smooth=True, speed_noise_aware=True,
                        motion_window_s=2.0)  # fmt: skip
    new = pp._motion_llr(pos, times, p_p, p_turn, fps, edges, cfg)
    plain = pp._motion_llr(pos, times, p_p, p_turn, fps, edges,
                           pp.PathConfig(turn_weight=0.0, motion_window_s=2.0))  # fmt: skip
    assert raw.shape == new.shape == (2, 1, len(edges) - 1)
    gap = new[0].sum() - new[1].sum()
    # raw: the standing person is hardly told from the walking one; the longer baseline
    # alone tells them apart less well than with the smoothing
    assert raw[0].sum() - raw[1].sum() < 0.5 * gap
    assert plain[0].sum() - plain[1].sum() < gap / 1.25
    assert new[0].sum() > new[1].sum() + 10.0
    assert new[0].sum() > raw[0].sum()


def test_window_labels_follow_a_swap_inside_a_track() -> None:
    """The tracker swapped two people two thirds of the way in (no cut). With window labels
    the phone is on track 1 up to the swap and off after it; the track-wide rule (mean
    posterior 0.8) gives it to neither track; without the track gate track 2's last third
    carries it too."""
    fps = 10.0
    t, r, _ = people(fps, 45.0)
    n = len(t)
    f = np.arange(1, n + 1)
    cut = 2 * n // 3
    trs = [track(1, f, np.r_[r[0, :cut], r[1, cut:]]), track(2, f, np.r_[r[1, :cut], r[0, cut:]])]
    post = pp.phone_posteriors(trs, tables(fps, n, {"p0": r[0] + 1.5}), CAM, frame_rate=fps)
    assert pp.assign_from_posteriors(trs, post, frame_rate=fps) == {}
    owner = np.r_[np.ones(cut, bool), np.zeros(n - cut, bool)]  # track 1 is person 0 first
    for gate in (0.5, 0.0):
        out = {x.id: x for x in pp.label_windows(trs, post, accept=0.9, track_accept=gate)}
        on_a, on_b = out[1].phone_rows() == "p0", out[2].phone_rows() == "p0"
        assert not (on_a & on_b).any()  # one phone, one track per window
        right = (on_a & owner).sum() + (on_b & ~owner).sum()
        assert right >= 0.95 * (on_a.sum() + on_b.sum())  # right where it labels
        assert (on_a & owner).sum() >= 0.8 * cut and out[1].phones is not None
        assert on_b.any() == (gate == 0.0)  # track 2 leans the other way: gated off


def three_people_one_phone(fps: float = 10.0) -> tuple[list[Track], pp.PhonePosterior, int]:
    """Three people 30 s, phone p1 on person 1 (2 m offset): (tracks, posterior, frames)."""
    t, r, noise = people(fps, 30.0)
    n = len(t)
    f = np.arange(1, n + 1)
    trs = [track(i + 1, f, r[i] + 0.1 * noise[i]) for i in range(3)]
    post = pp.phone_posteriors(trs, tables(fps, n, {"p1": r[1] + 2.0}), CAM, frame_rate=fps)
    return trs, post, n


def test_window_labels_uniform_track_and_bounds() -> None:
    fps = 10.0
    trs, post, n = three_people_one_phone(fps)
    post.post[0, :, 1] = 1.0  # track 2 sure everywhere
    post.post[0, :, [0, 2, 3]] = 0.0
    whole = [replace(x, phone_id="p1") if x.id == 2 else x for x in trs]  # track-wide rule's
    out = {x.id: x for x in pp.label_windows(whole, post, accept=0.9)}
    assert out[2].phone_id == "p1" and out[2].phones is None  # uniform: no per-frame array
    assert out[1].phone_id is None and (out[1].phone_rows() == "").all()
    # the track-wide phone_id is kept; the frames say where the phone is
    bare = {x.id: x for x in pp.label_windows(trs, post, accept=0.9)}
    assert bare[2].phone_id is None and (bare[2].phone_rows() == "p1").all()
    with pytest.raises(ValueError, match="accept"):
        pp.label_windows(trs, post, accept=0.5)
    assert pp.PathConfig().label_windows and pp.PathConfig().window_accept > 0.5


def test_window_labels_need_the_track_to_lean_to_the_phone() -> None:
    """A short confident stretch on a track the phone's path mostly avoids is not labelled
    with `track_accept` 0.5, and is with 0."""
    fps = 10.0
    trs, post, n = three_people_one_phone(fps)
    post.post[0] = 0.0
    post.post[0, :, 1] = 1.0  # the phone is on track 2 ...
    post.post[0, :3, 1], post.post[0, :3, 0] = 0.0, 1.0  # ... but on track 1 for 3 windows
    lean = {x.id: x for x in pp.label_windows(trs, post, accept=0.9, track_accept=0.5)}
    assert (lean[1].phone_rows() == "").all() and (lean[2].phone_rows() != "").sum() > 0.8 * n
    loose = {x.id: x for x in pp.label_windows(trs, post, accept=0.9, track_accept=0.0)}
    assert (loose[1].phone_rows() == "p1").sum() == 3 * fps

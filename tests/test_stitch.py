"""Offline motion stitching (trackfuse.stitch) and its use in Pipeline.finish."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.fill.classic import LinearInfiller
from trackfuse.pipeline import Pipeline, PipelineConfig
from trackfuse.stitch import MotionStitchConfig, chains, motion_links
from trackfuse.tracker import Tracker
from trackfuse.types import Detections, Source, State, Track

FPS = 10.0
TIMES = np.arange(400) / FPS


def _walk(
    tid: int,
    frames: range,
    x0: float,
    vx: float,
    *,
    y0: float = 200.0,
    vy: float = 0.0,
    h: float = 100.0,
    phone: str | None = None,
) -> Track:
    """A detected walker: foot point (x0 + vx t, y0 + vy t) pixels at t = (frame - 1) / FPS."""
    f = np.asarray(list(frames), np.int64)
    t = (f - 1) / FPS
    cx, bottom = x0 + vx * t, y0 + vy * t
    lay = np.c_[
        cx, bottom - h / 2, np.full(len(f), h / 2.5), np.full(len(f), h), np.full(len(f), np.nan)
    ]
    n = len(f)
    return Track(
        tid, f, lay, np.full(n, 0.9), np.full(n, State.OBSERVED), np.full(n, Source.DETECTED),
        phone_id=phone,
    )  # fmt: skip


def test_a_walker_hidden_longer_than_the_buffer_is_linked() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0)  # 50 px/s, height 100 px: 0.5 heights/s
    b = _walk(2, range(71, 101), 100.0, 50.0)  # 4 s later, where a would be
    assert motion_links([a, b], TIMES) == [(0, 1)]
    # the same start 2.5 box heights off the straight line: no link
    off = _walk(2, range(71, 101), 100.0, 50.0, y0=450.0)
    assert motion_links([a, off], TIMES) == []
    # a start before the end, and a gap longer than max_gap_s: no link
    early = _walk(2, range(25, 50), 100.0, 50.0)
    assert motion_links([a, early], TIMES) == []
    late = _walk(2, range(200, 230), 100.0, 50.0)
    assert motion_links([a, late], TIMES, MotionStitchConfig(max_gap_s=10.0)) == []


def test_crossing_pairs_are_assigned_jointly() -> None:
    # two people walk towards each other, both hidden for 3 s around the crossing
    a = _walk(1, range(1, 31), 100.0, 60.0)
    b = _walk(2, range(1, 31), 600.0, -60.0, y0=260.0)
    # after the gap: a continues right (x = 100 + 60 * 6 = 460), b continues left (240)
    a2 = _walk(3, range(61, 91), 100.0, 60.0)
    b2 = _walk(4, range(61, 91), 600.0, -60.0, y0=260.0)
    links = motion_links([a, b, b2, a2], TIMES)
    assert sorted(links) == [(0, 3), (1, 2)]
    assert chains(links, 4) == [[0, 3], [1, 2]]


def test_different_phones_are_never_linked_and_one_phone_may_be() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0, phone="p1")
    assert motion_links([a, _walk(2, range(71, 101), 100.0, 50.0, phone="p2")], TIMES) == []
    assert motion_links([a, _walk(2, range(71, 101), 100.0, 50.0, phone="p1")], TIMES) == [(0, 1)]
    assert motion_links([a, _walk(2, range(71, 101), 100.0, 50.0)], TIMES) == [(0, 1)]


def test_implausible_size_change_is_not_linked() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0)
    big = _walk(2, range(71, 101), 100.0, 50.0, h=180.0)
    assert motion_links([a, big], TIMES) == []


def test_taken_target_and_crowds() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0)
    b = _walk(2, range(71, 101), 140.0, 50.0)  # 0.4 heights off the prediction
    assert motion_links([a, b], TIMES) == [(0, 1)]
    # someone else stands exactly where a should be when b appears: the spot is taken
    other = _walk(3, range(1, 120), 450.0, 0.0)  # there all along: no start of its own
    assert motion_links([a, b, other], TIMES) == []
    loose = MotionStitchConfig(free_target=False, crowd_ratio=0.0)
    assert motion_links([a, b, other], TIMES, loose) == [(0, 1)]
    # a neighbour 0.3 heights from a's end: the 0.4-height error is too coarse for that crowd
    buddy = _walk(4, range(1, 40), 100.0 + 50.0 * 2.9 + 30.0, 0.0)
    assert (0, 1) not in motion_links([a, b, buddy], TIMES)
    assert (0, 1) in motion_links([a, b, buddy], TIMES, MotionStitchConfig(crowd_ratio=0.0))
    # an exact continuation passes the crowd test even beside the neighbour
    exact = _walk(2, range(71, 101), 100.0, 50.0)
    assert (0, 1) in motion_links([a, exact, buddy], TIMES)


def test_short_fragments_are_not_linked() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0)
    blip = _walk(2, range(71, 73), 100.0, 50.0)  # two observations
    assert motion_links([a, blip], TIMES) == []
    assert motion_links([a, blip], TIMES, MotionStitchConfig(min_observed=2)) == [(0, 1)]


def test_ambiguity_drops_a_link_with_a_close_rival() -> None:
    a = _walk(1, range(1, 31), 100.0, 50.0)
    b = _walk(2, range(71, 101), 100.0, 50.0)
    c = _walk(3, range(72, 101), 100.0, 50.0, y0=215.0)  # almost as good a continuation
    cfg = MotionStitchConfig(free_target=False, crowd_ratio=0.0)
    assert len(motion_links([a, b, c], TIMES, cfg)) == 1
    strict = MotionStitchConfig(free_target=False, crowd_ratio=0.0, ambiguity=0.5)
    assert motion_links([a, b, c], TIMES, strict) == []


@pytest.mark.parametrize(
    "bad",
    [{"max_gap_s": -1.0}, {"vel_sigma": float("nan")}, {"min_observed": 0},
     {"pos_sigma": 0.0, "vel_sigma": 0.0}, {"crowd_ratio": True}],
)  # fmt: skip
def test_config_is_checked(bad: dict) -> None:
    with pytest.raises(ValueError, match="MotionStitchConfig"):
        MotionStitchConfig(**bad)


# ----------------------------------------------------------------------------- pipeline
def _run(hidden: range, *, stitch: bool, fill_max: float = 6.0) -> list[Track]:
    tracker = Tracker(image_size=(1280.0, 480.0), frame_rate=FPS)
    cfg = PipelineConfig(
        lag_frames=0,
        stitch_by_motion=stitch,
        motion_stitch=MotionStitchConfig(fill_max_gap_s=fill_max),
    )
    pipe = Pipeline(None, tracker, None, LinearInfiller(max_gap_s=10.0), config=cfg)
    for k in range(1, 121):
        t = (k - 1) / FPS
        if k in hidden:
            pipe.step(Detections.empty(), None, t)
        else:
            x = 50.0 + 6.0 * k
            pipe.step(Detections(np.array([[x, 100.0, x + 40.0, 200.0]]), np.array([0.9])), None, t)
    return pipe.finish()


def test_finish_joins_a_fragment_by_motion_and_fills_the_gap() -> None:
    hidden = range(21, 66)  # 4.5 s: longer than the tracker's 2 s buffer
    apart = _run(hidden, stitch=False)
    assert len(apart) == 2
    joined = _run(hidden, stitch=True)
    assert len(joined) == 1
    tr = joined[0]
    assert tr.id == min(t.id for t in apart)
    np.testing.assert_array_equal(tr.frames, np.arange(1, 121))
    gap = (tr.frames >= 21) & (tr.frames < 66)
    assert (tr.sources[gap] == Source.PREDICTED).all()
    # the filled boxes lie on the walker's line
    x = 50.0 + 6.0 * tr.frames[gap] + 20.0
    np.testing.assert_allclose(tr.layouts[gap, 0], x, atol=6.0)


def test_a_long_joined_gap_without_a_phone_keeps_the_id_and_stays_empty() -> None:
    hidden = range(21, 66)
    tr = _run(hidden, stitch=True, fill_max=3.0)
    assert len(tr) == 1
    assert not np.isin(np.arange(21, 66), tr[0].frames).any()


def test_candidate_pairs_match_a_brute_force_search() -> None:
    from trackfuse.stitch import candidate_pairs, track_ends

    rng = np.random.default_rng(0)
    tracks = []
    for k in range(60):
        f0 = int(rng.integers(1, 300))
        n = int(rng.integers(2, 40))
        tracks.append(
            _walk(
                k + 1,
                range(f0, f0 + n),
                rng.uniform(0, 1000),
                rng.normal(0, 40),
                y0=rng.uniform(150, 400),
                h=rng.uniform(60, 140),
                phone=[None, "p1", "p2"][k % 3],
            )  # fmt: skip
        )
    cfg = MotionStitchConfig()
    e = track_ends(tracks, TIMES, cfg, start=False)
    s = track_ends(tracks, TIMES, cfg, start=True)
    ii, jj, cost = candidate_pairs(e, s, cfg, [t.phone_id for t in tracks])
    got = {(int(i), int(j)): c for i, j, c in zip(ii, jj, cost)}
    want = {}
    for i, a in enumerate(tracks):
        for j, b in enumerate(tracks):
            dt = s.t[j] - e.t[i]
            if i == j or not (e.ok[i] and s.ok[j]) or not 0 < dt <= cfg.max_gap_s:
                continue
            if s.frame[j] <= e.frame[i] or (a.phone_id and b.phone_id and a.phone_id != b.phone_id):
                continue
            if (
                abs(np.log(s.height[j] / e.height[i]))
                > cfg.max_log_height + cfg.log_height_per_s * dt
            ):
                continue
            pred = e.pos[i] + 0.5 * (e.vel[i] + s.vel[j]) * dt
            err = np.linalg.norm(pred - s.pos[j]) / np.sqrt(e.height[i] * s.height[j])
            want[(i, j)] = err / (cfg.pos_sigma + cfg.vel_sigma * dt)
    assert len(want) > 20 and set(got) == set(want)
    np.testing.assert_allclose([got[k] for k in want], list(want.values()), rtol=1e-12)


def test_one_good_link_beats_two_poor_ones() -> None:
    # end a fits start y very well; a-x and b-y would be two poor links. Leaving an end or a
    # start unlinked costs max_cost / 2, so the solver keeps the one good link.
    from trackfuse.stitch import _assign_pairs

    ii, jj = np.array([0, 0, 1]), np.array([2, 3, 3])
    assert _assign_pairs(ii, jj, np.array([0.9, 0.1, 0.9]), 4, 0.5) == [(0, 3)]
    assert _assign_pairs(ii, jj, np.array([0.3, 0.1, 0.3]), 4, 0.5) == [(0, 2), (1, 3)]

"""Cost terms: units, robustness, and 'no reading = no evidence'."""

from __future__ import annotations

import numpy as np
import pytest

from trackfuse.association.costs import (
    TermCost,
    combine_costs,
    motion_cost,
    range_bias_cost,
    range_cost,
    robust_loss,
    rssi_cost,
    turn_cost,
)


def test_range_cost_prefers_the_right_phone_and_matches_a_loop():
    rng = np.random.default_rng(0)
    track = np.stack([np.linspace(8, 12, 10), np.linspace(20, 18, 10), np.full(10, 14.0)])
    ftm = track + rng.normal(0, 0.8, track.shape)
    std = np.full_like(ftm, 1.0)
    c = range_cost(track, ftm, std)
    assert c.cost.shape == (3, 3) and np.all(c.count == 10)
    assert np.all(np.argmin(c.cost, axis=1) == [0, 1, 2])
    # against a plain loop over pairs and frames
    for i in range(3):
        for j in range(3):
            var = 1.0 + (0.05 * track[i]) ** 2 + 0.3**2
            d = ftm[j] - track[i]
            sig = np.sqrt(np.where(d > 0, var + 1.5**2, var))  # FTM long: blocked sight
            want = np.mean(np.log1p((d / sig / 2.0) ** 2))
            assert c.cost[i, j] == pytest.approx(want, rel=1e-12)


def test_missing_nan_and_negative_ftm_give_no_evidence():
    track = np.full((1, 6), 10.0)
    ftm = np.array([[np.nan] * 6, [-1.0] * 6, [10.0, np.nan, -2.0, 10.0, np.nan, 10.0]])
    c = range_cost(track, ftm, None)
    assert np.isnan(c.cost[0, 0]) and c.count[0, 0] == 0  # a phone that never reports
    assert np.isnan(c.cost[0, 1]) and c.count[0, 1] == 0  # negative ranges
    assert c.count[0, 2] == 3 and c.cost[0, 2] == pytest.approx(0.0)
    # unseen track frames are no evidence either
    c2 = range_cost(np.array([[np.nan, 10.0]]), np.array([[3.0, 10.0]]))
    assert c2.count[0, 0] == 1 and c2.cost[0, 0] == pytest.approx(0.0)


def test_range_cost_is_robust_to_an_nlos_outlier():
    track = np.full((1, 10), 10.0)
    good_with_outlier = np.full(10, 10.0)
    good_with_outlier[3] = 40.0  # one non-line-of-sight reading 30 m long
    biased = np.full(10, 14.0)  # another person 4 m further away
    c = range_cost(track, np.stack([good_with_outlier, biased]), np.ones((2, 10)))
    assert c.cost[0, 0] < c.cost[0, 1]
    # the squared loss would get this wrong
    z = (track - np.stack([good_with_outlier, biased])) / 1.2
    assert (z[0] ** 2).mean() > (z[1] ** 2).mean()


def test_stale_and_uncertain_readings_weigh_less():
    track = np.full((1, 4), 10.0)
    ftm = np.full((1, 4), 13.0)
    fresh = range_cost(track, ftm, np.ones((1, 4)), np.zeros((1, 4))).cost[0, 0]
    stale = range_cost(track, ftm, np.ones((1, 4)), np.full((1, 4), 2.0)).cost[0, 0]
    vague = range_cost(track, ftm, np.full((1, 4), 4.0)).cost[0, 0]
    assert stale < fresh and vague < fresh
    # a missing or non-positive std falls back to the default
    np.testing.assert_allclose(
        range_cost(track, ftm, np.array([[np.nan, 0.0, -1.0, 1.0]])).cost,
        range_cost(track, ftm, np.ones((1, 4))).cost,
    )


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="ftm_range"):
        range_cost(np.zeros((2, 5)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="TermCost"):
        TermCost(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        combine_costs({"range": TermCost(np.zeros((1, 2)), np.ones((1, 2))),
                       "rssi": TermCost(np.zeros((2, 2)), np.ones((2, 2)))})  # fmt: skip
    with pytest.raises(KeyError, match="nonsense"):
        combine_costs({"nonsense": TermCost(np.zeros((1, 1)), np.ones((1, 1)))})


def test_motion_cost_starts_and_stops():
    walk_then_stop = np.r_[np.full(10, 1.3), np.full(10, 0.0)]
    gait_same = np.r_[np.full(10, 2.0), np.full(10, 0.2)]
    gait_always = np.full(20, 2.0)
    gait_never = np.full(20, 0.15)
    c = motion_cost(walk_then_stop[None], np.stack([gait_same, gait_always, gait_never]))
    assert c.cost[0, 0] < 0.05
    assert c.cost[0, 0] < c.cost[0, 1] and c.cost[0, 0] < c.cost[0, 2]
    nan_gait = np.full((1, 20), np.nan)
    assert motion_cost(walk_then_stop[None], nan_gait).count[0, 0] == 0


def test_turn_cost_uses_only_moving_frames_and_wraps():
    track_turn = np.array([[0.5, 0.5, 3.1, 3.1]])
    speed = np.array([[1.2, 1.2, 1.2, 0.1]])
    phone = np.array([[0.5, 0.5, -3.1, 0.0], [-0.5, -0.5, 0.0, 3.1]])
    c = turn_cost(track_turn, phone, speed)
    assert c.count[0, 0] == 3  # the slow frame has no heading
    assert c.cost[0, 0] < 0.01  # 3.1 and -3.1 are 0.08 rad apart
    assert c.cost[0, 1] > 1.0


def test_rssi_cost_ignores_the_phone_offset_and_follows_range_changes():
    r = np.linspace(5, 25, 12)[None]
    rssi_same = -30 - 20 * np.log10(r[0])
    c = rssi_cost(r, np.stack([rssi_same, rssi_same - 17.0, rssi_same[::-1]]))
    assert c.cost[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert c.cost[0, 1] == pytest.approx(0.0, abs=1e-12)  # P0 offset removed
    assert c.cost[0, 2] > 0.2
    few = np.full(12, np.nan)
    few[:2] = -50.0
    assert rssi_cost(r, few[None]).count[0, 0] == 0  # < min_frames shared frames


def test_combine_costs_weighs_by_evidence():
    rng_term = TermCost(np.array([[0.2, 2.0, np.nan]]), np.array([[10.0, 10.0, 0.0]]))
    mot_term = TermCost(np.array([[0.1, 0.1, np.nan]]), np.array([[10.0, 10.0, 0.0]]))
    c = combine_costs({"range": rng_term, "motion": mot_term},
                      {"range": 1.0, "motion": 0.5}, {"range": 1.0, "motion": 1.0})  # fmt: skip
    assert c.cost[0, 0] == pytest.approx((10 * 0.2 + 5 * 0.1) / 15)
    assert c.evidence[0, 0] == pytest.approx(15.0)
    assert c.score[0, 0] == pytest.approx(10 * 0.8 + 5 * 0.9)
    assert c.score[0, 1] < 0 < c.score[0, 0]
    assert np.isnan(c.cost[0, 2]) and c.score[0, 2] == 0.0  # no evidence: neutral, not perfect
    with pytest.raises(ValueError):
        combine_costs({})


def test_robust_loss_grows_slowly():
    assert robust_loss(0.0) == 0.0
    assert robust_loss(20.0) < 5.0 and robust_loss(1.0) == pytest.approx(np.log1p(0.25))


def test_range_cost_tolerates_long_ftm_more_than_short():
    track = np.full((1, 5), 10.0)
    long_ = range_cost(track, np.full((1, 5), 12.0)).cost[0, 0]  # blocked line of sight
    short = range_cost(track, np.full((1, 5), 8.0)).cost[0, 0]  # physically implausible
    assert long_ < short


def test_range_bias_cost_catches_a_consistent_offset():
    rng = np.random.default_rng(3)
    t = 50
    track = np.linspace(10, 16, t)[None]
    noise = rng.normal(0, 1.0, t)
    readings = np.repeat(np.arange(t // 3 + 1), 3)[:t]  # held readings: ~3 frames each
    held = lambda x: x[readings * 3]  # noqa: E731
    right = held(track[0] + noise)
    short = held(track[0] - 1.5 + noise)  # someone 1.5 m further away than the phone
    long_ = held(track[0] + 1.5 + noise)  # the owner behind an obstacle (NLOS)
    c = range_bias_cost(track, np.stack([right, short, long_]), np.ones((3, t)))
    assert c.cost[0, 0] < 0.3 and c.cost[0, 2] < 0.3
    assert c.cost[0, 1] > 1.5
    # the per-frame loss separates the same pairs much less
    per_frame = range_cost(track, np.stack([right, short]), np.ones((2, t))).cost[0]
    assert per_frame[1] - per_frame[0] < c.cost[0, 1] - c.cost[0, 0]
    # one reading held over the whole window is not enough
    one = range_bias_cost(track, np.full((1, t), 5.0))
    assert one.count[0, 0] == 0 and np.isnan(one.cost[0, 0])

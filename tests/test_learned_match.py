"""The small learned matching function: features, weights files, the matcher protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest

from trackfuse.association import learned_match as LM
from trackfuse.association.costs import TermCost
from trackfuse.association.matcher import LearnedCost, MatcherConfig, PhoneMatcher
from trackfuse.geometry import CameraModel
from trackfuse.types import PhoneFrame, Source, State, Track

FPS = 10.0
CAM = CameraModel(fx=640.0, fy=640.0, cx=320.0, cy=240.0)


def _scene(seconds: float = 20.0, seed: int = 0, offset: float = 0.0):
    """Two walkers seen by the camera: the owner walks away (8 -> 8 + 1.2 t m), the
    impostor walks towards the camera from 14 m, crossing the owner's range half-way; one
    phone (the owner's) with FTM readings at 2 Hz, 0.3 m noise, plus `offset`."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * FPS)) / FPS
    r_own = 8.0 + 0.3 * t
    r_imp = 14.0 - 0.3 * t
    # readings every 0.5 s, held on the frames in between
    rt = np.floor(t * 2.0) / 2.0
    ftm = 8.0 + 0.3 * rt + rng.normal(0, 0.3, len(t))[np.searchsorted(t, rt)] + offset
    return t, np.stack([r_own, r_imp]), ftm[None]


def _series(t, tr, ftm, lag: int = 10) -> LM.PairSeries:
    n, f = tr.shape
    # boxes at the principal point: range == depth; positions walk along the optical axis
    pos = np.stack([np.zeros_like(tr), tr], -1)
    imu = np.full((ftm.shape[0], f, 19), np.nan)
    return LM.pair_series(t, tr, pos, imu, ftm, lag)


@pytest.fixture(scope="module")
def shipped() -> LM.LearnedMatch:
    return LM.LearnedMatch.load()


def test_shipped_weights_are_small(shipped):
    assert LM.WEIGHTS_PATH.stat().st_size < 16_000
    assert 0 < shipped.n_parameters <= 2000
    assert shipped.meta["trained_on"]["real_tune"]  # provenance travels with the file


def test_true_pair_scores_above_a_range_shifted_impostor(shipped):
    t, tr, ftm = _scene()
    s = _series(t, tr, ftm)
    nwin = round(shipped.window_s * FPS)
    owner, impostor = [], []
    for a in range(0, len(t) - nwin + 1, nwin):
        llr, ok = shipped.pair_llr(s.window(slice(a, a + nwin)))
        assert ok.all()
        owner.append(llr[0, 0])
        impostor.append(llr[1, 0])
    assert np.mean(owner) > 0.0
    assert np.mean(owner) > np.mean(impostor) + 1.0
    total = shipped.series_scores(s)
    assert total[0, 0] > total[1, 0]


def test_offset_free_features_ignore_a_constant_ftm_offset():
    t, tr, ftm = _scene(seconds=6.0)
    f0, ok0 = LM.window_features(_series(t, tr, ftm))
    f1, ok1 = LM.window_features(_series(t, tr, ftm + 2.0))
    assert (ok0 == ok1).all() and ok0.all()
    free = [LM.FEATURES.index(k) for k in LM.OFFSET_FREE]
    np.testing.assert_allclose(f0[..., free], f1[..., free], atol=1e-9, equal_nan=True)
    # the offset feature itself does see it: 2 m sits inside the prior, 5 m does not
    f5, _ = LM.window_features(_series(t, tr, ftm + 5.0))
    k = LM.FEATURES.index("offset_excess")
    assert f1[0, 0, k] == 0.0 and f5[0, 0, k] > 1.5


def test_features_of_all_phones_at_once_equal_each_phone_alone():
    """window_features packs every phone's fresh readings into one (N, P, R) block; each
    phone's features must be those it gets on its own, whatever the others' reading counts
    (one phone with readings at 10 Hz, one at 2 Hz, one with too few, one silent)."""
    rng = np.random.default_rng(3)
    t = np.arange(50) / FPS
    tr = np.stack([8.0 + 0.3 * t, 14.0 - 0.3 * t, np.full(50, 11.0)])
    tr[1, 10:20] = np.nan  # a gap in one track
    ftm = np.full((4, 50), np.nan)
    ftm[0] = tr[0] + rng.normal(0, 0.3, 50)
    held = np.floor(t * 2.0) / 2.0
    ftm[1] = (14.0 - 0.3 * held + rng.normal(0, 0.3, 50)[np.searchsorted(t, held)]) + 2.0
    ftm[2, [5, 30]] = [11.0, 11.5]
    pos = np.stack([np.zeros_like(tr), tr], -1)
    imu = rng.normal(0, 1, (4, 50, 19))
    s = LM.pair_series(t, tr, pos, imu, ftm, 10)
    f, ok = LM.window_features(s)
    assert ok[:, 0].all() and ok[0, 1] and not ok[:, 2:].any()
    for j in range(4):
        one = LM.PairSeries(s.times, s.track_range, s.speed, s.turn, s.ftm[j : j + 1],
                            s.fresh[j : j + 1], s.gait[j : j + 1], s.phone_turn[j : j + 1])  # fmt: skip
        fj, okj = LM.window_features(one)
        assert (okj[:, 0] == ok[:, j]).all()
        np.testing.assert_allclose(fj[:, 0], f[:, j], rtol=1e-12, atol=1e-12, equal_nan=True)


def test_fresh_readings_count_a_held_reading_once():
    fr = np.array([[np.nan, 5.0, 5.0, 5.0, 6.0, 6.0, -1.0, 7.0]])
    assert LM.fresh_readings(fr).tolist() == [[False, True, False, False, True, False, False, True]]


def test_too_few_readings_give_no_evidence():
    t = np.arange(20) / FPS
    tr = np.full((1, 20), 10.0)
    ftm = np.full((1, 20), np.nan)
    ftm[0, 3] = 10.0  # one reading
    f, ok = LM.window_features(_series(t, tr, ftm))
    assert not ok.any() and np.isnan(f).all()


def _bad_file(tmp_path, shipped, **change):
    doc = shipped.to_dict()
    doc.update(change)
    p = tmp_path / "weights_x.json"
    p.write_text(json.dumps(doc))
    return p


def test_loader_refuses_wrong_files_in_one_line_naming_the_file(tmp_path, shipped):
    k = len(LM.FEATURES)
    cases = {
        "w1": {"w1": np.zeros((k + 1, 4)).tolist()},
        "b1": {"b1": [0.0]},
        "mean": {"mean": [0.0] * (k - 1)},
        "features": {"features": list(LM.FEATURES[::-1])},
        "format": {"format": "something/else"},
    }
    for what, change in cases.items():
        p = _bad_file(tmp_path, shipped, **change)
        with pytest.raises(ValueError) as e:
            LM.LearnedMatch.load(p)
        msg = str(e.value)
        assert "weights_x.json" in msg and "\n" not in msg and what in msg
    p = tmp_path / "garbage.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="garbage.json"):
        LM.LearnedMatch.load(p)
    with pytest.raises(FileNotFoundError, match="missing.json"):
        LM.LearnedMatch.load(tmp_path / "missing.json")


def test_save_load_round_trip(tmp_path, shipped):
    p = shipped.save(tmp_path / "w.json")
    again = LM.LearnedMatch.load(p)
    x = np.random.default_rng(0).normal(size=(7, len(LM.FEATURES)))
    np.testing.assert_allclose(again.llr(x), shipped.llr(x), atol=1e-4)


def test_fit_learns_a_separable_problem():
    from trackfuse.experiments.learned_match import auc, fit

    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, len(LM.FEATURES)))
    y = (x[:, 3] + 0.5 * x[:, 2] < 0).astype(float)
    x[rng.random(x.shape) < 0.05] = np.nan  # undefined features are read as the mean
    lm = fit(x, y, hidden=4, epochs=60, lr=0.05, seed=0)
    assert auc(lm.llr(x), y) > 0.95
    assert lm.n_parameters == len(LM.FEATURES) * 4 + 4 + 4 + 1
    again = fit(x, y, hidden=4, epochs=60, lr=0.05, seed=0)
    np.testing.assert_allclose(again.w1, lm.w1)  # seeded


def test_window_cost_is_a_learned_cost_with_nan_where_no_evidence(shipped):
    assert isinstance(shipped, LearnedCost)
    t, tr, ftm = _scene(seconds=6.0)
    h = len(t)
    ftm2 = np.concatenate([ftm, np.full((1, h), np.nan)])  # a second phone that never reads
    window = {
        "times": t,
        "track_range": tr,
        "track_pos": np.stack([np.zeros_like(tr), tr], -1),
        "imu": np.full((2, h, 19), np.nan),
        "ftm": np.stack([ftm2, np.full_like(ftm2, 0.3)], -1),
        "rssi": np.full((2, h), np.nan),
        "wifi_age": np.zeros((2, h)),
        "window_frames": 10,
    }
    tc = shipped.window_cost(window)
    assert isinstance(tc, TermCost) and tc.cost.shape == (2, 2)
    assert (tc.count[:, 1] == 0).all() and np.isnan(tc.cost[:, 1]).all()
    assert (tc.count[:, 0] > 0).all()
    score = tc.count * (shipped.null_learned - tc.cost)  # what combine_costs adds
    assert score[0, 0] > score[1, 0]


def test_plugs_into_the_phone_matcher(shipped):
    t, tr, ftm = _scene(seconds=25.0, seed=3)
    cfg = MatcherConfig(weight_range=0.0, weight_bias=0.0, weight_motion=0.0, weight_turn=0.0,
                        weight_rssi=0.0, weight_learned=1.0)  # fmt: skip
    m = PhoneMatcher(cfg, camera=CAM, image_size=(640, 480), frame_rate=FPS, learned_cost=shipped)
    ages = (t - np.floor(t * 2.0) / 2.0)[None]
    last: dict[int, str] = {}
    for k in range(len(t)):
        lay = np.array(
            [[320.0, 240.0, 40.0, 100.0, tr[0, k]], [320.0, 240.0, 40.0, 100.0, tr[1, k]]]
        )
        pf = PhoneFrame(t[k], np.array(["p"]), np.full((1, 19), np.nan),
                        np.array([[ftm[0, k], 0.3]]), np.array([np.nan]), ages[:, k])  # fmt: skip
        last = m.update(t[k], np.array([1, 2]), lay, None, pf)
    assert last == {1: "p"}


def test_track_scores_on_tracks(shipped):
    from trackfuse.association.offline import phone_frame_tables

    t, tr, ftm = _scene(seconds=15.0, seed=5)
    f = len(t)
    frames = [
        PhoneFrame(t[k], np.array(["p"]), np.full((1, 19), np.nan), np.array([[ftm[0, k], 0.3]]),
                   np.array([np.nan]), np.array([0.0]))
        for k in range(f)
    ]  # fmt: skip
    tables = phone_frame_tables(frames, t)
    tracks = []
    for i in range(2):
        lay = np.column_stack([np.full(f, 320.0), np.full(f, 240.0), np.full(f, 40.0),
                               np.full(f, 100.0), tr[i]])  # fmt: skip
        tracks.append(Track(i + 1, np.arange(1, f + 1), lay, np.ones(f),
                            np.full(f, State.OBSERVED, np.int8), np.full(f, Source.DETECTED, np.int8)))  # fmt: skip
    s = shipped.track_scores(tracks, tables, CAM, frame_rate=FPS)
    assert s.shape == (2, 1)
    assert s[0, 0] > 0 > s[1, 0]


def test_train_takes_rows_from_extra_corpora(tmp_path):
    """`train(..., extra_corpora=...)` adds the TUNE sequences of further corpora (here the
    same sequence built at 1 Hz FTM) to the real training rows."""
    from trackfuse.experiments import learned_match as X
    from trackfuse.experiments import realtraj as rt

    if not (rt.DATA / rt.SEQUENCES["TUD-Stadtmitte"]).is_dir():
        pytest.skip("shared/data (MOTChallenge ground truth) absent")
    models = ("uncalibrated-correlated",)
    rt.build_sequence("TUD-Stadtmitte", tmp_path / "c3", models=models)
    rt.build_sequence("TUD-Stadtmitte", tmp_path / "c1", models=models, ftm_rate_hz=1.0)
    proto = X.TrainProtocol(presets=("campus",), n_sim=1, n_val=1, frames=100, models=models,
                            epochs=20)  # fmt: skip
    one = X.train(tmp_path / "c3", tmp_path / "a", proto, log=lambda _: None)
    two = X.train(tmp_path / "c3", tmp_path / "b", proto, extra_corpora=[tmp_path / "c1"],
                  log=lambda _: None)  # fmt: skip
    rows_one, rows_two = one["fit"]["real-tune"]["rows"], two["fit"]["real-tune"]["rows"]
    assert rows_one > 0 and rows_two > rows_one
    meta = LM.LearnedMatch.load(two["weights"]).meta
    assert meta["trained_on"]["extra_corpora"] == ["c1"]
    assert "extra_corpora" not in LM.LearnedMatch.load(one["weights"]).meta["trained_on"]

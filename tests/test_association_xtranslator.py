"""The X-Translator learned cost (association.xtranslator): features, network shapes,
training on simulated scenes, checkpoint round trip, and its use as a matcher term; and the
`trackfuse experiments association --quick` protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from trackfuse.association import xtranslator as xt
from trackfuse.association.matcher import MatcherConfig, PhoneMatcher
from trackfuse.experiments import association as ex
from trackfuse.sim.scene import SimConfig, simulate_scene
from trackfuse.sim.sensors import SensorConfig


@pytest.fixture(scope="module")
def streams():
    torch.set_num_threads(1)
    # the simulator's old iid FTM model: these tests are about the learned term's wiring, and
    # on two 12 s scenes with the correlated default the combined matcher assigns nothing
    # (campus seed 12: 0 assigned pairs, physics IDP 0.59; legacy: 66 pairs, IDP 1.0)
    cfg = SimConfig(sensors=SensorConfig(ftm_model="legacy"))
    return [
        ex.scene_stream(simulate_scene("campus", s, frames=120, render=False, config=cfg), seed=s)
        for s in (11, 12)
    ]


@pytest.fixture(scope="module")
def trained(streams):
    return xt.train_xtranslator_streams(
        streams[:1], streams[1:], epochs=3, windows_per_epoch=300, window=20, seed=0
    )


def test_track_features_shapes_and_unknowns():
    t = np.arange(30) / 10.0
    rng = np.full((2, 30), np.nan)
    pos = np.full((2, 30, 2), np.nan)
    rng[0] = 10 + 0.1 * np.arange(30)
    pos[0, :, 0] = 1.3 * t  # walking right at 1.3 m/s
    pos[0, :, 1] = 10.0
    f = xt.track_features(rng, pos, t, 10)
    assert f.shape == (2, 30, len(xt.TRACK_FEATURES))
    assert np.isfinite(f).all()
    assert (f[1] == 0).all()  # never seen: all zero, "seen" 0
    assert f[0, -1, 5] == 1.0 and f[0, -1, 2] == pytest.approx(1.3, abs=1e-6)
    assert f[0, -1, 1] == pytest.approx(1.0, abs=1e-6)  # range grows 1 m/s


def test_phone_features_mark_missing():
    imu = np.full((1, 20, 19), np.nan)
    ftm = np.full((1, 20, 2), np.nan)
    ftm[0, 5] = (-1.0, 1.0)  # negative: invalid
    ftm[0, 6] = (7.0, 1.0)
    vals, valid = xt.phone_features(imu, ftm, np.arange(20) / 10.0, 10)
    assert vals.shape == valid.shape == (1, 20, 4)
    assert valid[0, :, 0].tolist() == [k == 6 for k in range(20)]
    assert vals[0, 6, 0] == pytest.approx(0.7)
    assert not valid[0, :, 1:].any()


@pytest.mark.parametrize("t", [1, 7, 30])
def test_network_any_length(t):
    torch.manual_seed(0)
    m = xt.XTranslator()
    mean, log_std = m(torch.zeros(3, t, len(xt.TRACK_FEATURES)))
    assert mean.shape == log_std.shape == (3, t, len(xt.PHONE_FEATURES))
    log_std = log_std.detach()
    assert float(log_std.min()) >= -3.0 and float(log_std.max()) <= 2.0


def test_training_lowers_validation_loss_and_separates_owners(trained):
    h = trained.history
    assert len(h) == 3
    assert min(r["val_nll"] for r in h[1:]) < h[0]["val_nll"]
    assert trained.cost.config.cost_scale == pytest.approx(
        2.0 / (trained.owner_cost + trained.other_cost)
    )


def test_trained_translator_separates_owners_from_other_phones():
    """With a few scenes of training, an owner's phone is translated better than the other
    phones of its scene (the calibration's window costs; about 0.2 against 0.38 with 26
    training scenes)."""
    mk = [("campus", 21), ("crowd", 22), ("street", 23), ("campus", 24), ("crowd", 25)]
    ss = [ex.scene_stream(simulate_scene(p, s, frames=400, render=False), seed=s) for p, s in mk]
    res = xt.train_xtranslator_streams(ss[:4], ss[4:], epochs=8, windows_per_epoch=2000)
    assert res.owner_cost < res.other_cost


def test_checkpoint_round_trip(trained, tmp_path):
    path = tmp_path / "xt.pt"
    trained.cost.save(path)
    loaded = xt.XTranslatorCost.load(path)
    rng = np.random.default_rng(0)
    tf = rng.normal(size=(2, 10, 6))
    tf[..., -1] = 1.0
    pv = rng.normal(size=(3, 10, 4))
    valid = np.ones((3, 10, 4), bool)
    a = trained.cost.pair_cost(tf, pv, valid)
    b = loaded.pair_cost(tf, pv, valid)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-12)
    torch.save({"model": "ltrajdiff"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an xtranslator"):
        xt.XTranslatorCost.load(tmp_path / "other.pt")


def test_pair_cost_no_evidence_where_unseen_or_no_phone(trained):
    tf = np.zeros((2, 10, 6))
    tf[0, :, -1] = 1.0  # track 0 seen, track 1 never
    pv = np.zeros((2, 10, 4))
    valid = np.zeros((2, 10, 4), bool)
    valid[0] = True  # phone 0 reports, phone 1 never
    c = trained.cost.pair_cost(tf, pv, valid)
    assert c.cost.shape == (2, 2)
    assert np.isfinite(c.cost[0, 0]) and c.count[0, 0] == 10
    assert np.isnan(c.cost[1]).all() and np.isnan(c.cost[:, 1]).all()
    assert (c.count[1] == 0).all()


def test_matcher_uses_the_learned_term(trained, streams):
    s = streams[1]
    cfg = MatcherConfig(weight_learned=1.0)
    m = PhoneMatcher(
        cfg,
        camera=s.camera,
        image_size=s.image_size,
        frame_rate=s.frame_rate,
        learned_cost=trained.cost,
    )
    seen_learned = False
    for k in range(60):
        m.update(s.times[k], s.ids[k], s.layouts[k], None, s.phones[k])
        combined = m._window_costs(np.asarray(s.ids[k]), sorted(m._phones), m._counter)
        seen_learned |= combined is not None
    assert seen_learned
    assert isinstance(trained.cost, __import__("trackfuse").association.matcher.LearnedCost)
    combined = ex.variant_config(MatcherConfig(), "combined")
    c = ex.run_matcher(s, combined, learned=trained.cost)
    assert c.total > 0 and c.owner_frames > 0
    learned_only = ex.variant_config(MatcherConfig(), "learned")
    assert learned_only.weight_range == 0 and learned_only.weight_learned == 1.0
    ex.run_matcher(s, learned_only, learned=trained.cost)  # runs without physics terms


def test_experiments_quick(tmp_path):
    proto = ex.QUICK
    doc = ex.run_experiments(tmp_path, proto, log=lambda *_: None)
    for name in ("association.json", "association.md", "association.png", "xtranslator.pt"):
        assert (tmp_path / name).is_file()
    on_disk = json.loads((tmp_path / "association.json").read_text())
    assert on_disk["vitag_idp"] == pytest.approx(0.884)
    rows = doc["sweeps"]["window"]
    assert len(rows) == len(proto.presets) * len(ex.VARIANTS) * len(proto.windows)
    assert {r["variant"] for r in rows} == set(ex.VARIANTS)
    assert len(doc["sweeps"]["ftm_noise"]) == len(ex.VARIANTS) * len(proto.ftm_sigmas)
    assert len(doc["sweeps"]["phone_fraction"]) == len(ex.VARIANTS) * len(proto.phone_fractions)
    phys = [r for r in rows if r["variant"] == "physics"]
    assert all(r["idp"] is None or 0.0 <= r["idp"] <= 1.0 for r in rows)
    assert any(r["assigned_pairs"] > 0 for r in phys)
    md = (tmp_path / "association.md").read_text()
    assert "0.884" in md and "| campus | combined |" in md
    # a second run reuses the trained model
    doc2 = ex.run_experiments(
        tmp_path, ex.Protocol(**{**proto.__dict__, "ftm_sigmas": (), "phone_fractions": ()}),
        log=lambda *_: None,
    )  # fmt: skip
    assert doc2["sweeps"]["window"] == rows


def test_phone_fraction_resynthesis():
    scene = simulate_scene("campus", 5, frames=60, render=False)
    s_all = ex.scene_stream(scene, phone_fraction=1.0, seed=1)
    s_half = ex.scene_stream(scene, phone_fraction=0.5, seed=1)
    seen = int(scene.gt.in_view.any(axis=0).sum())
    assert len(s_all.owners) == seen
    assert len(s_half.owners) == max(1, round(0.5 * seen))
    with pytest.raises(ValueError, match="fraction"):
        ex.scene_stream(scene, phone_fraction=0.0)


def test_train_from_sequence_folders(tmp_path):
    from trackfuse.sim.scene import write_scene

    for s in (31, 32):
        write_scene(simulate_scene("campus", s, frames=80, render=False),
                    tmp_path / "train" / f"campus-{s}", video=False)  # fmt: skip
    out = tmp_path / "xt.pt"
    rc = xt.main(["--data", str(tmp_path / "train"), "--out", str(out), "--epochs", "2"])
    assert rc == 0 and out.is_file()
    payload = torch.load(out, weights_only=True)
    assert payload["model"] == "xtranslator" and payload["scenes"] == 2
    assert len(payload["history"]) == 2
    with pytest.raises(ValueError, match="no sequence folders"):
        xt.train_xtranslator([tmp_path / "missing"], out)

"""The real-trajectory corpus builder (trackfuse.experiments.realtraj)."""

import numpy as np
import pytest

from trackfuse.experiments import realtraj as rt
from trackfuse.io import datasets as ds

HAVE = (rt.DATA / rt.SEQUENCES["TUD-Stadtmitte"]).is_dir()


def test_split_is_fixed_and_disjoint():
    assert set(rt.TUNE).isdisjoint(rt.TEST)
    assert set(rt.TUNE) | set(rt.TEST) == set(rt.SEQUENCES)
    assert {"MOT17-02", "MOT17-04", "MOT17-09", "PETS09-S2L1"} <= set(rt.TUNE)


def test_matcher_overrides_restore():
    from trackfuse.association.matcher import MatcherConfig, PhoneMatcher

    with rt.matcher_overrides({"accept_score": 5.0}):
        assert PhoneMatcher(frame_rate=10.0, camera=None).config.accept_score == 5.0
    assert PhoneMatcher(frame_rate=10.0).config == MatcherConfig()


@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_build_one_sequence(tmp_path):
    out = rt.build_sequence(
        "TUD-Stadtmitte", tmp_path, models=("calibrated-iid", "uncalibrated-correlated")
    )
    a = ds.Sequence.open(out["calibrated-iid"])
    b = ds.Sequence.open(out["uncalibrated-correlated"])
    assert a.info.frame_rate == 25.0
    assert a.camera is not None and a.camera.height_m is None
    assert len(a.owners) == rt.N_OWNERS and a.owners == b.owners
    assert np.isfinite(a.det.depth).mean() > 0.99
    assert a.gt_depth is not None
    assert len(a.wifi.t) > 0
    # same truth, different FTM: the uncalibrated phones range longer
    assert np.median(b.wifi.ftm_range) > np.median(a.wifi.ftm_range) + 1.0
    # a model's phones do not depend on which other models were built beside it
    alone = rt.build_sequence("TUD-Stadtmitte", tmp_path / "alone",
                              models=("uncalibrated-correlated",))["uncalibrated-correlated"]  # fmt: skip
    for name in ("wifi.csv", "imu.csv"):
        assert (alone / "phones" / name).read_bytes() == (
            out["uncalibrated-correlated"] / "phones" / name
        ).read_bytes()


@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_build_at_another_ftm_rate(tmp_path):
    """`ftm_rate_hz` sets how often each phone ranges (the default is the simulator's 3 Hz)."""

    def per_phone_rate(folder):
        w = ds.Sequence.open(folder).wifi
        ids = np.asarray(w.phone_ids)
        t = np.asarray(w.t, float)
        return np.median([(np.sum(ids == p) - 1) / np.ptp(t[ids == p]) for p in np.unique(ids)])

    m = ("uncalibrated-correlated",)
    base = rt.build_sequence("TUD-Stadtmitte", tmp_path / "3", models=m)[m[0]]
    slow = rt.build_sequence("TUD-Stadtmitte", tmp_path / "1", models=m, ftm_rate_hz=1.0)[m[0]]
    assert per_phone_rate(base) == pytest.approx(3.0, rel=0.15)
    assert per_phone_rate(slow) == pytest.approx(1.0, rel=0.15)


def test_ftm_rate_option_refuses_a_bad_rate_and_an_existing_corpus(tmp_path):
    with pytest.raises(SystemExit):
        rt.main(["--out", str(tmp_path / "c"), "--ftm-rate-hz", "0"])
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "split.json").write_text("{}")
    with pytest.raises(SystemExit):  # would be ignored: the corpus is not rebuilt
        rt.main(["--out", str(tmp_path / "c"), "--ftm-rate-hz", "1"])


def test_path_overrides_restore():
    from trackfuse.association import phone_paths as pp

    with rt.matcher_overrides({"paths.accept": 0.95}):
        assert pp.PathConfig().accept == 0.95
        assert pp.PathConfig(accept=0.6).accept == 0.6
    assert pp.PathConfig().accept == 0.8


@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_curve_end_to_end(tmp_path):
    """One short real-trajectory sequence tracked once, the phones re-decided at two
    operating points: abstaining more never covers more owners; the table and plot follow."""
    out = rt.build_sequence("TUD-Stadtmitte", tmp_path / "c", models=("uncalibrated-correlated",))
    seq_dir = out["uncalibrated-correlated"]
    with rt.matcher_overrides(rt.REAL_MATCHER):
        main, curve = rt.curve_one(seq_dir, tmp_path / "run", (0.6, 0.99))
    assert rt.curve_knob() == ("paths.window_accept", 0.98)  # the window labels' operating point
    assert (tmp_path / "run" / "tracks.txt").is_file()
    assert (tmp_path / "run" / "accept-0.6" / "tracks.txt").is_file()
    lo, hi = curve[0.6], curve[0.99]
    assert lo["phone_assigned_track_frames"] >= hi.get("phone_assigned_track_frames", 0)
    assert lo["owner_phone_recall"] >= np.nan_to_num(hi.get("owner_phone_recall", 0.0))
    assert 0.0 <= main["owner_phone_recall_tracked"] <= 1.0
    assert main["owner_phone_recall"] <= main["owner_phone_recall_tracked"] + 1e-9
    res = {"split": "test", "models": {"uncalibrated-correlated": {"TUD-Stadtmitte": main}},
           "curves": {"uncalibrated-correlated": {"TUD-Stadtmitte": {str(a): v for a, v in curve.items()}}}}  # fmt: skip
    table = rt.results_table(res)
    assert "IDP against owner coverage" in table and "| 0.99 |" in table
    assert rt.plot_curves(res, tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_cli_uncalibrated_phones_is_the_experiments_setting(tmp_path):
    """`trackfuse track --uncalibrated-phones` gives exactly the run the real-trajectory
    experiment makes with `REAL_MATCHER` (so its tables are plain `trackfuse track` runs)."""
    from trackfuse.cli import main

    seq = rt.build_sequence("TUD-Stadtmitte", tmp_path / "c", models=("uncalibrated-correlated",))
    seq_dir = seq["uncalibrated-correlated"]
    with rt.matcher_overrides(rt.REAL_MATCHER):
        rt.run_one(seq_dir, tmp_path / "exp")
    args = ["track", str(seq_dir), "--detector", "file", "--no-progress", "--out"]
    assert main([*args, str(tmp_path / "cli"), "--uncalibrated-phones"]) == 0
    exp = (tmp_path / "exp" / "tracks.csv").read_bytes()
    assert (tmp_path / "cli" / "tracks.csv").read_bytes() == exp


@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_offline_methods_end_to_end(tmp_path):
    """Every offline phone assignment runs end to end; the paths' veto of the greedy joins
    (hybrid with join_veto) never gives more phone-carrying frames than plain hybrid."""
    seq = rt.build_sequence("TUD-Stadtmitte", tmp_path / "c", models=("uncalibrated-correlated",))
    seq_dir = seq["uncalibrated-correlated"]
    got = {}
    for name, ov in {"hybrid": {}, "veto": {"paths.join_veto": 0.95},
                     "paths": {"pipeline.offline_method": "paths"},
                     "scores": {"pipeline.offline_method": "scores"}}.items():  # fmt: skip
        with rt.matcher_overrides({**rt.REAL_MATCHER, **ov}):
            got[name] = rt.run_one(seq_dir, tmp_path / name)
    frames = {k: v.get("phone_assigned_track_frames", 0.0) for k, v in got.items()}
    assert frames["veto"] <= frames["hybrid"]
    assert all(0.0 <= v.get("phone_IDP", 1.0) <= 1.0 for v in got.values())
    # window labels (hybrid and paths): in tracks.csv a phone is on at most one track per frame
    import pandas as pd

    for name in ("hybrid", "paths"):
        rows = pd.read_csv(tmp_path / name / "tracks.csv", keep_default_na=False, dtype=str)
        rows = rows[rows["phone_id"] != ""]
        assert len(rows) and not rows.duplicated(["frame", "phone_id"]).any()


@pytest.mark.slow
@pytest.mark.skipif(not HAVE, reason="shared/data (MOTChallenge ground truth) absent")
def test_experiments_association_real_cli(tmp_path):
    """`trackfuse experiments association --real` on one tune sequence, with the learned
    comparison: the table, JSON and curve plot are written (minutes: `make test-slow`)."""
    from trackfuse.cli import main

    corpus = tmp_path / "corpus"
    rt.build_sequence("TUD-Stadtmitte", corpus, models=("uncalibrated-correlated",))
    (corpus / "split.json").write_text('{"tune": ["TUD-Stadtmitte"], "test": []}\n')
    out = tmp_path / "out"
    argv = [
        "experiments",
        "association",
        "--real",
        str(corpus),
        "--out",
        str(out),
        "--split",
        "tune",
    ]
    assert main(argv) == 0
    assert (out / "real_curve.png").stat().st_size > 1000
    assert "IDP against owner coverage" in (out / "real.md").read_text()


def test_parse_overrides_reads_json_values_and_names_bad_pairs():
    got = rt.parse_overrides(["paths.accept=0.9", "paths.motion_smooth=true", "x=abc"])
    assert got == {"paths.accept": 0.9, "paths.motion_smooth": True, "x": "abc"}
    with pytest.raises(ValueError, match="noequals"):
        rt.parse_overrides(["a=1", "noequals"])


def test_split_folders_of_a_built_corpus(tmp_path):
    (tmp_path / "split.json").write_text("{}")
    for n in (rt.TUNE[0], rt.TEST[0]):
        (tmp_path / "uncalibrated-correlated" / n).mkdir(parents=True)
    assert rt.split_folders(tmp_path, "tune") == [tmp_path / "uncalibrated-correlated" / rt.TUNE[0]]
    assert rt.split_folders(tmp_path, "test") == [tmp_path / "uncalibrated-correlated" / rt.TEST[0]]

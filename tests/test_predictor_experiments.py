"""`trackfuse experiments predictor --quick`: the whole protocol, small."""

from __future__ import annotations

import json

import numpy as np

from trackfuse.cli import main as cli_main
from trackfuse.experiments.predictor import fixed_masks


def test_fixed_masks() -> None:
    r = fixed_masks(200, 50, "random")
    assert r.sum(axis=1).min() >= 1
    np.testing.assert_array_equal(r, fixed_masks(200, 50, "random"))  # the same masks every run
    assert (fixed_masks(10, 50, "10_of_50").sum(axis=1) == 10).all()
    assert (fixed_masks(10, 50, "1_of_50").sum(axis=1) == 1).all()


def test_quick_protocol_writes_every_table_and_caches(tmp_path, capsys) -> None:
    out = tmp_path / "exp"
    args = ["experiments", "predictor", "--out", str(out), "--quick", "--synthetic", "--quiet"]
    assert cli_main(args) == 0
    s = json.loads((out / "predictor.json").read_text())
    assert set(s["table1"]) == {
        "linear",
        "kalman",
        "lstm",
        "xtranslator",
        "transformer",
        "unet",
        "mid",
        "hivt",
        "ltrajdiff",
    }
    assert set(s["table3"]) == {"w/o RMS", "w/o MFM", "w/o TAM", "w/o LEM", "w/o residual",
                                "w/o PDR base", "w/o size scale", "w/o gap scale", "full"}  # fmt: skip
    assert set(s["table4"]) == {"w/o mobile", "w/o visual", "full"}
    assert set(s["sampler"]) == {"DDPM 100", "DDIM 5", "DDIM 10", "DDIM 20", "DDIM 50"}
    # the hardest masks (no cameras in the toy corpus: no PDR rows)
    assert set(s["hard"]["rows"]) == {"linear", "kalman", "mid", "ltrajdiff"}
    assert {"gap", "tail", "1_of_50"} <= set(s["hard"]["rows"]["ltrajdiff"])
    assert "Table 6" in (out / "predictor.md").read_text()
    for row in s["table1"].values():
        assert np.isfinite(row["mse_t"][0]) and 0 <= row["iou_d"][0] <= row["iou_d_clamped"][0] <= 1
    md = (out / "predictor.md").read_text()
    assert "Table 1" in md and "Table 4" in md and "ms per 32 windows" in md
    assert (out / "examples.png").stat().st_size > 1000
    n_models = len(list((out / "models").glob("*.pt")))
    assert n_models == 7 + 8 + 2  # learned table-1 models + ablations + modalities
    # a second run reuses every cached model and result
    stamp = {p: p.stat().st_mtime_ns for p in (out / "models").glob("*.pt")}
    assert cli_main(args) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "models").glob("*.pt")} == stamp
    assert json.loads((out / "predictor.json").read_text())["table1"] == s["table1"]
    # a longer budget resumes the cached models, and their cached results are recomputed
    lstm = out / "results" / "lstm-full-seed0-random.json"
    linear = out / "results" / "linear-full-seed0-random.json"
    assert json.loads(lstm.read_text())["model_stamp"].startswith("epoch 1,")
    before = linear.stat().st_mtime_ns
    assert cli_main([*args, "--epochs", "2"]) == 0
    assert json.loads(lstm.read_text())["model_stamp"].startswith("epoch 2,")
    assert linear.stat().st_mtime_ns == before  # no model: kept
    capsys.readouterr()


def test_experiments_command_lists_suites(capsys) -> None:
    assert cli_main(["experiments"]) == 2
    assert "predictor" in capsys.readouterr().out


def test_random_north_corpus_goes_to_its_own_folder(tmp_path) -> None:
    """`experiments predictor --random-north` simulates its corpus with a north per scene,
    beside (not over) the plain corpus."""
    import argparse

    from trackfuse.channels import BEARING_PHONE_CHANNELS
    from trackfuse.experiments.predictor import corpus_windows

    ns = argparse.Namespace(synthetic=False, train=None, val=None, test=None, random_north=True,
                            heading=True)  # fmt: skip
    train_w, val_w, test_w = corpus_windows(ns, tmp_path, True)
    assert len(train_w) and len(val_w) and len(test_w)
    # --heading: the calibrated bearing as two more phone channels
    assert train_w.channels == BEARING_PHONE_CHANNELS
    assert np.isfinite(train_w.phone[..., -1]).mean() > 0.5
    index = json.loads((tmp_path / "corpus-random-north" / "train" / "corpus.json").read_text())
    assert index["random_north"] and all(e["north_offset_deg"] != 0 for e in index["scenes"])
    assert not (tmp_path / "corpus").exists()


def test_hard_masks_and_turning_rows() -> None:
    """The hardest-masks table's masks, and the windows whose person turns behind the gap."""
    from trackfuse.experiments.predictor import hard_masks, turning_rows
    from trackfuse.predictor.windows import Windows

    m = hard_masks(3, 50)
    assert (m["gap"].sum(1) == 20).all() and not m["gap"][:, 10:40].any()
    assert m["tail"][:, :20].all() and not m["tail"][:, 20:].any()
    t = np.arange(50) * 0.1
    straight = np.stack([100 + 20 * t, np.full(50, 300.0)], -1)  # 20 px/s to the right
    turn = np.where(t[:, None] < 2.5, straight, [150.0, 300.0] + np.c_[0 * t, 20 * (t - 2.5)])
    lay = np.zeros((2, 50, 5))
    lay[:, :, 3] = 100.0
    lay[:, :, 2] = 40.0
    lay[:, :, 4] = 10.0
    lay[0, :, :2], lay[1, :, :2] = straight, turn
    lay[:, :, 1] -= 50.0  # cy = foot - h / 2
    w = Windows(lay, np.ones((2, 50), bool), np.zeros((2, 50, 22)), np.tile(t, (2, 1)),
                np.zeros(2, int), np.arange(2), np.zeros(2, int), ("toy",))  # fmt: skip
    np.testing.assert_array_equal(turning_rows(w, 10, 40), [1])

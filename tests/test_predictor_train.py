"""Training loop, checkpoints, resume, early stopping and `trackfuse train`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from trackfuse.cli import main as cli_main
from trackfuse.predictor.checkpoint import VERSION, load_checkpoint, read_payload, save_checkpoint
from trackfuse.predictor.train import TrainConfig, evaluate_loss, parse_overrides, train
from trackfuse.predictor.windows import synthetic_windows, write_synthetic_sequence

TINY = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_enc_layers": 1, "n_dec_layers": 1,
        "diffusion_steps": 50}  # fmt: skip
TINY_BASE = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_layers": 1}


@pytest.fixture(scope="module")
def data():
    torch.set_num_threads(1)
    return synthetic_windows(6, seed=1, frames=80), synthetic_windows(2, seed=2, frames=80)


def _states_equal(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_train_writes_a_loadable_checkpoint(data, tmp_path) -> None:
    tr, va = data
    out = tmp_path / "m.pt"
    res = train("ltrajdiff", tr, va, model_overrides=TINY, cfg=TrainConfig(epochs=2, batch_size=16),
                out=out, progress=False)  # fmt: skip
    assert len(res.history) == 2 and np.isfinite(res.best_val)
    ck = load_checkpoint(out)
    assert ck.name == "ltrajdiff" and ck.config.d_model == 16 and ck.window.length == 50
    assert ck.data["train_windows"] == len(tr)
    assert ck.normalizer.channels == tr.channels
    # the stored weights are the best epoch's: evaluating them reproduces the best val loss
    assert evaluate_loss(ck.model, ck.normalizer, va) == pytest.approx(res.best_val, rel=1e-5)
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writes leave no temporary file


def test_resume_continues_exactly(data, tmp_path) -> None:
    tr, va = data
    cfg3 = TrainConfig(epochs=3, batch_size=16, patience=10, seed=5)
    straight = tmp_path / "a.pt"
    train("unet", tr, va, model_overrides=TINY_BASE, cfg=cfg3, out=straight, progress=False)
    split = tmp_path / "b.pt"
    train("unet", tr, va, model_overrides=TINY_BASE, cfg=TrainConfig(epochs=1, batch_size=16, patience=10, seed=5),
          out=split, progress=False)  # fmt: skip
    train(
        "unet", tr, va, model_overrides=TINY_BASE, cfg=cfg3, out=split, resume=True, progress=False
    )
    a, b = read_payload(straight), read_payload(split)
    assert _states_equal(a["train_state"]["model"], b["train_state"]["model"])
    assert _states_equal(a["state_dict"], b["state_dict"])
    assert a["train_state"]["epoch"] == b["train_state"]["epoch"] == 3
    with pytest.raises(ValueError, match="config differs"):
        train("unet", tr, va, model_overrides={**TINY_BASE, "d_model": 32}, cfg=cfg3, out=split,
              resume=True, progress=False)  # fmt: skip


def test_the_weight_average_is_validated_and_shipped(data, tmp_path) -> None:
    tr, va = data
    cfg = TrainConfig(epochs=2, batch_size=16, patience=10, seed=2, ema=0.9)
    res = train("unet", tr, va, model_overrides=TINY_BASE, cfg=cfg, out=tmp_path / "e.pt",
                progress=False)  # fmt: skip
    p = read_payload(tmp_path / "e.pt")
    ts = p["train_state"]
    assert ts["ema"]["updates"] == 2 * int(np.ceil(len(tr) / 16))
    best_is_last = res.history[-1]["val_loss"] == res.best_val
    if best_is_last:  # the shipped state is the average, not the raw weights
        assert _states_equal(p["state_dict"], ts["ema"]["state"])
    assert not _states_equal(p["state_dict"], ts["model"])
    ck = load_checkpoint(tmp_path / "e.pt")
    assert evaluate_loss(ck.model, ck.normalizer, va) == pytest.approx(res.best_val, rel=1e-5)
    # off: the raw weights are the shipped ones and no average is kept
    train("unet", tr, va, model_overrides=TINY_BASE, cfg=TrainConfig(epochs=1, batch_size=16, ema=0.0),
          out=tmp_path / "r.pt", progress=False)  # fmt: skip
    q = read_payload(tmp_path / "r.pt")
    assert "ema" not in q["train_state"]
    assert _states_equal(q["state_dict"], q["train_state"]["model"])


def test_the_time_budget_counts_the_resumed_run_too(data, tmp_path) -> None:
    tr, va = data
    out = tmp_path / "t.pt"
    train("unet", tr, va, model_overrides=TINY_BASE, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    first = json.loads(read_payload(out)["train_state"]["history"])[-1]["seconds"]
    # a budget already spent: the resumed run stops after one more epoch
    res = train("unet", tr, va, model_overrides=TINY_BASE, resume=True, out=out, progress=False,
                cfg=TrainConfig(epochs=10, batch_size=16, max_minutes=first / 120))  # fmt: skip
    assert len(res.history) == 2 and res.history[1]["seconds"] > first


def test_early_stopping(data, tmp_path) -> None:
    tr, va = data
    # lr so small that validation cannot improve by more than noise; patience 1 stops it
    res = train("lstm", tr, va, model_overrides=TINY_BASE,
                cfg=TrainConfig(epochs=50, batch_size=16, patience=1, lr=1e-7), out=tmp_path / "e.pt",
                progress=False)  # fmt: skip
    assert res.stopped_early and len(res.history) < 50


def test_seeded_runs_are_identical(data, tmp_path) -> None:
    tr, va = data
    cfg = TrainConfig(epochs=1, batch_size=16, seed=3)
    for name in ("a", "b"):
        train(
            "mid",
            tr,
            va,
            model_overrides=TINY,
            cfg=cfg,
            out=tmp_path / f"{name}.pt",
            progress=False,
        )
    assert _states_equal(
        read_payload(tmp_path / "a.pt")["state_dict"], read_payload(tmp_path / "b.pt")["state_dict"]
    )


def test_bad_checkpoints_fail_clearly(data, tmp_path) -> None:
    tr, va = data
    out = tmp_path / "m.pt"
    train("transformer", tr, va, model_overrides=TINY_BASE, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    p = read_payload(out)
    bad = tmp_path / "version.pt"
    torch.save({**p, "version": 99}, bad)
    with pytest.raises(ValueError, match="version 99 is not supported"):
        load_checkpoint(bad)
    shape = tmp_path / "shape.pt"
    torch.save({**p, "config": {**p["config"], "d_model": 32, "d_ff": 64}}, shape)
    with pytest.raises(ValueError, match="weights do not fit"):
        load_checkpoint(shape)
    chans = tmp_path / "channels.pt"
    norm = dict(p["normalizer"])
    norm.update(
        channels=norm["channels"][:19],
        phone_mean=norm["phone_mean"][:19],
        phone_std=norm["phone_std"][:19],
    )
    torch.save({**p, "normalizer": norm}, chans)
    with pytest.raises(ValueError, match="19 channels, model expects 22"):
        load_checkpoint(chans)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a trackfuse predictor checkpoint"):
        load_checkpoint(junk)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")


def test_save_checkpoint_is_atomic_on_failure(data, tmp_path, monkeypatch) -> None:
    tr, va = data
    out = tmp_path / "m.pt"
    train("xtranslator", tr, va, model_overrides=TINY_BASE, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    before = out.read_bytes()
    ck = load_checkpoint(out)

    def boom(*a, **k):  # noqa: ANN002, ANN003, ANN202
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(
            out, name=ck.name, model=ck.model, normalizer=ck.normalizer, window=ck.window
        )
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]


def test_parse_overrides() -> None:
    assert parse_overrides(["d_model=32", "use_lem=false", "dropout=0.2", "schedule=linear"]) == {
        "d_model": 32, "use_lem": False, "dropout": 0.2, "schedule": "linear"}  # fmt: skip
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["d_model"])


def test_cli_train_on_sequence_folders(tmp_path, capsys) -> None:
    for i in range(3):
        write_synthetic_sequence(tmp_path / "corpus" / f"scene{i}", n_people=2, frames=70, seed=i)
    out = tmp_path / "cli.pt"
    args = ["train", "--model", "hivt", "--data", str(tmp_path / "corpus"), "--out", str(out),
            "--epochs", "1", "--batch-size", "8", "--quiet", "--channels", "imu",
            "--set", "d_model=16", "d_ff=32", "n_heads=2", "n_layers=1"]  # fmt: skip
    assert cli_main(args) == 0
    ck = load_checkpoint(out)
    assert (
        ck.name == "hivt"
        and ck.normalizer.channels[0] == "acc_x"
        and len(ck.normalizer.channels) == 19
    )
    assert cli_main([*args[:-4], "--set", "nonsense=1"]) == 1  # clear error, exit code 1
    assert "no settings ['nonsense']" in capsys.readouterr().err
    assert cli_main(["train", "--data", str(tmp_path / "nowhere"), "--out", str(out)]) == 1


def test_residual_config_round_trips_and_old_checkpoints_fail_in_one_line(data, tmp_path) -> None:
    tr, va = data
    out = tmp_path / "res.pt"
    ov = {**TINY, "residual": True, "base_extrapolation": "velocity", "base_max_offset": 1.5,
          "seen_loss_weight": 0.25, "residual_scale": 0.5}  # fmt: skip
    train("ltrajdiff", tr, va, model_overrides=ov, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    ck = load_checkpoint(out)
    for key, value in ov.items():
        assert getattr(ck.config, key) == value
    assert ck.model.residual
    p = read_payload(out)
    assert p["version"] == VERSION == 2
    # a version-1 file (written before the legacy fill-in of missing fields was dropped)
    old = tmp_path / "old.pt"
    torch.save({**p, "version": 1}, old)
    with pytest.raises(ValueError) as err:
        load_checkpoint(old)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(old) in msg and "version 1 is not supported" in msg
    assert "reads version 2" in msg and "trackfuse train" in msg
    # a current-version file whose config lacks a field is refused, not read with a default
    lacking = tmp_path / "lacking.pt"
    torch.save({**p, "config": {k: v for k, v in p["config"].items() if k != "residual"}}, lacking)
    with pytest.raises(ValueError, match=r"lacks the fields \['residual'\]"):
        load_checkpoint(lacking)


def test_the_shipped_checkpoint_is_of_the_current_version() -> None:
    from trackfuse.predictor.checkpoint import DEFAULT_WEIGHTS

    assert read_payload(DEFAULT_WEIGHTS)["version"] == VERSION
    assert load_checkpoint().name == "ltrajdiff"

"""`trackfuse experiments predictor --ray`: the protocol's trainings on a 2-CPU local Ray give
the same results as the sequential run for the same seeds (trackfuse.experiments.cluster)."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import pytest
import torch

from trackfuse.cli import main as cli_main
from trackfuse.experiments import cluster
from trackfuse.experiments import predictor as exp
from trackfuse.experiments.cluster import (
    RaySettings,
    TrainingJob,
    TrainingJobError,
    run_jobs_on_ray,
    run_training_job,
)
from trackfuse.predictor.train import TrainConfig
from trackfuse.predictor.windows import synthetic_windows

HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason="ray is not installed (pip install 'trackfuse[cluster]')"
)
#: predictor.json keys that are wall-clock timings (they differ between any two runs)
TIMINGS = {"seconds", "ms_per_32", "ms", "ddim10_speedup", "fill32_ms"}


def _without_timings(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def _assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    for key in wa:
        assert torch.equal(wa[key], wb[key]), f"{a.name}: {key} differs"


def _windows():  # noqa: ANN202
    return synthetic_windows(6, seed=1), synthetic_windows(2, seed=2)


def _job(path: Path, *, name: str = "lstm", epochs: int = 1, resume: bool = False,
         overrides: dict | None = None) -> TrainingJob:  # fmt: skip
    return TrainingJob(name=name, variant="full", seed=3, path=path, resume=resume,
                       model_overrides={"d_model": 16, "d_ff": 32, **(overrides or {})},
                       cfg=TrainConfig(epochs=epochs, patience=2, batch_size=64, seed=3))  # fmt: skip


@pytest.fixture(scope="module")
def local_ray():  # noqa: ANN201
    """A 2-CPU local Ray, started the way a bare `--ray` starts it; shared by this module's
    tests (run_jobs_on_ray uses a Ray already up in the process and leaves it running)."""
    ray = pytest.importorskip(
        "ray", reason="ray is not installed (pip install 'trackfuse[cluster]')"
    )
    assert cluster._init_ray(ray, RaySettings(num_cpus=2))
    assert ray.cluster_resources()["CPU"] == 2
    yield ray
    ray.shutdown()


#: the --quick protocol (17 trainings of one epoch), evaluated on fewer windows
PROTOCOL = exp.Protocol(**{**exp.Protocol.quick().__dict__, "eval_windows": 8,
                           "sampler_windows": 8, "diffusion_steps": 50})  # fmt: skip


@needs_ray
def test_protocol_on_ray_equals_sequential(tmp_path, monkeypatch, local_ray) -> None:
    """The protocol's 17 trainings as tasks of the 2-CPU Ray: every checkpoint's weights and
    every number of predictor.json but the timings are bit-identical to the sequential run."""
    train_w, val_w = _windows()
    test_w = synthetic_windows(2, seed=3)
    seq, par = tmp_path / "seq", tmp_path / "ray"
    a = exp.run_protocol(seq, PROTOCOL, train_w, val_w, test_w, progress=False)

    def no_local_training(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise AssertionError("a training ran in the driver, not on Ray")

    # the workers import the module afresh: only this process's trainings are refused
    monkeypatch.setattr(exp, "run_training_job", no_local_training)
    b = exp.run_protocol(par, PROTOCOL, train_w, val_w, test_w, progress=False,
                         ray=RaySettings(cpus_per_job=1))  # fmt: skip
    models = sorted(p.name for p in (seq / "models").glob("*.pt"))
    assert len(models) == len(exp.protocol_trainings(PROTOCOL)) == 17
    assert sorted(p.name for p in (par / "models").glob("*.pt")) == models
    for name in models:
        _assert_same_weights(seq / "models" / name, par / "models" / name)
    assert _without_timings(a) == _without_timings(b)
    on_disk = json.loads((par / "predictor.json").read_text())
    assert _without_timings(on_disk) == _without_timings(json.loads(json.dumps(a)))
    assert a["table1"]["ltrajdiff"]["mse_t"][0] > 0  # numbers, not empty tables
    assert set(a["table3"]) == {*exp.ABLATIONS, "full"}


@needs_ray
def test_resumed_job_on_ray_equals_resumed_in_process(tmp_path, local_ray) -> None:
    """A resumed job takes its checkpoint to the worker and brings it back: the same weights
    and history as resuming here."""
    train_w, val_w = _windows()
    here, there = tmp_path / "here.pt", tmp_path / "there.pt"
    run_training_job(_job(here), train_w, val_w)
    shutil.copyfile(here, there)
    local = run_training_job(_job(here, epochs=2, resume=True), train_w, val_w)
    (remote,) = run_jobs_on_ray([_job(there, epochs=2, resume=True)], train_w, val_w,
                                RaySettings(), progress=False)  # fmt: skip
    assert remote.path == there and remote.epochs_run == local.epochs_run == 1
    assert [h["epoch"] for h in remote.history] == [1, 2]
    assert [h["val_loss"] for h in remote.history] == [h["val_loss"] for h in local.history]
    _assert_same_weights(here, there)
    assert local_ray.is_initialized()  # a Ray it did not start is left running


@needs_ray
def test_failed_job_is_named_and_reraised(tmp_path, local_ray) -> None:
    train_w, val_w = _windows()
    good = _job(tmp_path / "good.pt")
    bad = _job(tmp_path / "bad.pt", name="unet", overrides={"no_such_field": 1})
    with pytest.raises(TrainingJobError, match=r"unet full seed 3 failed on Ray: ValueError: "
                       r"model 'unet' has no settings \['no_such_field'\]") as info:  # fmt: skip
        run_jobs_on_ray([good, bad], train_w, val_w, progress=False)
    assert info.value.__cause__ is not None  # the worker's exception, with its traceback
    assert not (tmp_path / "bad.pt").exists()


def test_ray_missing_gives_one_line(tmp_path, monkeypatch, capsys) -> None:
    """Without ray, --ray says how to install it, in one line, before simulating anything."""
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "exp"
    assert cli_main(["experiments", "predictor", "--out", str(out), "--quick", "--ray"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"trackfuse experiments: error: {cluster.RAY_MISSING}"
    assert "pip install 'trackfuse[cluster]'" in err and "\n" not in err
    assert not (out / "corpus").exists()


def test_job_is_pure(tmp_path) -> None:
    """A job seeds what it uses and puts back the caller's generators and thread count: the
    same weights whatever state the process was in."""
    train_w, val_w = _windows()
    torch.manual_seed(123)
    threads, state = torch.get_num_threads(), torch.get_rng_state()
    job = _job(tmp_path / "a.pt", name="ltrajdiff", overrides={"diffusion_steps": 20})
    out = run_training_job(job, train_w, val_w)
    assert out.path == job.path and out.label == "ltrajdiff full seed 3" and out.epochs_run == 1
    assert torch.get_num_threads() == threads and torch.equal(torch.get_rng_state(), state)
    torch.rand(1000)  # another global state, another thread count
    torch.set_num_threads(1)
    try:
        run_training_job(job, train_w, val_w, path=tmp_path / "b.pt")
    finally:
        torch.set_num_threads(threads)
    _assert_same_weights(tmp_path / "a.pt", tmp_path / "b.pt")


def test_settings_refuse_bad_input() -> None:
    with pytest.raises(ValueError, match="--ray-cpus-per-job must be >= 1"):
        RaySettings(cpus_per_job=0)
    with pytest.raises(ValueError, match="--ray-num-cpus sizes a local Ray"):
        RaySettings(address="auto", num_cpus=2)
    with pytest.raises(ValueError, match="threads must be >= 1"):
        TrainingJob(name="lstm", variant="full", seed=0, path=Path("x.pt"), threads=0)
    with pytest.raises(ValueError, match="seed 1 but cfg.seed 0"):
        TrainingJob(name="lstm", variant="full", seed=1, path=Path("x.pt"))


@needs_ray
def test_cli_passes_ray_settings_to_the_protocol(tmp_path, monkeypatch, capsys) -> None:
    seen = {}

    def fake_protocol(out, protocol, *windows, **kw):  # noqa: ANN001, ANN002, ANN003, ANN202
        seen.update(kw)
        return {"targets": {}}

    monkeypatch.setattr(exp, "run_protocol", fake_protocol)
    argv = ["experiments", "predictor", "--out", str(tmp_path), "--quick", "--synthetic"]
    assert cli_main([*argv, "--ray", "--ray-num-cpus", "2", "--threads", "2"]) == 0
    assert seen["ray"] == RaySettings(cpus_per_job=2, num_cpus=2) and seen["threads"] == 2
    assert cli_main(argv) == 0
    assert seen["ray"] is None
    capsys.readouterr()


def test_cli_ray_options(tmp_path, capsys) -> None:
    """--ray alone: a local Ray; --ray ADDRESS: that cluster; cpus per job default to --threads;
    the --ray-* sizes without --ray are refused."""
    import argparse

    def settings(*argv: str) -> RaySettings | None:
        parser = argparse.ArgumentParser()
        exp.register(parser.add_subparsers())
        return exp.ray_settings(parser.parse_args(["predictor", "--out", "x", *argv]))

    assert settings() is None
    assert settings("--ray", "--threads", "2") == RaySettings(cpus_per_job=2)
    assert settings("--ray", "--ray-num-cpus", "2") == RaySettings(num_cpus=2)
    assert settings("--ray", "auto", "--ray-cpus-per-job", "4") == RaySettings(
        address="auto", cpus_per_job=4
    )
    assert (
        cli_main(["experiments", "predictor", "--out", str(tmp_path), "--ray-num-cpus", "2"]) == 1
    )
    assert "need --ray" in capsys.readouterr().err

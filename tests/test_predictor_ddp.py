"""DistributedDataParallel training under torchrun: two CPU processes (gloo) end equal."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import pytest
import torch

# each replica trains through the library, then saves its final weights
REPLICA = textwrap.dedent(
    """
    import os, sys
    import torch
    import torch.distributed as dist
    from trackfuse.predictor.train import TrainConfig, train
    from trackfuse.predictor.windows import WindowConfig, load_windows, split_by_scene

    torch.set_num_threads(1)
    out_dir = sys.argv[1]
    dist.init_process_group("gloo")
    tr, va = split_by_scene(load_windows(os.path.join(out_dir, "corpus"), WindowConfig()), 0.34, 0)
    res = train("unet", tr, va, model_overrides={"d_model": 16, "d_ff": 32, "n_layers": 1},
                cfg=TrainConfig(epochs=2, batch_size=8, seed=1, patience=5), progress=False)
    state = {k: v.detach().clone() for k, v in res.model.state_dict().items()}
    torch.save({"state": state, "history": res.history}, os.path.join(out_dir, f"rank{dist.get_rank()}.pt"))
    # the command line in the same group (`python -m trackfuse.predictor.train`); rank 0 writes
    from trackfuse.predictor.train import main

    d = out_dir
    main(["--model", "ltrajdiff", "--data", os.path.join(d, "corpus"), "--out",
          os.path.join(d, "ddp.pt"), "--epochs", "1", "--batch-size", "8", "--quiet",
          "--set", "d_model=16", "d_ff=32", "n_heads=2", "n_enc_layers=1",
          "n_dec_layers=1", "diffusion_steps=50"])
    dist.destroy_process_group()
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(script: str, arg: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(_free_port()), script, arg]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.slow  # two torch processes: about 30-70 s on the shared 2-core machine
def test_two_gloo_processes_train_equal_replicas(tmp_path) -> None:
    from trackfuse.predictor.checkpoint import load_checkpoint
    from trackfuse.predictor.windows import write_synthetic_sequence

    for i in range(3):
        write_synthetic_sequence(tmp_path / "corpus" / f"s{i}", n_people=2, frames=70, seed=i)
    (tmp_path / "replica.py").write_text(REPLICA)
    proc = _torchrun(str(tmp_path / "replica.py"), str(tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    a = torch.load(tmp_path / "rank0.pt", weights_only=False)
    b = torch.load(tmp_path / "rank1.pt", weights_only=False)
    assert a["state"].keys() == b["state"].keys()
    assert all(torch.equal(a["state"][k], b["state"][k]) for k in a["state"])  # all-reduced
    assert [h["val_loss"] for h in a["history"]] == [h["val_loss"] for h in b["history"]]
    # each rank trained on its half of every batch: different local losses, equal weights
    assert a["history"][0]["train_loss"] != b["history"][0]["train_loss"]
    ck = load_checkpoint(tmp_path / "ddp.pt")
    assert ck.name == "ltrajdiff" and ck.train_state is not None and ck.train_state["epoch"] == 1

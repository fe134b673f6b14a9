"""`trackfuse train --model xtranslator-cost`: the phone matcher's learned cost through the CLI."""

from __future__ import annotations

from pathlib import Path

import torch

from trackfuse.cli import main
from trackfuse.sim import simulate_scene, write_scene


def test_train_xtranslator_cost_writes_a_loadable_checkpoint(tmp_path: Path, capsys) -> None:
    torch.set_num_threads(1)
    scenes = []
    for seed in (0, 1):
        d = tmp_path / f"campus-{seed}"
        write_scene(simulate_scene("campus", seed, frames=120, render=False), d, video=False)
        scenes.append(str(d))
    out = tmp_path / "xcost.pt"
    rc = main(["train", "--model", "xtranslator-cost", "--data", *scenes, "--out", str(out),
               "--epochs", "1", "--quiet"])  # fmt: skip
    assert rc == 0
    assert out.is_file() and out.stat().st_size > 0
    assert "xtranslator-cost: wrote" in capsys.readouterr().out
    from trackfuse.association.xtranslator import XTranslatorCost

    cost = XTranslatorCost.load(out)
    assert cost is not None

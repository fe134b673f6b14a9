"""The out-of-view experiment (`python -m trackfuse.experiments.outofview`) end to end on one
short scene: its report files and their shape."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from trackfuse.experiments import outofview as ov


def test_experiment_writes_its_report(tmp_path: Path) -> None:
    out = tmp_path / "ov"
    argv = ["--out", str(out), "--seeds", "2000000", "--presets", "campus", "--frames", "150"]
    assert ov.main(argv) == 0
    doc = json.loads((out / "outofview.json").read_text())
    summ = doc["summary"]
    assert [n for n, _ in ov.ROWS] == [k for k in summ if k != "heading_changed"]
    assert set(summ["heading_changed"]) == set(ov.VIEWS)
    for row in (summ[n] for n, _ in ov.ROWS):
        for view in ov.VIEWS:
            assert len(row[view]["bins"]) == len(ov.BINS_S) - 1
        assert set(ov.COMPARE_COLUMNS) <= set(row["compare"])
    assert summ["extension + heading"]["heading_ms_per_frame"] is not None
    assert summ["extension off"]["heading_ms_per_frame"] is None
    md = (out / "outofview.md").read_text()
    assert "extension + heading" in md and "Re-entry" in md
    assert (out / "outofview.png").stat().st_size > 1000


def test_experiment_refuses_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        ov.main(["--out", str(tmp_path), "--seeds", "5"])
    with pytest.raises(SystemExit):
        ov.main(["--out", str(tmp_path), "--presets", "street"])
    with pytest.raises(SystemExit):
        ov.main(["--out", str(tmp_path), "--lag-frames", "-1"])
    with pytest.raises(SystemExit):
        ov.main(["--out", str(tmp_path), "--infill", "nope"])
    with pytest.raises(SystemExit):  # val seeds only with --tune
        ov.main(["--out", str(tmp_path), "--seeds", "1000000"])


def test_experiment_runs_another_filler(tmp_path: Path) -> None:
    out = tmp_path / "ov"
    argv = ["--out", str(out), "--seeds", "2000000", "--presets", "campus", "--frames", "120",
            "--infill", "linear"]  # fmt: skip
    assert ov.main(argv) == 0
    doc = json.loads((out / "outofview.json").read_text())
    assert {sc["infill"] for sc in doc["scenes"]} == {"linear"}
    assert "`--infill linear`" in (out / "outofview.md").read_text()
    # the filler is the one the rows ran with: PDR fills the same scene's gaps otherwise
    pdr = tmp_path / "ov-pdr"
    argv = ["--out", str(pdr), "--work", str(out / "scenes"), "--seeds", "2000000", "--presets",
            "campus", "--frames", "120"]  # fmt: skip
    assert ov.main(argv) == 0
    other = json.loads((pdr / "outofview.json").read_text())
    row = "extension + heading"
    assert doc["summary"][row]["compare"] != other["summary"][row]["compare"]

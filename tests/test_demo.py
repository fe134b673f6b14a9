"""`trackfuse demo` on a short scene: the scene folder, the preview and (when the pipeline is
built) the three-way comparison outputs."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from trackfuse import datasets as ds
from trackfuse.cli import main


def test_demo_preview_only_writes_scene_and_preview(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "20", "--seed", "3", "--preview-only"])
    assert rc == 0
    seq = ds.Sequence.open(out / "scene")
    assert seq.info.seq_length == 20
    assert seq.gt is not None and len(seq.gt.frames) > 0
    seq.close()
    cap = cv2.VideoCapture(str(out / "preview.mp4"))
    try:
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 20
        ok, frame = cap.read()
        assert ok and frame.shape == (720, 1280, 3)
    finally:
        cap.release()


def test_demo_rejects_bad_frames(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["demo", "--out", "x", "--frames", "0"])
    assert "positive" in capsys.readouterr().err

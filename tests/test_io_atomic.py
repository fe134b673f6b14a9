"""Atomic writes: an exception during writing leaves no partial file and the old file intact."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trackfuse.io import datasets as ds
from trackfuse.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text, format_numbers


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".tmp" in p.name)


def test_atomic_write_text_creates_parents_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "x.txt"
    atomic_write_text(target, "one\n")
    atomic_write_text(target, "two\n")
    assert target.read_text() == "two\n"
    assert _leftovers(tmp_path) == []


def test_atomic_path_error_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "x.txt"
    target.write_text("old\n")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            tmp.write_text("half a fi")
            raise RuntimeError("boom")
    assert target.read_text() == "old\n"
    assert _leftovers(tmp_path) == []


def test_atomic_path_error_leaves_no_new_file(tmp_path: Path) -> None:
    target = tmp_path / "new.bin"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"\0" * 10)
            raise KeyboardInterrupt
    assert not target.exists()
    assert _leftovers(tmp_path) == []


def test_atomic_path_keeps_suffix_for_extension_sniffing_writers(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "v.mp4") as tmp:
        assert tmp.suffix == ".mp4" and tmp.parent == tmp_path
        tmp.write_bytes(b"x")
    assert (tmp_path / "v.mp4").read_bytes() == b"x"


def test_atomic_write_bytes(tmp_path: Path) -> None:
    atomic_write_bytes(tmp_path / "b", b"\x00\x01")
    assert (tmp_path / "b").read_bytes() == b"\x00\x01"


def test_writer_interrupted_midway_keeps_old_gt(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    gt_path = tmp_path / "gt.txt"
    gt = ds.GroundTruth([1, 2], [1, 1], [[0, 0, 10, 10], [1, 1, 10, 10]], [1, 1], [1, 1], [1, 1])
    ds.write_gt(gt_path, gt)
    old = gt_path.read_text()

    real_open = open

    class FailingFile:
        def __init__(self, fh: object) -> None:
            self.fh = fh

        def __enter__(self) -> FailingFile:
            return self

        def __exit__(self, *a: object) -> None:
            self.fh.close()

        def write(self, data: bytes) -> int:
            self.fh.write(data[: len(data) // 2])  # half the bytes reach the disk...
            raise OSError("disk full")  # ...then the write fails

        def flush(self) -> None:
            self.fh.flush()

        def fileno(self) -> int:
            return self.fh.fileno()

    def failing_open(path: object, mode: str = "r", *args: object, **kwargs: object) -> object:
        fh = real_open(path, mode, *args, **kwargs)
        return FailingFile(fh) if "w" in mode else fh

    monkeypatch.setattr("builtins.open", failing_open)
    gt2 = ds.GroundTruth([1], [7], [[5, 5, 5, 5]], [1], [1], [0.5])
    with pytest.raises(OSError, match="disk full"):
        ds.write_gt(gt_path, gt2)
    monkeypatch.undo()
    assert gt_path.read_text() == old
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("values", "nan", "expected"),
    [
        ([912.0, 0.1, -1.0], "nan", ["912", "0.1", "-1"]),
        ([np.nan, 2.5], "", ["", "2.5"]),
        ([1e20, 1 / 3], "nan", ["1e+20", repr(1 / 3)]),
        (np.array([3, -4], np.int64), "nan", ["3", "-4"]),
    ],
)
def test_format_numbers(values: object, nan: str, expected: list[str]) -> None:
    assert format_numbers(np.asarray(values), nan=nan) == expected


def test_format_numbers_round_trips_bit_for_bit() -> None:
    x = np.random.default_rng(0).normal(size=1000) * 1e3
    assert np.array_equal(np.array([float(s) for s in format_numbers(x)]), x)


def test_written_files_get_normal_permissions(tmp_path: Path) -> None:
    import os
    import stat

    from trackfuse.io import atomic as io_atomic

    p = atomic_write_text(tmp_path / "new.txt", "x")
    # what open() would give (e.g. 0o644 under umask 022), not mkstemp's owner-only 0o600
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~io_atomic._UMASK
    os.chmod(p, 0o640)
    atomic_write_text(p, "y")
    assert stat.S_IMODE(p.stat().st_mode) == 0o640  # a replaced file keeps its mode

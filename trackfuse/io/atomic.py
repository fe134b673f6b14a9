"""Atomic file writes: write to a temporary file beside the target, then rename onto it.

An interrupted or failed write leaves no half-written file: the target either keeps its old
content or does not exist. The temporary file lives in the target's folder (same file system,
so `os.replace` is atomic on POSIX and Windows) and is named `.<name>.<random>.tmp<suffix>`
(ending in the target's suffix, so that writers choosing a format by extension, such as
OpenCV's, still work). Temporary files are never left behind, whatever the exception.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "format_numbers"]


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp creates files readable by the owner only; renamed files get the mode a plain open()
# would give them (0o666 minus the umask), or keep the mode of the file they replace.
_UMASK = _current_umask()


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` when the block succeeds.

    The caller writes the file at the yielded path (by any means: `open`, `cv2.VideoWriter`,
    `np.savetxt`, ...); it exists, empty, when the block starts. On an exception inside the
    block the temporary file is deleted and the exception propagates, so `path` keeps its old
    content (or stays absent). Missing parent folders are created. The renamed file gets the
    mode a plain `open()` would give it, or keeps the mode of the file it replaces.

    Args:
        path: the final file.
        suffix: last suffix of the temporary name (default: the suffix of `path`).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.name}.",
        suffix=".tmp" + (target.suffix if suffix is None else suffix),
        dir=target.parent,
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"atomic write of {target}: the temporary file {tmp} vanished")
        mode = target.stat().st_mode & 0o7777 if target.exists() else 0o666 & ~_UMASK
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary file + fsync + rename). Returns the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically, with '\\n' line endings on every platform."""
    return atomic_write_bytes(path, text.encode(encoding))


def format_numbers(values: ArrayLike, *, nan: str = "nan") -> list[str]:
    """Shortest round-trip text of each number in a 1-D array, as writers put it in a cell.

    Integral floats drop their ".0" (912.0 -> "912", as MOTChallenge files write them); other
    floats use Python's shortest repr, so reading the text back gives the same float64
    bit for bit. NaN becomes `nan` (pass nan="" for an empty CSV cell).
    """
    arr = np.asarray(values)
    if arr.dtype.kind in "iub":
        return [str(v) for v in arr.astype(np.int64).tolist()]
    out = []
    for v in arr.astype(np.float64).tolist():
        if v != v:
            out.append(nan)
        elif v.is_integer() and abs(v) < 1e15:
            out.append(str(int(v)))
        else:
            out.append(repr(v))
    return out

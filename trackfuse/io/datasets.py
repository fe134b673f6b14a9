"""Sequence folders (shared/specs/sequence-format.md): read and write every file kind.

```
SEQ/seqinfo.ini  img1/ | video.mp4  camera.json  gt/gt.txt  gt/depth.txt  det/det.txt
    phones/imu.csv  phones/wifi.csv  phones/owners.csv
```
`Sequence.open(path)` reads everything present (each optional file is None when absent);
`write_sequence(path, info, ...)` writes what it is given. Every writer writes to a temporary
file and renames it onto the target (trackfuse.io.atomic), so an interrupted write leaves the
old file (or none), never half a file. The phone files live in trackfuse.io.phones and the frame
I/O in trackfuse.io.video; both are re-exported here.

Parsing is vectorised (np.loadtxt for the MOTChallenge text files, pandas for the phone CSVs).
On bad input the error path re-scans the file and names the file, the 1-based line number
and the field: `SEQ/gt/gt.txt:17: field 'width' ...`.

Decisions (each tested):
- gt/gt.txt with 9 columns is MOT16+ (`frame,id,left,top,width,height,consider,class,
  visibility`); with 10 columns it is MOT15 (`frame,id,left,top,width,height,consider,x,y,z`,
  world coordinates unused): class becomes -1 (unknown) and visibility NaN (unknown). A
  visibility of -1 in a 9-column file also reads as NaN, and NaN is written back as -1, so
  MOT15 ground truth round-trips through the 9-column writer. `GroundTruth.evaluated` selects
  the rows MOTChallenge evaluates (consider == 1 and class pedestrian (1) or unknown (-1)).
- A repeated (frame, id) pair in gt.txt or depth.txt is an error naming both lines.
- det/det.txt may have 7, 10 or 11 columns; column 11 is depth_m, and a depth <= 0 or NaN
  there means "unknown" (NaN). The writer writes 10 columns when no detection has a depth and
  11 (unknown depth as -1) otherwise.
- NaN or infinite boxes, non-integer frame numbers or ids, frames < 1, integers beyond
  +-2**53 (not exact in float64), negative width or height: errors naming the line and the
  field.
- Every reader refuses bad input with one line: `ValueError` whose message starts with the
  file's path, `PATH:LINE: field 'x' ...` where a line is to blame and `PATH: ...` otherwise
  (a missing file: `FileNotFoundError`, `PATH: does not exist`). Text is UTF-8 (a leading
  byte-order mark dropped) with LF, CRLF or CR line ends; line numbers count those line ends
  only (trackfuse.io.phones.read_text). tests/test_fuzz_readers.py holds every reader to this.
- Frames: `read_frame(k)` takes the 1-based frame number. With a video whose frame count
  differs from seqLength, a `UserWarning` is given once (at open) and `num_frames` is the
  smaller of the two; `read_frame(k)` with k > num_frames raises IndexError naming the file.
  A sequence with neither img1/ nor a video (e.g. converted from Vi-Fi, whose release has no
  frames) has `has_frames == False`, and `read_frame` raises FileNotFoundError. When seqinfo
  names a video, the video is used (img1/ ignored); a named video that is missing warns at
  open and img1/ is used if present.
- A phone in owners.csv with no IMU or Wi-Fi row: a `UserWarning` at open; the phone stays in
  `owners` but is absent from `phones()`. An owner gt_id that never occurs in gt.txt also warns.
"""

from __future__ import annotations

import configparser
import csv
import io
import json
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackfuse import boxes as bx
from trackfuse.geometry import CameraModel
from trackfuse.io.atomic import atomic_path, atomic_write_text, format_numbers
from trackfuse.io.phones import (
    ImuTable,
    PhoneSeries,
    PhoneStream,
    WifiTable,
    one_line,
    read_imu,
    read_owners,
    read_text,
    read_wifi,
    write_imu,
    write_owners,
    write_wifi,
)
from trackfuse.io.video import (
    ImageFolderReader,
    VideoReader,
    VideoWriter,
    read_video_frames,
)
from trackfuse.types import Detections, Source, State, Track

__all__ = [
    "DepthTable",
    "DetectionTable",
    "GroundTruth",
    "ImuTable",
    "PhoneSeries",
    "PhoneStream",
    "SeqInfo",
    "Sequence",
    "VideoReader",
    "VideoWriter",
    "WifiTable",
    "atomic_path",
    "read_camera",
    "read_det",
    "read_gt",
    "read_gt_depth",
    "read_imu",
    "read_mot_file",
    "read_owners",
    "read_seqinfo",
    "read_tracks_csv",
    "read_video_frames",
    "read_wifi",
    "write_camera",
    "write_det",
    "write_gt",
    "write_gt_depth",
    "write_imu",
    "write_owners",
    "write_seqinfo",
    "write_sequence",
    "write_tracks",
    "write_wifi",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
_T = TypeVar("_T")

GT_FIELDS_MOT16 = (
    "frame",
    "id",
    "left",
    "top",
    "width",
    "height",
    "consider",
    "class",
    "visibility",
)
GT_FIELDS_MOT15 = ("frame", "id", "left", "top", "width", "height", "consider", "x", "y", "z")
DET_FIELDS = ("frame", "id", "left", "top", "width", "height", "score", "x", "y", "z", "depth_m")
DEPTH_FIELDS = ("frame", "id", "depth_m")
TRACKS_CSV_HEADER = (
    "frame", "track_id", "left", "top", "width", "height", "depth_m", "score", "source", "state",
    "phone_id",
)  # fmt: skip


# --------------------------------------------------------------------------------------------
# numeric text tables with line-exact errors
# --------------------------------------------------------------------------------------------
_MAX_INT = float(2**53)  # integers beyond this are not exact in float64 (nor safe in int64)


def _data_line_numbers(text: str) -> I64:
    """1-based line number of each non-empty line (the rows np.loadtxt returns); `text` comes
    from read_text, so whitespace-only lines are already empty."""
    return np.array([i for i, ln in enumerate(text.split("\n"), start=1) if ln], np.int64)


def _built(path: Path, make: Callable[[], _T], line: int | None = None) -> _T:
    """`make()` with its ValueError (a table's own checks) given the file's path."""
    try:
        return make()
    except ValueError as exc:
        where = f"{path}:{line}" if line is not None else str(path)
        raise ValueError(f"{where}: {one_line(exc)}") from None


def _fail_row(
    path: Path, text: str, rows: NDArray[np.bool_], field: str, problem: str, arr: F64, col: int
) -> None:
    """Raise for the first True row of `rows`, naming its line and field."""
    if rows.any():
        r = int(np.flatnonzero(rows)[0])
        line = int(_data_line_numbers(text)[r])
        raise ValueError(f"{path}:{line}: field {field!r} {problem}, got {arr[r, col]!r}")


def _scan_for_error(path: Path, text: str, fields: tuple[str, ...], ncols: tuple[int, ...]) -> None:
    """Find the first malformed line (error path only) and raise naming line and field."""
    for line, ln in enumerate(text.split("\n"), start=1):
        if not ln:
            continue
        cells = ln.split(",")
        if len(cells) not in ncols:
            want = " or ".join(map(str, ncols))
            raise ValueError(f"{path}:{line}: row has {len(cells)} fields, expected {want}")
        for j, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                name = fields[j] if j < len(fields) else f"column {j + 1}"
                shown = cell.strip()
                shown = shown if len(shown) <= 40 else shown[:37] + "..."
                what = "is empty" if not shown else f"is not a number: {shown!r}"
                raise ValueError(f"{path}:{line}: field {name!r} (column {j + 1}) {what}") from None


def _load_numeric(path: Path, fields: tuple[str, ...], ncols: tuple[int, ...]) -> tuple[F64, str]:
    """Parse a comma-separated numeric file: (rows (N, C), text). C is one of `ncols`; every
    row has the same C. Blank lines are skipped."""
    # whitespace-only lines are emptied (np.loadtxt would read them as a 1-field row)
    text = read_text(path)
    if not text.replace("\n", ""):
        return np.zeros((0, min(ncols))), text
    try:
        arr = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, dtype=np.float64, comments=None)
    except ValueError as exc:
        _scan_for_error(path, text, fields, ncols)
        raise ValueError(f"{path}: {one_line(exc)}") from None
    if arr.shape[1] not in ncols:
        _scan_for_error(path, text, fields, ncols)
        raise ValueError(f"{path}: {arr.shape[1]} columns, expected one of {ncols}")
    return arr, text


def _check_finite(
    path: Path, text: str, arr: F64, fields: tuple[str, ...], cols: range | list[int]
) -> None:
    for c in cols:
        _fail_row(path, text, ~np.isfinite(arr[:, c]), fields[c], "must be a finite number", arr, c)


def _check_int(
    path: Path, text: str, arr: F64, fields: tuple[str, ...], c: int, minimum: int | None
) -> I64:
    col = arr[:, c]
    _fail_row(
        path,
        text,
        ~np.isfinite(col) | (col != np.round(col)),
        fields[c],
        "must be an integer",
        arr,
        c,
    )
    _fail_row(path, text, np.abs(col) > _MAX_INT, fields[c], "is too large", arr, c)
    if minimum is not None:
        _fail_row(path, text, col < minimum, fields[c], f"must be >= {minimum}", arr, c)
    return col.astype(np.int64)


def _check_unique_pairs(path: Path, text: str, frames: I64, ids: I64) -> None:
    if len(frames) < 2:
        return
    order = np.lexsort((ids, frames))
    f, i = frames[order], ids[order]
    dup = (f[1:] == f[:-1]) & (i[1:] == i[:-1])
    if dup.any():
        k = int(np.flatnonzero(dup)[0])
        r1, r2 = sorted((int(order[k]), int(order[k + 1])))
        lines = _data_line_numbers(text)
        raise ValueError(
            f"{path}:{lines[r2]}: fields 'frame','id': ({f[k]}, {i[k]}) repeats line {lines[r1]}"
        )


def _as1(name: str, value: ArrayLike, n: int, dtype: type) -> NDArray:
    a = np.asarray(value, dtype=dtype).reshape(-1)
    if len(a) != n:
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def _as_tlwh(name: str, value: ArrayLike) -> F64:
    a = np.asarray(value, dtype=np.float64)
    if a.size == 0:
        a = a.reshape(0, 4)
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name} must have shape (N, 4), got {a.shape}")
    if not np.isfinite(a).all():
        r = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise ValueError(f"{name}[{r}] is not finite: {a[r].tolist()}")
    if (a[:, 2:] < 0).any():
        r = int(np.flatnonzero((a[:, 2:] < 0).any(axis=1))[0])
        raise ValueError(f"{name}[{r}] has negative width or height: {a[r].tolist()}")
    return a


def _frames_index(frames: I64) -> tuple[I64, I64, I64]:
    """(order, unique frames, start offsets) so rows of frame f are order[s[j]:s[j+1]]."""
    order = np.argsort(frames, kind="stable")
    uniq, starts = np.unique(frames[order], return_index=True)
    return order, uniq, np.concatenate([starts, [len(frames)]]).astype(np.int64)


def _rows_in(index: tuple[I64, I64, I64], k: int) -> I64:
    """Row indices (file order) of frame `k` in an index from `_frames_index`; O(log N)."""
    order, uniq, starts = index
    j = int(np.searchsorted(uniq, k))
    if j >= len(uniq) or uniq[j] != k:
        return np.zeros(0, np.int64)
    return order[starts[j] : starts[j + 1]]


# --------------------------------------------------------------------------------------------
# seqinfo.ini, camera.json
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SeqInfo:
    """seqinfo.ini [Sequence]: name, frame rate (Hz), length (frames), image size (pixels),
    image folder and extension, and optionally the video file holding the frames."""

    name: str
    frame_rate: float
    seq_length: int
    im_width: int
    im_height: int
    im_dir: str = "img1"
    im_ext: str = ".jpg"
    video: str | None = None

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "\n\r="):
            raise ValueError(
                f"SeqInfo.name must be a non-empty single-line string, got {self.name!r}"
            )
        if not (math.isfinite(self.frame_rate) and self.frame_rate > 0):
            raise ValueError(f"SeqInfo.frame_rate must be positive, got {self.frame_rate}")
        for f in ("seq_length", "im_width", "im_height"):
            v = getattr(self, f)
            if int(v) != v or v < (0 if f == "seq_length" else 1):
                raise ValueError(f"SeqInfo.{f} must be a positive integer, got {v}")
            object.__setattr__(self, f, int(v))
        object.__setattr__(self, "frame_rate", float(self.frame_rate))

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) pixels."""
        return self.im_width, self.im_height

    def frame_time(self, frame: int | ArrayLike) -> float | F64:
        """Seconds of 1-based frame number(s): t = (k - 1) / frameRate."""
        if isinstance(frame, (int, np.integer)):
            return (int(frame) - 1) / self.frame_rate
        return (np.asarray(frame, dtype=np.float64) - 1.0) / self.frame_rate

    def to_ini(self) -> str:
        fr = self.frame_rate
        rate = str(int(fr)) if fr.is_integer() else repr(fr)
        lines = [
            "[Sequence]",
            f"name={self.name}",
            f"imDir={self.im_dir}",
            f"frameRate={rate}",
            f"seqLength={self.seq_length}",
            f"imWidth={self.im_width}",
            f"imHeight={self.im_height}",
            f"imExt={self.im_ext}",
        ]
        if self.video:
            lines.append(f"video={self.video}")
        return "\n".join(lines) + "\n"


_SEQINFO_KEYS = {
    "name": ("name", str),
    "imdir": ("im_dir", str),
    "framerate": ("frame_rate", float),
    "seqlength": ("seq_length", int),
    "imwidth": ("im_width", int),
    "imheight": ("im_height", int),
    "imext": ("im_ext", str),
    "video": ("video", str),
}
_SEQINFO_REQUIRED = ("name", "framerate", "seqlength", "imwidth", "imheight")


def _ini_error(p: Path, exc: configparser.Error) -> str:
    """configparser's (often multi-line) error as one line naming the file and line."""
    if isinstance(exc, configparser.MissingSectionHeaderError):
        return f"{p}:{exc.lineno}: not an ini file: {exc.line.strip()[:60]!r} before any [section]"
    if isinstance(exc, configparser.ParsingError) and exc.errors:
        line, bad = exc.errors[0]
        return f"{p}:{line}: not an ini file: cannot parse {str(bad)[:60]}"
    line = getattr(exc, "lineno", None)
    where = f"{p}:{line}" if line else str(p)
    if isinstance(exc, configparser.DuplicateOptionError):
        return f"{where}: key {exc.option!r} repeats in [{exc.section}]"
    if isinstance(exc, configparser.DuplicateSectionError):
        return f"{where}: section [{exc.section}] repeats"
    return f"{where}: not an ini file: {one_line(exc)}"


def _ini_key_line(text: str, section: str, key: str) -> int | None:
    """1-based line of `key` (case-insensitive) in [section], or None."""
    current = None
    for i, ln in enumerate(text.split("\n"), start=1):
        s = ln.strip()
        if s.startswith("[") and "]" in s:
            current = s[1 : s.rindex("]")]
        elif current == section and s and s[0] not in "#;":
            cut = min((s.find(d) for d in "=:" if d in s), default=len(s))
            if s[:cut].strip().lower() == key:
                return i
    return None


def read_seqinfo(path: str | Path) -> SeqInfo:
    """Parse seqinfo.ini. Keys are case-insensitive (MOTChallenge writes imDir, frameRate...);
    imDir and imExt default to img1 and .jpg; unknown keys are ignored."""
    p = Path(path)
    text = read_text(p)
    cp = configparser.ConfigParser(interpolation=None)
    try:
        cp.read_string(text, source=str(p))
    except configparser.Error as exc:
        raise ValueError(_ini_error(p, exc)) from None
    if not cp.has_section("Sequence"):
        raise ValueError(f"{p}: no [Sequence] section")
    sec = cp["Sequence"]

    def at(key: str) -> str:
        line = _ini_key_line(text, "Sequence", key)
        return f"{p}:{line}" if line else str(p)

    kwargs: dict[str, object] = {}
    for key, (attr, typ) in _SEQINFO_KEYS.items():
        if key not in sec:
            if key in _SEQINFO_REQUIRED:
                raise ValueError(f"{p}: [Sequence] lacks the key {key!r}")
            continue
        raw = sec[key].strip()
        shown = raw if len(raw) <= 40 else raw[:37] + "..."
        if "\n" in raw:
            raise ValueError(f"{at(key)}: field {key!r} must be one line, got {shown!r}")
        try:
            if typ is int:
                val: object = int(float(raw)) if float(raw).is_integer() else int(raw)
            else:
                val = typ(raw)
        except (ValueError, OverflowError):
            raise ValueError(
                f"{at(key)}: field {key!r} is not a {typ.__name__}: {shown!r}"
            ) from None
        kwargs[attr] = val
    if kwargs.get("video") == "":
        kwargs["video"] = None
    try:
        return SeqInfo(**kwargs)  # type: ignore[arg-type]
    except ValueError as exc:  # names the field (SeqInfo.frame_rate ...)
        raise ValueError(f"{p}: {one_line(exc)}") from None


def write_seqinfo(path: str | Path, info: SeqInfo) -> Path:
    """Write seqinfo.ini atomically (MOTChallenge key spelling)."""
    return atomic_write_text(path, info.to_ini())


def read_camera(path: str | Path) -> CameraModel:
    """Parse camera.json ({"fx","fy","cx","cy"} and optional "height_m", "pitch_deg",
    "north_deg")."""
    p = Path(path)
    text = read_text(p)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    except (ValueError, RecursionError) as exc:  # e.g. an integer of 5000 digits
        raise ValueError(f"{p}: not valid JSON: {one_line(exc)}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{p}: expected a JSON object, got {type(d).__name__}")
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
    if missing:
        raise ValueError(f"{p}: field(s) {missing} missing")
    unknown = sorted(set(d) - {"fx", "fy", "cx", "cy", "height_m", "pitch_deg", "north_deg"})
    if unknown:
        raise ValueError(f"{p}: unknown field(s) {unknown}")
    try:
        return CameraModel(**d)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def write_camera(path: str | Path, camera: CameraModel) -> Path:
    """Write camera.json atomically."""
    return atomic_write_text(path, json.dumps(camera.to_dict(), indent=2) + "\n")


# --------------------------------------------------------------------------------------------
# gt/gt.txt, gt/depth.txt, det/det.txt
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GroundTruth:
    """MOTChallenge ground truth, one row per box.

    Attributes:
        frames: (N,) 1-based frame numbers.
        ids: (N,) person ids.
        tlwh: (N, 4) [left, top, width, height] pixels.
        consider: (N,) bool, the "consider" flag (False: ignored by evaluation).
        classes: (N,) int MOTChallenge class (1 pedestrian, 2 person on vehicle, ..., 7
            static person, 8 distractor, 12 reflection; -1 unknown, as in MOT15).
        visibility: (N,) fraction 0..1 of the box not occluded; NaN where unknown (MOT15).
    """

    frames: I64
    ids: I64
    tlwh: F64
    consider: NDArray[np.bool_]
    classes: I64
    visibility: F64

    def __post_init__(self) -> None:
        t = _as_tlwh("GroundTruth.tlwh", self.tlwh)
        n = len(t)
        fr = _as1("GroundTruth.frames", self.frames, n, np.int64)
        if (fr < 1).any():
            raise ValueError("GroundTruth.frames must be >= 1 (MOTChallenge numbers frames from 1)")
        vis = _as1("GroundTruth.visibility", self.visibility, n, np.float64)
        fin = np.isfinite(vis)
        if ((vis[fin] < 0) | (vis[fin] > 1)).any():
            raise ValueError("GroundTruth.visibility must be in [0, 1] or NaN")
        object.__setattr__(self, "tlwh", t)
        object.__setattr__(self, "frames", fr)
        object.__setattr__(self, "ids", _as1("GroundTruth.ids", self.ids, n, np.int64))
        object.__setattr__(self, "consider", _as1("GroundTruth.consider", self.consider, n, bool))
        object.__setattr__(self, "classes", _as1("GroundTruth.classes", self.classes, n, np.int64))
        object.__setattr__(self, "visibility", vis)
        object.__setattr__(self, "_index", _frames_index(fr))

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def frame_numbers(self) -> I64:
        """Sorted frame numbers that have at least one box."""
        return self._index[1]  # type: ignore[attr-defined]

    def rows_of_frame(self, k: int) -> I64:
        """Row indices (file order) of 1-based frame `k`; O(log N) via a sorted index."""
        return _rows_in(self._index, k)  # type: ignore[attr-defined]

    @property
    def evaluated(self) -> NDArray[np.bool_]:
        """(N,) rows MOTChallenge evaluates: consider and class pedestrian (1) or unknown (-1)."""
        return self.consider & ((self.classes == 1) | (self.classes == -1))

    def subset(self, mask: ArrayLike) -> GroundTruth:
        m = np.asarray(mask)
        return GroundTruth(
            self.frames[m],
            self.ids[m],
            self.tlwh[m],
            self.consider[m],
            self.classes[m],
            self.visibility[m],
        )

    def frame(self, k: int) -> GroundTruth:
        """Rows of 1-based frame `k` (empty when it has none)."""
        return self.subset(self.rows_of_frame(k))


def read_gt(path: str | Path) -> GroundTruth:
    """Read gt/gt.txt, 9-column MOT16+ or 10-column MOT15 (see the module docstring)."""
    p = Path(path)
    arr, text = _load_numeric(p, GT_FIELDS_MOT16, (9, 10))
    mot15 = arr.shape[1] == 10
    fields = GT_FIELDS_MOT15 if mot15 else GT_FIELDS_MOT16
    _check_finite(p, text, arr, fields, range(7 if mot15 else 9))
    frames = _check_int(p, text, arr, fields, 0, 1)
    ids = _check_int(p, text, arr, fields, 1, None)
    _fail_row(p, text, (arr[:, 4] < 0), "width", "must be >= 0", arr, 4)
    _fail_row(p, text, (arr[:, 5] < 0), "height", "must be >= 0", arr, 5)
    _fail_row(p, text, ~np.isin(arr[:, 6], (0, 1)), "consider", "must be 0 or 1", arr, 6)
    _check_unique_pairs(p, text, frames, ids)
    if mot15:
        classes = np.full(len(arr), -1, np.int64)
        vis = np.full(len(arr), np.nan)
    else:
        classes = _check_int(p, text, arr, fields, 7, None)
        vis = arr[:, 8].copy()
        unknown = vis == -1
        _fail_row(
            p,
            text,
            ~unknown & ((vis < 0) | (vis > 1)),
            "visibility",
            "must be in [0, 1] or -1",
            arr,
            8,
        )
        vis[unknown] = np.nan
    return _built(p, lambda: GroundTruth(frames, ids, arr[:, 2:6], arr[:, 6] == 1, classes, vis))


def write_gt(path: str | Path, gt: GroundTruth) -> Path:
    """Write gt/gt.txt atomically: 9-column MOT16+ form, sorted by (frame, id), visibility NaN
    written as -1."""
    o = np.lexsort((gt.ids, gt.frames))
    vis = np.where(np.isnan(gt.visibility), -1.0, gt.visibility)
    cols = [
        format_numbers(gt.frames[o]),
        format_numbers(gt.ids[o]),
        *(format_numbers(gt.tlwh[o, j]) for j in range(4)),
        format_numbers(gt.consider[o].astype(np.int64)),
        format_numbers(gt.classes[o]),
        format_numbers(vis[o]),
    ]
    return atomic_write_text(path, _rows_text(cols))


def _rows_text(cols: list[list[str]]) -> str:
    if not cols or not cols[0]:
        return ""
    return "\n".join(",".join(r) for r in zip(*cols)) + "\n"


@dataclass(frozen=True, eq=False)
class DepthTable:
    """gt/depth.txt: camera-frame depth (metres along the optical axis) of the centre of each
    ground-truth box, occluded ones included. frames (N,), ids (N,), depth (N,) > 0."""

    frames: I64
    ids: I64
    depth: F64

    def __post_init__(self) -> None:
        d = np.asarray(self.depth, dtype=np.float64).reshape(-1)
        n = len(d)
        if not (np.isfinite(d) & (d > 0)).all():
            raise ValueError("DepthTable.depth must be positive finite metres")
        object.__setattr__(self, "depth", d)
        object.__setattr__(self, "frames", _as1("DepthTable.frames", self.frames, n, np.int64))
        object.__setattr__(self, "ids", _as1("DepthTable.ids", self.ids, n, np.int64))

    def __len__(self) -> int:
        return len(self.depth)

    def lookup(self, frames: ArrayLike, ids: ArrayLike) -> F64:
        """Depth of each (frame, id) pair (M,), NaN where the table has none."""
        f = np.asarray(frames, dtype=np.int64).reshape(-1)
        i = np.asarray(ids, dtype=np.int64).reshape(-1)
        keys = self.frames.astype(np.int64) * (1 << 32) + self.ids
        q = f * (1 << 32) + i
        order = np.argsort(keys)
        pos = np.clip(np.searchsorted(keys[order], q), 0, max(len(keys) - 1, 0))
        out = np.full(len(q), np.nan)
        if len(keys):
            hit = keys[order][pos] == q
            out[hit] = self.depth[order][pos[hit]]
        return out


def read_gt_depth(path: str | Path) -> DepthTable:
    """Read gt/depth.txt (`frame,id,depth_m`)."""
    p = Path(path)
    arr, text = _load_numeric(p, DEPTH_FIELDS, (3,))
    _check_finite(p, text, arr, DEPTH_FIELDS, range(3))
    frames = _check_int(p, text, arr, DEPTH_FIELDS, 0, 1)
    ids = _check_int(p, text, arr, DEPTH_FIELDS, 1, None)
    _fail_row(p, text, arr[:, 2] <= 0, "depth_m", "must be positive metres", arr, 2)
    _check_unique_pairs(p, text, frames, ids)
    return _built(p, lambda: DepthTable(frames, ids, arr[:, 2]))


def write_gt_depth(path: str | Path, depth: DepthTable) -> Path:
    """Write gt/depth.txt atomically, sorted by (frame, id)."""
    o = np.lexsort((depth.ids, depth.frames))
    cols = [
        format_numbers(depth.frames[o]),
        format_numbers(depth.ids[o]),
        format_numbers(depth.depth[o]),
    ]
    return atomic_write_text(path, _rows_text(cols))


@dataclass(frozen=True, eq=False)
class DetectionTable:
    """det/det.txt: all detections of a sequence.

    Attributes:
        frames: (N,) 1-based frame numbers.
        tlwh: (N, 4) [left, top, width, height] pixels.
        scores: (N,) detector confidence (any scale; MOT15's are 0-100).
        depth: (N,) metres, NaN where absent.
    """

    frames: I64
    tlwh: F64
    scores: F64
    depth: F64 = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        t = _as_tlwh("DetectionTable.tlwh", self.tlwh)
        n = len(t)
        fr = _as1("DetectionTable.frames", self.frames, n, np.int64)
        if (fr < 1).any():
            raise ValueError("DetectionTable.frames must be >= 1")
        s = _as1("DetectionTable.scores", self.scores, n, np.float64)
        if not np.isfinite(s).all():
            raise ValueError("DetectionTable.scores must be finite")
        d = (
            np.full(n, np.nan)
            if self.depth is None
            else _as1("DetectionTable.depth", self.depth, n, np.float64)
        )
        if (d[np.isfinite(d)] <= 0).any() or np.isinf(d).any():
            raise ValueError("DetectionTable.depth must be positive metres or NaN")
        for name, a in (("frames", fr), ("tlwh", t), ("scores", s), ("depth", d)):
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_index", _frames_index(fr))

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def frame_numbers(self) -> I64:
        """Sorted frame numbers that have at least one detection."""
        return self._index[1]  # type: ignore[attr-defined]

    def frame(self, k: int) -> Detections:
        """Detections of 1-based frame `k` (empty when it has none), classes -1."""
        rows = _rows_in(self._index, k)  # type: ignore[attr-defined]
        if not len(rows):
            return Detections.empty()
        return Detections.from_tlwh(self.tlwh[rows], self.scores[rows], depth=self.depth[rows])


def read_det(path: str | Path) -> DetectionTable:
    """Read det/det.txt (7, 10 or 11 columns; see the module docstring)."""
    p = Path(path)
    arr, text = _load_numeric(p, DET_FIELDS, (7, 10, 11))
    _check_finite(p, text, arr, DET_FIELDS, range(7))
    frames = _check_int(p, text, arr, DET_FIELDS, 0, 1)
    _fail_row(p, text, (arr[:, 4] < 0), "width", "must be >= 0", arr, 4)
    _fail_row(p, text, (arr[:, 5] < 0), "height", "must be >= 0", arr, 5)
    depth = np.full(len(arr), np.nan)
    if arr.shape[1] == 11:
        _fail_row(
            p, text, np.isinf(arr[:, 10]), "depth_m", "must be finite metres, -1 or nan", arr, 10
        )
        d = arr[:, 10]
        depth = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    return _built(p, lambda: DetectionTable(frames, arr[:, 2:6], arr[:, 6], depth))


def write_det(path: str | Path, det: DetectionTable) -> Path:
    """Write det/det.txt atomically, sorted by frame (stable): 10 columns, or 11 when any
    detection has a depth (unknown depth then -1)."""
    o = np.argsort(det.frames, kind="stable")
    n = len(o)
    minus = ["-1"] * n
    cols = [
        format_numbers(det.frames[o]),
        minus,
        *(format_numbers(det.tlwh[o, j]) for j in range(4)),
        format_numbers(det.scores[o]),
        minus,
        minus,
        minus,
    ]
    if np.isfinite(det.depth).any():
        cols.append(format_numbers(np.where(np.isfinite(det.depth), det.depth, -1.0)[o]))
    return atomic_write_text(path, _rows_text(cols))


def read_mot_file(path: str | Path) -> tuple[I64, I64, F64, F64]:
    """Read any MOTChallenge-format text file (gt, det or tracker output, 6 to 11 columns).

    Returns:
        frames (N,), ids (N,), tlwh (N, 4) pixels, scores (N,): column 7 (for gt files this
        is the consider flag), or ones when the file has only 6 columns.
    """
    p = Path(path)
    fields = ("frame", "id", "left", "top", "width", "height", "score", "x", "y", "z", "depth_m")
    arr, text = _load_numeric(p, fields, (6, 7, 8, 9, 10, 11))
    _check_finite(p, text, arr, fields, range(min(7, arr.shape[1])))
    frames = _check_int(p, text, arr, fields, 0, 1)
    ids = _check_int(p, text, arr, fields, 1, None)
    scores = arr[:, 6].copy() if arr.shape[1] >= 7 else np.ones(len(arr))
    return frames, ids, arr[:, 2:6].copy(), scores


# --------------------------------------------------------------------------------------------
# tracker output
# --------------------------------------------------------------------------------------------
def write_tracks(
    out_dir: str | Path, tracks: list[Track], image_size: tuple[int, int]
) -> tuple[Path, Path]:
    """Write OUT/tracks.txt (MOTChallenge: frame,id,left,top,width,height,score,-1,-1,-1, boxes
    overlapping the image only) and OUT/tracks.csv (every box, with depth, source, state and
    phone id), both sorted by (frame, track id), both atomic. Returns (txt path, csv path).
    A NaN score is written -1 in tracks.txt and as an empty cell in tracks.csv (and read back
    as NaN); boxes are not clipped to the image. `Track.spread` is not written."""
    out = Path(out_dir)
    width, height = image_size
    if len(tracks):
        ids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
        frames = np.concatenate([t.frames for t in tracks])
        layouts = np.concatenate([t.layouts for t in tracks])
        scores = np.concatenate([t.scores for t in tracks])
        state = np.concatenate([t.states for t in tracks])
        source = np.concatenate([t.sources for t in tracks])
        phone = np.concatenate([t.phone_rows() for t in tracks])
    else:
        ids = frames = np.zeros(0, np.int64)
        layouts, scores = np.zeros((0, 5)), np.zeros(0)
        state = source = np.zeros(0, np.int8)
        phone = np.zeros(0, dtype=object)
    if len(np.unique(ids)) != len(tracks):
        raise ValueError("write_tracks: track ids must be unique")
    bad = [str(p) for p in set(phone.tolist()) if "," in str(p)]
    if bad:
        raise ValueError(f"write_tracks: phone ids must not contain commas: {bad}")
    o = np.lexsort((ids, frames))
    ids, frames, layouts, scores = ids[o], frames[o], layouts[o], scores[o]
    state, source, phone = state[o], source[o], phone[o]
    tlwh = bx.layout_to_tlwh(layouts)
    inside = bx.inside_image(bx.layout_to_xyxy(layouts), width, height)
    if not np.isfinite(tlwh).all():
        raise ValueError("write_tracks: track boxes must be finite")
    m = inside
    n_in = int(m.sum())
    txt_cols = [
        format_numbers(frames[m]),
        format_numbers(ids[m]),
        *(format_numbers(tlwh[m, j]) for j in range(4)),
        format_numbers(np.where(np.isfinite(scores[m]), scores[m], -1.0)),  # unknown: -1
        ["-1"] * n_in,
        ["-1"] * n_in,
        ["-1"] * n_in,
    ]
    state_labels = np.array([s.label for s in State])[state.astype(np.int64)]
    source_labels = np.array([s.label for s in Source])[source.astype(np.int64)]
    csv_cols = [
        format_numbers(frames),
        format_numbers(ids),
        *(format_numbers(tlwh[:, j]) for j in range(4)),
        format_numbers(layouts[:, 4], nan=""),
        format_numbers(scores, nan=""),
        source_labels.tolist(),
        state_labels.tolist(),
        [str(p) for p in phone.tolist()],
    ]
    txt = atomic_write_text(out / "tracks.txt", _rows_text(txt_cols))
    csv = atomic_write_text(
        out / "tracks.csv", ",".join(TRACKS_CSV_HEADER) + "\n" + _rows_text(csv_cols)
    )
    return txt, csv


def read_tracks_csv(path: str | Path) -> list[Track]:
    """Read OUT/tracks.csv back into Tracks (sorted by track id; `spread` is None)."""
    import pandas as pd

    p = Path(path)
    text = read_text(p)
    lines = text.split("\n")
    if not lines[0] or tuple(c.strip() for c in lines[0].split(",")) != TRACKS_CSV_HEADER:
        raise ValueError(f"{p}:1: header must be {','.join(TRACKS_CSV_HEADER)}")
    for i, ln in enumerate(lines[1:], start=2):
        if ln and ln.count(",") != len(TRACKS_CSV_HEADER) - 1:
            raise ValueError(
                f"{p}:{i}: row has {ln.count(',') + 1} fields, expected {len(TRACKS_CSV_HEADER)}"
            )
    numeric = ("frame", "track_id", "left", "top", "width", "height", "depth_m", "score")
    try:
        df = pd.read_csv(
            io.StringIO(text),
            header=0,
            names=list(TRACKS_CSV_HEADER),
            dtype={"source": str, "state": str, "phone_id": str},
            keep_default_na=False,
            na_values={c: ["", "nan"] for c in numeric},
            skip_blank_lines=True,
            quoting=csv.QUOTE_NONE,
            engine="c",
        )
    except (pd.errors.ParserError, ValueError) as exc:  # the checks above should catch all
        raise ValueError(f"{p}: cannot parse as CSV: {one_line(exc)}") from None
    data_lines = np.array([i for i, ln in enumerate(lines[1:], start=2) if ln], np.int64)
    line_no = data_lines[: len(df)]
    num = {}
    for j, c in enumerate(numeric):
        col = df[c].to_numpy()
        if col.dtype.kind in "fiu":  # pandas parsed every cell as a number (or empty)
            vals = col.astype(np.float64)
            missing, text_cell = np.isnan(vals), np.zeros(len(vals), bool)
        else:  # some cell is text: coerce, and name the first that is not a number
            missing = pd.isna(col)
            vals = np.asarray(pd.to_numeric(col, errors="coerce"), np.float64)
            text_cell = np.isnan(vals) & ~missing
        bad = text_cell | np.isinf(vals) | (missing & (j < 6))  # depth_m, score may be empty
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            cell = "" if missing[i] else str(col[i])
            cell = cell if len(cell) <= 40 else cell[:37] + "..."
            what = (
                "is not a number" if text_cell[i] else "is missing" if missing[i] else "is infinite"
            )
            raise ValueError(f"{p}:{line_no[i]}: field {c!r} {what}: {cell!r}")
        num[c] = vals
    for c in ("frame", "track_id"):
        bad = (num[c] != np.round(num[c])) | (np.abs(num[c]) > _MAX_INT)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{p}:{line_no[i]}: field {c!r} must be an integer")
    for c, lo in (("frame", 1), ("width", 0), ("height", 0)):
        bad = num[c] < lo
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{p}:{line_no[i]}: field {c!r} must be >= {lo}, got {num[c][i]:g}")

    def codes(col: str, enum: type[State] | type[Source]) -> NDArray[np.int8]:
        labels = np.char.strip(df[col].to_numpy(str))
        table = {e.label: e.value for e in enum}
        out = np.empty(len(labels), np.int8)
        for lab in map(str, np.unique(labels)):
            if lab not in table:
                i = int(np.flatnonzero(labels == lab)[0])
                shown = lab if len(lab) <= 40 else lab[:37] + "..."
                raise ValueError(
                    f"{p}:{line_no[i]}: field {col!r}: unknown label {shown!r}; "
                    f"expected one of {list(table)}"
                )
            out[labels == lab] = table[lab]
        return out

    state, source = codes("state", State), codes("source", Source)
    frames, tids = num["frame"].astype(np.int64), num["track_id"].astype(np.int64)
    tlwh = np.stack([num["left"], num["top"], num["width"], num["height"]], axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        layouts = bx.tlwh_to_layout(tlwh, num["depth_m"])
    if not np.isfinite(layouts[:, :4]).all():
        i = int(np.flatnonzero(~np.isfinite(layouts[:, :4]).all(axis=1))[0])
        raise ValueError(f"{p}:{line_no[i]}: the box is too large (its corners overflow)")
    scores = num["score"]
    phones = np.char.strip(df["phone_id"].to_numpy(str))
    tracks: list[Track] = []
    for tid in np.unique(tids):
        rows = np.flatnonzero(tids == tid)
        rows = rows[np.argsort(frames[rows], kind="stable")]
        mine = phones[rows]
        # the track's phone: its most frequent non-empty id; the per-frame ids are kept
        # where they vary along the track (`Track.phones`)
        named, counts = np.unique(mine[mine != ""], return_counts=True)
        phone_id = str(named[np.argmax(counts)]) if len(named) else None
        per_frame = None if (mine == (phone_id or "")).all() else mine.astype(object)
        if len(rows) > 1 and (np.diff(frames[rows]) == 0).any():
            k = int(np.flatnonzero(np.diff(frames[rows]) == 0)[0])
            raise ValueError(
                f"{p}:{line_no[rows[k + 1]]}: track {tid} repeats frame {frames[rows[k]]}"
            )
        r = rows
        try:
            track = Track(int(tid), frames[r], layouts[r], scores[r], state[r], source[r],
                          phone_id, phones=per_frame)  # fmt: skip
        except ValueError as exc:
            raise ValueError(f"{p}:{line_no[r[0]]}: {one_line(exc)}") from None
        tracks.append(track)
    return tracks


# --------------------------------------------------------------------------------------------
# the sequence folder
# --------------------------------------------------------------------------------------------
@dataclass(eq=False, repr=False)
class Sequence:
    """One sequence folder, opened. Optional parts are None when their file is absent.

    Attributes:
        path, info (SeqInfo), camera (CameraModel | None), gt (GroundTruth | None),
        gt_depth (DepthTable | None), det (DetectionTable | None), imu (ImuTable | None),
        wifi (WifiTable | None), owners ({phone_id: gt id} | None).
    """

    path: Path
    info: SeqInfo
    camera: CameraModel | None = None
    gt: GroundTruth | None = None
    gt_depth: DepthTable | None = None
    det: DetectionTable | None = None
    imu: ImuTable | None = None
    wifi: WifiTable | None = None
    owners: dict[str, int] | None = None

    def __post_init__(self) -> None:
        self._video: VideoReader | None = None
        self._images: ImageFolderReader | None = None
        self._num_frames = self.info.seq_length
        if self.info.video:
            vp = self.path / self.info.video
            if vp.is_file():
                self._video = VideoReader(vp)
                n = self._video.frame_count
                if n != self.info.seq_length:
                    warnings.warn(
                        f"{vp}: video has {n} frames but seqinfo.ini says seqLength="
                        f"{self.info.seq_length}; using the first {min(n, self.info.seq_length)}",
                        UserWarning,
                        stacklevel=3,
                    )
                    self._num_frames = min(n, self.info.seq_length)
            else:
                fallback = (self.path / self.info.im_dir).is_dir()
                warnings.warn(
                    f"{self.path / 'seqinfo.ini'}: video={self.info.video} not found"
                    + (f"; reading frames from {self.info.im_dir}/" if fallback else ""),
                    UserWarning,
                    stacklevel=3,
                )
        if self._video is None and (self.path / self.info.im_dir).is_dir():
            self._images = ImageFolderReader(
                self.path / self.info.im_dir, self.info.im_ext, self.info.seq_length
            )

    @classmethod
    def open(cls, path: str | Path) -> Sequence:
        """Read a sequence folder: seqinfo.ini is required, every other file optional."""
        p = Path(path)
        if not p.is_dir():
            raise FileNotFoundError(f"sequence folder not found: {p}")
        info = read_seqinfo(p / "seqinfo.ini")

        def opt(rel: str, reader: Callable[[Path], _T]) -> _T | None:
            f = p / rel
            return reader(f) if f.is_file() else None

        seq = cls(
            path=p,
            info=info,
            camera=opt("camera.json", read_camera),
            gt=opt("gt/gt.txt", read_gt),
            gt_depth=opt("gt/depth.txt", read_gt_depth),
            det=opt("det/det.txt", read_det),
            imu=opt("phones/imu.csv", read_imu),
            wifi=opt("phones/wifi.csv", read_wifi),
            owners=opt("phones/owners.csv", read_owners),
        )
        seq._check_owners()
        return seq

    def _check_owners(self) -> None:
        if not self.owners:
            return
        have: set[str] = set()
        for table in (self.imu, self.wifi):
            if table is not None:
                have.update(np.unique(table.phone_ids).tolist())
        silent = sorted(set(self.owners) - have)
        if silent:
            warnings.warn(
                f"{self.path / 'phones/owners.csv'}: phone(s) {silent} have no IMU or Wi-Fi rows; "
                "kept in owners, absent from phones()",
                UserWarning,
                stacklevel=3,
            )
        if self.gt is not None:
            gt_ids = set(np.unique(self.gt.ids).tolist())
            orphan = sorted(k for k, v in self.owners.items() if v not in gt_ids)
            if orphan:
                warnings.warn(
                    f"{self.path / 'phones/owners.csv'}: phone(s) {orphan} belong to gt ids "
                    "that never occur in gt/gt.txt",
                    UserWarning,
                    stacklevel=3,
                )

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}={v}" for k, v in self.summary().items() if k != "name")
        return f"Sequence({self.info.name!r}, {parts})"

    def summary(self) -> dict[str, object]:
        """Counts for a report: frames, frame rate, image size, ground-truth boxes / ids /
        frames with boxes, detections, IMU and Wi-Fi rows, phones, owners (0 where absent)."""
        phones: set[str] = set()
        for table in (self.imu, self.wifi):
            if table is not None:
                phones.update(np.unique(table.phone_ids).tolist())
        gt = self.gt
        return {
            "name": self.info.name,
            "frames": self.num_frames,
            "frame_rate": self.info.frame_rate,
            "image_size": self.info.image_size,
            "has_frames": self.has_frames,
            "gt_boxes": 0 if gt is None else len(gt),
            "gt_ids": 0 if gt is None else len(np.unique(gt.ids)),
            "gt_frames": 0 if gt is None else len(gt.frame_numbers),
            "det_boxes": 0 if self.det is None else len(self.det),
            "imu_rows": 0 if self.imu is None else len(self.imu),
            "wifi_rows": 0 if self.wifi is None else len(self.wifi),
            "phones": len(phones),
            "owners": 0 if self.owners is None else len(self.owners),
        }

    # -- frames ---------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.info.name

    @property
    def num_frames(self) -> int:
        """Frames that can be read (seqLength, or fewer when the video is shorter)."""
        return self._num_frames

    @property
    def has_frames(self) -> bool:
        return self._video is not None or self._images is not None

    @property
    def image_size(self) -> tuple[int, int]:
        return self.info.image_size

    def frame_time(self, k: int) -> float:
        """Seconds of 1-based frame `k`: (k - 1) / frameRate."""
        return (k - 1) / self.info.frame_rate

    def frame_times(self) -> F64:
        """(num_frames,) seconds of frames 1..num_frames."""
        return np.arange(self.num_frames, dtype=np.float64) / self.info.frame_rate

    def read_frame(self, k: int) -> NDArray[np.uint8]:
        """Frame number `k` (1-based) as (H, W, 3) BGR uint8, read on demand."""
        if not self.has_frames:
            where = self.info.video or f"{self.info.im_dir}/"
            raise FileNotFoundError(f"{self.path}: no frames ({where} not found)")
        if not 1 <= k <= self._num_frames:
            src = self._video.path if self._video is not None else self.path / self.info.im_dir
            raise IndexError(f"{src}: frame {k} out of range 1..{self._num_frames}")
        if self._video is not None:
            return self._video.read(k - 1)
        assert self._images is not None
        return self._images.read(k)

    def skip_frame(self, k: int) -> None:
        """Frame `k` (1-based) will not be read: a video passes over it without decoding
        (`VideoReader.skip`), keeping sequential reads cheap; image folders need nothing."""
        if self._video is not None and 1 <= k <= self._num_frames:
            self._video.skip(k - 1)

    def close(self) -> None:
        if self._video is not None:
            self._video.close()

    # -- phones -------------------------------------------------------------------------
    def phones(self, clock_offset: float | Mapping[str, float] = 0.0) -> PhoneStream | None:
        """The phone stream (None when the folder has no phone data)."""
        if self.imu is None and self.wifi is None:
            return None
        return PhoneStream(self.imu, self.wifi, clock_offset)

    def phone_series(
        self, clock_offset: float | Mapping[str, float] = 0.0, max_wifi_age_s: float = 1.0
    ) -> PhoneSeries | None:
        """Phones resampled onto every frame time (None without phone data)."""
        stream = self.phones(clock_offset)
        if stream is None:
            return None
        return stream.on_frames(
            self.frame_times(),
            max_wifi_age_s=max_wifi_age_s,
            frame_interval_s=1.0 / self.info.frame_rate,
        )


def write_sequence(
    path: str | Path,
    info: SeqInfo,
    *,
    camera: CameraModel | None = None,
    gt: GroundTruth | None = None,
    gt_depth: DepthTable | None = None,
    det: DetectionTable | None = None,
    imu: ImuTable | None = None,
    wifi: WifiTable | None = None,
    owners: Mapping[str, int] | None = None,
) -> Path:
    """Write a sequence folder: seqinfo.ini and each part given (frames are written separately,
    with `VideoWriter(path / 'video.mp4', ...)` or cv2.imwrite into img1/). Each file atomic."""
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    write_seqinfo(p / "seqinfo.ini", info)
    if camera is not None:
        write_camera(p / "camera.json", camera)
    if gt is not None:
        write_gt(p / "gt" / "gt.txt", gt)
    if gt_depth is not None:
        write_gt_depth(p / "gt" / "depth.txt", gt_depth)
    if det is not None:
        write_det(p / "det" / "det.txt", det)
    if imu is not None:
        write_imu(p / "phones" / "imu.csv", imu)
    if wifi is not None:
        write_wifi(p / "phones" / "wifi.csv", wifi)
    if owners is not None:
        write_owners(p / "phones" / "owners.csv", owners)
    return p

"""Precomputed detections: det/det.txt of a sequence (public or any detector's boxes).

File parsing belongs to `trackfuse.io.datasets` (`read_det`: MOT15 and MOT16+ forms, 7, 10 or
11 columns, the 11th an optional depth in metres); this module only serves the table frame
by frame through the `Detector` protocol.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from trackfuse.io.datasets import DetectionTable, Sequence, read_det
from trackfuse.types import Detections

__all__ = ["FileDetector"]


def rank_scores(all_scores: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """A map from detection scores to their mid-rank among `all_scores` (N,), in (0, 1).

    Detection files on another scale (MOT15's public ACF scores run about -1..140) are mapped
    so that the tracker's thresholds (high 0.5, new-track 0.8) mean "the top half" and "the
    top fifth" of that file's boxes. Used by `trackfuse track` and the benchmark alike.
    """
    ref = np.sort(np.asarray(all_scores, dtype=np.float64))
    n = max(len(ref), 1)

    def norm(s: np.ndarray) -> np.ndarray:
        lo = np.searchsorted(ref, s, side="left")
        hi = np.searchsorted(ref, s, side="right")
        return (lo + hi) / (2.0 * n)

    return norm


class FileDetector:
    """Serves the rows of a `DetectionTable` for each frame number; the image is not used.

    Args:
        table: the sequence's detections (`Sequence.det` or `read_det(path)`).
        min_score: rows scoring below this are dropped (default keeps all). Scores keep the
            file's scale (MOT15 public detections run 0-100, others 0-1), so a threshold must
            be chosen per file; raising it removes false positives and weak true boxes.

    `detect(frame, frame_index)`: `frame` may be anything (None included) and is ignored;
    `frame_index` is the 1-based frame number; frames without rows give empty Detections.
    Classes are -1 (det.txt does not say), depth from the 11th column or NaN.
    """

    def __init__(self, table: DetectionTable, *, min_score: float = -np.inf) -> None:
        if not isinstance(table, DetectionTable):
            raise TypeError(f"FileDetector needs a DetectionTable, got {type(table).__name__}")
        if np.isnan(min_score):
            raise ValueError("FileDetector: min_score must not be NaN")
        self.table = table
        self.min_score = float(min_score)

    @classmethod
    def from_sequence(cls, sequence: Sequence, *, min_score: float = -np.inf) -> FileDetector:
        """The detections of an opened sequence; FileNotFoundError when it has no det/det.txt."""
        if sequence.det is None:
            raise FileNotFoundError(f"{Path(sequence.path) / 'det' / 'det.txt'} not found")
        return cls(sequence.det, min_score=min_score)

    @classmethod
    def from_path(cls, path: str | os.PathLike[str], *, min_score: float = -np.inf) -> FileDetector:
        """From a det.txt file or a sequence folder (its det/det.txt)."""
        p = Path(path)
        if p.is_dir():
            p = p / "det" / "det.txt"
        if not p.is_file():
            raise FileNotFoundError(f"detection file not found: {p}")
        return cls(read_det(p), min_score=min_score)

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        if isinstance(frame_index, bool) or not isinstance(frame_index, (int, np.integer)):
            raise TypeError(f"frame_index must be an int, got {type(frame_index).__name__}")
        if frame_index < 1:
            raise ValueError(f"frame_index is 1-based (MOTChallenge), got {frame_index}")
        dets = self.table.frame(int(frame_index))
        if self.min_score > -np.inf and len(dets):
            dets = dets[dets.scores >= self.min_score]
        return dets


class ScoreNormalized:
    """Wraps a detector and maps its scores through `norm` (e.g. `rank_scores(file_scores)`).

    `detect(frame, frame_index)` returns the inner detections with scores `norm(scores)`.
    `.detector` is the wrapped one (as `WithDepth` does), so callers can find a FileDetector.
    """

    def __init__(self, detector: object, norm: Callable[[np.ndarray], np.ndarray]) -> None:
        self.detector = detector
        self.norm = norm

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        d = self.detector.detect(frame, frame_index)  # type: ignore[attr-defined]
        if not len(d):
            return d
        return Detections(d.boxes, self.norm(d.scores), d.classes, d.depth)


def base_file_detector(detector: object) -> FileDetector | None:
    """The FileDetector inside wrappers (WithDepth, ScoreNormalized), or None."""
    base = detector
    while not isinstance(base, FileDetector) and hasattr(base, "detector"):
        base = base.detector
    return base if isinstance(base, FileDetector) else None


def normalize_scores(detector: object, score_norm: str = "auto", where: object = "") -> object:
    """Put a detector's scores on the tracker's 0-1 scale.

    Args:
        detector: any Detector (possibly wrapped).
        score_norm: "auto" keeps a detection file whose scores lie in [0, 1] and maps any
            other scale (MOT15's public ACF scores run about -1..140) to its mid-rank within
            the file; "rank" always ranks; "none" keeps raw scores (with a warning when off
            scale). Image detectors already give 0-1 scores and are returned as they are.
        where: the sequence path, for messages.

    Raises:
        ValueError: an unknown mode, or "rank" without a detection file.
    """
    import warnings

    if score_norm not in ("auto", "none", "rank"):
        raise ValueError(f"score_norm must be auto, none or rank, got {score_norm!r}")
    base = base_file_detector(detector)
    if base is None:
        if score_norm == "rank":
            raise ValueError("--score-norm rank needs a detection file (the whole file's scores)")
        return detector
    scores = base.table.scores
    off_scale = bool(len(scores)) and (scores.min() < 0.0 or scores.max() > 1.0)
    if score_norm == "rank" or (score_norm == "auto" and off_scale):
        return ScoreNormalized(detector, rank_scores(scores))
    if off_scale:
        warnings.warn(
            f"{where}: detection scores outside [0, 1] ({scores.min():g}..{scores.max():g}) "
            "used raw (--score-norm none); the tracker's thresholds assume 0-1 scores",
            UserWarning,
            stacklevel=2,
        )
    return detector

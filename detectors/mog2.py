"""Background subtraction for static cameras: OpenCV MOG2 -> foreground blobs -> person boxes.

Pipeline per frame (all at `process_scale` of the input, boxes mapped back to input pixels):

1. `cv2.BackgroundSubtractorMOG2.apply` gives a mask: 255 foreground, 127 shadow (with
   `detect_shadows=True`), 0 background. Shadows are thresholded out (only 255 is kept), so a
   person's cast shadow does not widen the box.
2. Morphology: an opening (removes speckle noise smaller than `open_kernel_px`) then a
   closing (fills holes and joins limbs closer than `close_kernel_px`), elliptic kernels.
3. Connected components (8-connected) -> bounding boxes; boxes are kept if their area is at least
   `min_area_px` (at input scale) and at most `max_area_fraction` of the image (a whole-frame
   blob is an illumination change, not a person), and their aspect height / width lies in
   [`min_aspect`, `max_aspect`]; boxes thinner than `box_aspect` are widened to it.
4. Optional splitting of merged blobs (`split_merged`), for blobs wider than
   `split_max_aspect`: people side by side are cut apart at the valleys between their heads
   in the column profile of the blob's top quarter (`valley_ratio`); a blob without such
   valleys but wider than `split_width_factor` people of aspect `person_aspect` is cut at
   the minima of its column profile into round(width * person_aspect / height) pieces. Each
   piece is re-boxed to its own foreground. People one behind the other stay one box.

Before 4, a small blob just above a taller one (a head cut off at the neck) is merged into
it (`head_gap_fraction`).

Score: the foreground fill of the blob's box before widening (fraction of its pixels that
are foreground) divided by `full_fill` and clipped to [0, 1]; a walking silhouette fills about half of its box, so
it scores about 1, while thin or ragged noise blobs score low.

Warm-up: MOG2 needs frames to learn the background. The first `warmup_frames` frames the
detector is given only train the model, at OpenCV's fast automatic rate 1 / (2 n) for the
n-th frame, and return no detections (MOG2's first masks are mostly foreground; people in
the first frame leave "ghosts" that this fast learning absorbs within a few frames once they
walk on). About 1 s of frames (the default 25) suffices at walking speed.

Afterwards the model adapts at `learning_rate` (1 / `history` by default): a new colour
becomes background after about 0.1 * `history` frames (MOG2's background ratio 0.9), so a
person who stands still that long fades, and so does a ghost left by a person who stood
still through the warm-up. Such ghosts are not reported (`suppress_ghosts`): along a real
person's outline the frame has stronger edges than the background model, along a ghost's
outline the background model has (it still holds the person's image).
The detector is stateful: call it on consecutive frames of one camera, in order; a change
of frame size raises ValueError (use `reset()` between videos).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from trackfuse.config import Config, bounded
from trackfuse.detectors.base import PERSON_CLASS, as_bgr_uint8
from trackfuse.types import Detections

__all__ = ["MOG2Config", "MOG2Detector"]


# MOG2Config fields whose lower bound is open (value > lo): checked after the
# `bounded` check, which is closed.
_OPEN_BELOW = (
    "var_threshold",
    "process_scale",
    "max_area_fraction",
    "min_aspect",
    "person_aspect",
    "split_width_factor",
    "split_max_aspect",
    "full_fill",
)


@dataclass(frozen=True, kw_only=True)
class MOG2Config(Config):
    """Settings of `MOG2Detector` (see the module docstring for the pipeline).

    Attributes:
        history: frames the background model remembers. Raising it adapts more slowly to
            lighting changes but keeps people who pause in the foreground longer.
        var_threshold: squared Mahalanobis distance for a pixel to be foreground. Raising
            it ignores more noise but loses low-contrast people.
        detect_shadows: let MOG2 mark shadows (value 127) so they can be removed.
        learning_rate: MOG2 learning rate per frame after the warm-up; None uses 1 / history,
            -1 OpenCV's automatic rate 1 / min(2 * frames seen, history) (fast at first:
            slow or uniformly coloured people then fade into the background). During the
            warm-up the automatic rate is always used, so the background is learned quickly.
        warmup_frames: frames (>= 1) that only train the model (no detections) at the start;
            MOG2's first mask is all foreground.
        process_scale: the frame is resized by this factor before subtraction (0 < s <= 1);
            lowering it is faster but loses small people.
        open_kernel_px / close_kernel_px: morphology kernel sizes (pixels at process
            scale, 0 disables). A bigger opening removes more noise and thin limbs; a bigger
            closing fills more holes but merges people walking close together.
        min_area_px: smallest kept box area, input pixels squared. Raising it drops noise
            blobs and distant (small) people.
        max_area_fraction: largest kept box area as a fraction of the image.
        min_aspect / max_aspect: kept blob height / width range. A walking person's
            silhouette is 2-4 from the side, up to about 10 from the front or back.
        box_aspect: reported boxes thinner than this height / width are widened about
            their centre to it, as person annotations are (MOTChallenge and COCO boxes hold
            the swing of arms and legs: height / width 2.5-3); None reports silhouettes.
        head_gap_fraction: a blob at most half as tall as the blob below it, within its
            columns and at most this fraction of its height above it, is merged into it
            (heads cut at the neck by the opening); 0 disables. Raising it also merges a far
            person standing just above a near person's head in the image.
        suppress_ghosts: drop blobs whose outline has stronger edges in the background model
            than in the frame: "ghosts" left where a person stood while being learned into
            the background, then walked away (see `_ghosts`).
        split_merged: cut merged blobs apart (step 4 of the module docstring).
        person_aspect: the height / width of one person's box, used for splitting.
        split_width_factor: how many people wide a blob must be before it is split; raising
            it splits less often (fewer wrong cuts of wide single people, more merged pairs).
        split_max_aspect: only blobs wider than this height / width are examined for
            splitting (a single walking person is thinner).
        valley_ratio: a gap between two heads is cut when its foreground column count is at
            most this fraction of the smaller head's. Raising it splits more (also single
            people with raised arms); lowering it leaves more pairs merged.
        full_fill: the foreground fill at which the score reaches 1.
    """

    history: int = bounded(500, 1, 1_000_000, "frames the background model remembers", integer=True)
    var_threshold: float = bounded(
        16.0, 0.0, 1e6, "squared Mahalanobis distance for foreground, > 0"
    )
    detect_shadows: bool = True
    learning_rate: float | None = None
    warmup_frames: int = bounded(25, 1, 1_000_000, "frames that only train the model", integer=True)
    process_scale: float = bounded(1.0, 0.0, 1.0, "resize factor before subtraction, > 0")
    open_kernel_px: int = bounded(
        3, 0, 1_000_000, "opening kernel, pixels at process scale", integer=True
    )
    close_kernel_px: int = bounded(
        9, 0, 1_000_000, "closing kernel, pixels at process scale", integer=True
    )
    min_area_px: float = bounded(150.0, 0.0, 1e9, "smallest kept box area, input px^2")
    max_area_fraction: float = bounded(
        0.5, 0.0, 1.0, "largest kept box area, fraction of the image, > 0"
    )
    min_aspect: float = bounded(0.8, 0.0, 1e6, "smallest kept blob height / width, > 0")
    max_aspect: float = bounded(12.0, 0.0, 1e6, "largest kept blob height / width")
    box_aspect: float | None = 3.0
    head_gap_fraction: float = bounded(
        0.25, 0.0, 1.0, "head-merge gap, fraction of the lower blob's height"
    )
    suppress_ghosts: bool = True
    split_merged: bool = True
    person_aspect: float = bounded(2.6, 0.0, 1e6, "one person's box height / width, > 0")
    split_width_factor: float = bounded(
        1.6, 1.0, 1e6, "people wide a blob must be to be split, > 1"
    )
    split_max_aspect: float = bounded(
        3.0, 0.0, 1e6, "height / width below which blobs are examined for splitting, > 0"
    )
    valley_ratio: float = bounded(
        0.5, 0.0, 1.0, "cut when a gap's column count is at most this fraction of a head's"
    )
    full_fill: float = bounded(0.5, 0.0, 1.0, "foreground fill at which the score is 1, > 0")

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        for name in _OPEN_BELOW:  # these must exceed their lower bound, not just reach it
            value, lo = getattr(self, name), self.__dataclass_fields__[name].metadata["min"]
            if not value > lo:
                raise ValueError(f"MOG2Config.{name}={value} must be > {lo}")
        if not self.min_aspect <= self.max_aspect:
            raise ValueError(
                f"MOG2Config needs min_aspect <= max_aspect, got {self.min_aspect} > "
                f"{self.max_aspect}"
            )
        lr = self.learning_rate
        if not (lr is None or lr == -1.0 or 0.0 <= lr <= 1.0):
            raise ValueError(
                f"MOG2Config.learning_rate must be None, -1 (auto) or in [0, 1], got {lr}"
            )
        b = self.box_aspect
        if not (b is None or b > 0):
            raise ValueError(f"MOG2Config.box_aspect must be None or > 0, got {b}")


class MOG2Detector:
    """Moving-person boxes from a static camera by background subtraction (stateful).

    `detect(frame, frame_index)` -> Detections (classes 0 = person, depth NaN). `None` or
    zero-size frames return no detections and leave the background model untouched.
    """

    def __init__(self, config: MOG2Config | None = None, **overrides: object) -> None:
        base = config or MOG2Config()
        if overrides:
            base = MOG2Config(**{**base.__dict__, **overrides})  # type: ignore[arg-type]
        self.config = base
        self.reset()

    def reset(self) -> None:
        """Forget the background model (start of a new video)."""
        c = self.config
        self._subtractor = cv2.createBackgroundSubtractorMOG2(
            history=c.history, varThreshold=c.var_threshold, detectShadows=c.detect_shadows
        )
        self._frames_seen = 0
        self._shape: tuple[int, int] | None = None
        self.last_mask: NDArray[np.uint8] | None = None  # cleaned foreground, process scale

    def detect(self, frame: np.ndarray | None, frame_index: int) -> Detections:
        img = as_bgr_uint8(frame)
        if img is None:
            return Detections.empty()
        h, w = img.shape[:2]
        if self._shape is None:
            self._shape = (h, w)
        elif self._shape != (h, w):
            raise ValueError(
                f"MOG2Detector: frame {frame_index} is {w}x{h} but earlier frames were "
                f"{self._shape[1]}x{self._shape[0]}; call reset() for a new video"
            )
        c = self.config
        s = c.process_scale
        small = img if s == 1.0 else cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        self._frames_seen += 1
        warming_up = self._frames_seen <= c.warmup_frames
        rate = c.learning_rate if c.learning_rate is not None else 1.0 / c.history
        raw = self._subtractor.apply(small, learningRate=-1.0 if warming_up else rate)
        # Shadows are 127, foreground 255: keep only the latter.
        fg = np.where(raw > 200, np.uint8(255), np.uint8(0))
        fg = _morphology(fg, c.open_kernel_px, c.close_kernel_px)
        self.last_mask = fg
        if warming_up:
            return Detections.empty()
        boxes, fill = _blob_boxes(fg, c, c.max_area_fraction * fg.size)
        if c.suppress_ghosts and len(boxes):
            ghost = _ghosts(small, self._subtractor.getBackgroundImage(), fg, boxes)
            boxes, fill = boxes[~ghost], fill[~ghost]
        boxes = boxes / s
        area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        bw = boxes[:, 2] - boxes[:, 0]
        aspect = (boxes[:, 3] - boxes[:, 1]) / np.maximum(bw, 1e-9)
        keep = (
            (area >= c.min_area_px)
            & (area <= c.max_area_fraction * h * w)
            & (aspect >= c.min_aspect)
            & (aspect <= c.max_aspect)
        )
        boxes, fill = boxes[keep], fill[keep]
        if c.box_aspect is not None and len(boxes):
            boxes = _widen(boxes, c.box_aspect, w)
        scores = np.clip(fill / c.full_fill, 0.0, 1.0)
        order = np.argsort(-scores, kind="stable")
        return Detections(
            boxes[order], scores[order], np.full(len(order), PERSON_CLASS, dtype=np.int64)
        )


def _widen(boxes: NDArray, box_aspect: float, width: int) -> NDArray:
    """Widen boxes (K, 4) thinner than height / width = `box_aspect` about their centre."""
    out = boxes.copy()
    h = out[:, 3] - out[:, 1]
    cx = (out[:, 0] + out[:, 2]) / 2.0
    half = np.maximum(out[:, 2] - out[:, 0], h / box_aspect) / 2.0
    out[:, 0] = np.clip(cx - half, 0.0, width)
    out[:, 2] = np.clip(cx + half, 0.0, width)
    return out


def _morphology(fg: NDArray[np.uint8], open_px: int, close_px: int) -> NDArray[np.uint8]:
    if open_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px))
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, k)
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px))
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, k)
    return fg


def _blob_boxes(fg: NDArray[np.uint8], c: MOG2Config, max_area: float) -> tuple[NDArray, NDArray]:
    """Connected foreground blobs -> (K, 4) xyxy boxes (process scale) and (K,) fill ratios.

    Heads cut off by the neck are merged back (`_attach_heads`); blobs whose box exceeds
    `max_area` (process pixels) are dropped before any splitting.
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n <= 1:
        return np.zeros((0, 4)), np.zeros(0)
    xywh = stats[1:, :4].astype(np.float64)
    boxes = np.concatenate([xywh[:, :2], xywh[:, :2] + xywh[:, 2:]], axis=1)  # (K, 4)
    group = _attach_heads(boxes, c.head_gap_fraction) if c.head_gap_fraction > 0 else None
    out_boxes: list[NDArray] = []
    out_fill: list[NDArray] = []
    for g in range(n - 1) if group is None else np.unique(group):
        members = np.array([g]) if group is None else np.flatnonzero(group == g)
        x1, y1 = boxes[members, :2].min(axis=0).astype(int)
        x2, y2 = boxes[members, 2:].max(axis=0).astype(int)
        bw, bh = x2 - x1, y2 - y1
        if bw * bh > max_area:
            continue
        blob = np.isin(labels[y1:y2, x1:x2], members + 1)
        cuts: list[int] = []
        if c.split_merged and bh > 0 and bh / bw < c.split_max_aspect:
            cuts = _head_valley_cuts(blob, c.valley_ratio)
            people_wide = bw * c.person_aspect / bh
            if not cuts and people_wide >= c.split_width_factor:
                cuts = _even_cuts(blob, int(round(people_wide)))
        if not cuts:
            out_boxes.append(np.array([[x1, y1, x2, y2]], dtype=np.float64))
            out_fill.append(np.array([stats[members + 1, 4].sum() / float(bw * bh)]))
            continue
        b, f = _split_blob(blob, cuts)
        b[:, 0::2] += x1
        b[:, 1::2] += y1
        out_boxes.append(b)
        out_fill.append(f)
    if not out_boxes:
        return np.zeros((0, 4)), np.zeros(0)
    return np.concatenate(out_boxes), np.concatenate(out_fill)


def _ghosts(
    frame: NDArray[np.uint8], background: NDArray[np.uint8], fg: NDArray[np.uint8], boxes: NDArray
) -> NDArray[np.bool_]:
    """(K,) True for blobs whose outline is sharper in the background model than in the frame.

    frame, background: (h, w, 3) BGR at process scale; fg: (h, w) cleaned mask; boxes (K, 4).
    The outline is the blob's one-pixel inner border; edge strength is the mean Sobel
    gradient magnitude of the grey image there.
    """
    h, w = fg.shape
    out = np.zeros(len(boxes), dtype=bool)
    kernel = np.ones((3, 3), np.uint8)
    for i, (x1, y1, x2, y2) in enumerate(boxes.astype(int)):
        x1, y1, x2, y2 = max(x1 - 1, 0), max(y1 - 1, 0), min(x2 + 1, w), min(y2 + 1, h)
        mask = fg[y1:y2, x1:x2]
        border = (mask > 0) & (cv2.erode(mask, kernel) == 0)
        if border.sum() < 8:
            continue
        strength = []
        for img in (frame, background):
            grey = cv2.cvtColor(img[y1:y2, x1:x2], cv2.COLOR_BGR2GRAY).astype(np.float32)
            gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
            strength.append(float(np.hypot(gx, gy)[border].mean()))
        out[i] = strength[1] > strength[0]
    return out


def _attach_heads(boxes: NDArray, gap_fraction: float) -> NDArray[np.int64]:
    """Group each small blob sitting just above a taller one with it -> (K,) group labels.

    Blob i joins blob j (the "body") when i is at most half as tall as j, at least half of
    i's width lies within j's columns, and the gap between i's bottom and j's top is at most
    `gap_fraction` of j's height (a head separated at the neck, a hat). Vectorised over pairs.
    """
    k = len(boxes)
    group = np.arange(k)
    if k < 2:
        return group
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    overlap = np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(
        boxes[:, None, 0], boxes[None, :, 0]
    )  # (K, K) column overlap of i (rows) with j (columns)
    gap = boxes[None, :, 1] - boxes[:, None, 3]  # j's top minus i's bottom
    ok = (
        (h[:, None] <= 0.5 * h[None, :])
        & (overlap >= 0.5 * w[:, None])
        & (gap <= gap_fraction * h[None, :])
        & (gap >= -0.5 * h[:, None])  # i mostly above j's top
    )
    np.fill_diagonal(ok, False)
    for i in np.flatnonzero(ok.any(axis=1)):
        cand = np.flatnonzero(ok[i])
        group[i] = cand[np.argmax(h[cand])]  # the tallest body below
    # Resolve chains (a hat on a head on a body) to their root.
    for _ in range(k):
        nxt = group[group]
        if (nxt == group).all():
            break
        group = nxt
    return group


def _head_valley_cuts(blob: NDArray[np.bool_], valley_ratio: float) -> list[int]:
    """Columns between people standing side by side in one blob, from their heads.

    The foreground column profile of the blob's top quarter (heads and necks, which stay
    apart when legs and bags touch) is smoothed; between two peaks at least h / 8 apart, each
    at least 30 % of the highest, the lowest column is a cut when it is at most
    `valley_ratio` of the lower peak. Returns the cut columns (sorted, possibly none).
    """
    from scipy.signal import find_peaks

    h, w = blob.shape
    top = blob[: max(1, int(round(0.25 * h)))]
    width = max(3, (w // 12) | 1)
    profile = np.convolve(top.sum(axis=0).astype(np.float64), np.ones(width) / width, "same")
    if profile.max() <= 0:
        return []
    peaks, _ = find_peaks(
        np.concatenate([[0.0], profile, [0.0]]),
        height=0.3 * profile.max(),
        distance=max(1, h // 8),
    )
    peaks = peaks - 1
    cuts = []
    for a, b in zip(peaks[:-1], peaks[1:]):
        valley = a + int(np.argmin(profile[a : b + 1]))
        if profile[valley] <= valley_ratio * min(profile[a], profile[b]):
            cuts.append(valley)
    return cuts


def _even_cuts(blob: NDArray[np.bool_], pieces: int) -> list[int]:
    """`pieces - 1` cuts, each at the lowest column count within +-1/3 piece width of the
    evenly spaced position."""
    w = blob.shape[1]
    profile = np.convolve(blob.sum(axis=0).astype(np.float64), np.ones(3) / 3.0, mode="same")
    step = w / pieces
    cuts = [0]
    for i in range(1, pieces):
        centre = i * step
        lo = max(cuts[-1] + 1, int(centre - step / 3))
        hi = min(w - 1, int(centre + step / 3) + 1)
        cuts.append(lo + int(np.argmin(profile[lo:hi])) if hi > lo else int(centre))
    return cuts[1:]


def _split_blob(blob: NDArray[np.bool_], cuts: list[int]) -> tuple[NDArray, NDArray]:
    """Cut a (h, w) blob mask at the given columns; each piece is re-boxed to its own
    foreground. Returns boxes (K, 4) relative to the blob's corner and their fill ratios
    (K,); empty pieces are dropped.
    """
    w = blob.shape[1]
    edges = [0, *cuts, w]
    boxes, fills = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        part = blob[:, a:b]
        rows = np.flatnonzero(part.any(axis=1))
        cols = np.flatnonzero(part.any(axis=0))
        if len(rows) == 0:
            continue
        x1, x2 = a + cols[0], a + cols[-1] + 1
        y1, y2 = rows[0], rows[-1] + 1
        boxes.append([x1, y1, x2, y2])
        fills.append(part[y1:y2, cols[0] : cols[-1] + 1].sum() / float((x2 - x1) * (y2 - y1)))
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4), np.asarray(fills, dtype=np.float64)

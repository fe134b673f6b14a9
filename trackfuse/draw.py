"""Annotated frames and videos of tracks (OpenCV drawing; kept out of the tracker).

How a box is drawn says what it is:
- observed (matched to a detection): solid, 2 px, in the track's colour;
- occluded (hidden, inside the image): dashed, 1 px;
- out_of_view: dashed, 1 px, clipped to the image edge, with an arrow towards where it is;
- source `predicted` (a gap filler wrote it): dashed with longer dashes; a spread, when
  present, is drawn as a thin box grown by one standard deviation.
The label reads `id state [phone]`, state as o (observed), occ, oov. Colours are a stable
function of the id (golden-ratio hues), so an id keeps its colour across frames and runs.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable, Iterable
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.types import Source, State, Track

__all__ = ["draw_tracks", "frame_rows", "render_video", "track_colour"]

_STATE_TEXT = {int(State.OBSERVED): "o", int(State.OCCLUDED): "occ", int(State.OUT_OF_VIEW): "oov"}


def track_colour(track_id: int) -> tuple[int, int, int]:
    """A stable, well-spread BGR colour for a track id."""
    hue = (int(track_id) * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 0.95)
    return int(b * 255), int(g * 255), int(r * 255)


def _dashed_rect(
    img: NDArray[np.uint8],
    p1: tuple[int, int],
    p2: tuple[int, int],
    colour: tuple[int, int, int],
    dash: int,
) -> None:
    (x1, y1), (x2, y2) = p1, p2
    for a, b in (
        ((x1, y1), (x2, y1)),
        ((x2, y1), (x2, y2)),
        ((x2, y2), (x1, y2)),
        ((x1, y2), (x1, y1)),
    ):
        length = int(max(abs(b[0] - a[0]), abs(b[1] - a[1])))
        for s in range(0, max(length, 1), 2 * dash):
            e = min(s + dash, length)
            f0, f1 = s / max(length, 1), e / max(length, 1)
            q0 = (int(a[0] + (b[0] - a[0]) * f0), int(a[1] + (b[1] - a[1]) * f0))
            q1 = (int(a[0] + (b[0] - a[0]) * f1), int(a[1] + (b[1] - a[1]) * f1))
            cv2.line(img, q0, q1, colour, 1, cv2.LINE_AA)


def draw_tracks(
    image: NDArray[np.uint8],
    ids: NDArray[np.int64],
    layouts: NDArray[np.float64],
    states: NDArray[np.int8],
    sources: NDArray[np.int8],
    phone_ids: Iterable[str] | None = None,
    spread: NDArray[np.float64] | None = None,
) -> NDArray[np.uint8]:
    """Draw one frame's tracks onto a copy of `image` ((H, W, 3) BGR uint8).

    Args:
        ids (K,), layouts (K, 5), states (K,), sources (K,): the frame's tracks (FrameTracks
            arrays, or rows of Tracks at one frame).
        phone_ids: (K,) phone id per track ('' or None: none).
        spread: optional (K, 5) standard deviations of predicted layouts.
    """
    img = np.ascontiguousarray(image, dtype=np.uint8).copy()
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) BGR, got {img.shape}")
    h, w = img.shape[:2]
    phones = [""] * len(ids) if phone_ids is None else [p or "" for p in phone_ids]
    xyxy = bx.layout_to_xyxy(np.asarray(layouts, dtype=np.float64).reshape(-1, 5))
    clipped = bx.clip_xyxy(xyxy, w - 1, h - 1)
    for k in range(len(ids)):
        colour = track_colour(int(ids[k]))
        x1, y1, x2, y2 = (int(round(v)) for v in clipped[k])
        st, src = int(states[k]), int(sources[k])
        if st == State.OBSERVED:
            cv2.rectangle(img, (x1, y1), (x2, y2), colour, 2, cv2.LINE_AA)
        else:
            _dashed_rect(img, (x1, y1), (x2, y2), colour, 10 if src == Source.PREDICTED else 4)
        if spread is not None and np.isfinite(spread[k, :4]).all() and st != State.OBSERVED:
            grown = bx.cxcywh_to_xyxy(layouts[k, :4] + np.r_[0, 0, 2 * spread[k, 2:4]])
            grown[:2] -= spread[k, :2]
            grown[2:] += spread[k, :2]
            g = bx.clip_xyxy(grown, w - 1, h - 1).round().astype(int)
            cv2.rectangle(img, tuple(g[:2]), tuple(g[2:]), colour, 1, cv2.LINE_4)
        if st == State.OUT_OF_VIEW:
            cx, cy = layouts[k, 0], layouts[k, 1]
            tip = (int(np.clip(cx, 0, w - 1)), int(np.clip(cy, 0, h - 1)))
            tail = (int(np.clip(cx, 20, w - 21)), int(np.clip(cy, 20, h - 21)))
            if tip != tail:
                cv2.arrowedLine(img, tail, tip, colour, 2, cv2.LINE_AA, tipLength=0.5)
        label = f"{int(ids[k])} {_STATE_TEXT.get(st, '?')}" + (f" {phones[k]}" if phones[k] else "")
        org = (max(x1, 0), max(y1 - 4, 12))
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    return img


def frame_rows(tracks: list[Track]) -> dict[int, tuple[NDArray, ...]]:
    """Group tracks by frame: {frame: (ids, layouts, states, sources, phone_ids, spread)}."""
    if not tracks:
        return {}
    frames = np.concatenate([t.frames for t in tracks])
    ids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    state = np.concatenate([t.states for t in tracks])
    source = np.concatenate([t.sources for t in tracks])
    phone = np.concatenate([np.full(len(t), t.phone_id or "", dtype=object) for t in tracks])
    spread = np.concatenate(
        [t.spread if t.spread is not None else np.full((len(t), 5), np.nan) for t in tracks]
    )
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    cuts = np.flatnonzero(np.diff(frames)) + 1
    out = {}
    starts = np.r_[0, cuts]
    for s, part in zip(starts, np.split(order, cuts)):
        out[int(frames[s])] = (
            ids[part],
            lay[part],
            state[part],
            source[part],
            phone[part],
            spread[part],
        )
    return out


def render_video(
    path: str | Path,
    tracks: list[Track],
    num_frames: int,
    fps: float,
    image_size: tuple[int, int],
    read_frame: Callable[[int], NDArray[np.uint8]] | None = None,
) -> Path:
    """Write an annotated mp4 of `tracks` over frames 1..num_frames (atomic).

    `read_frame(k)` gives frame k (1-based) as BGR; without it (a sequence with no images)
    the boxes are drawn on a grey canvas of `image_size`.
    """
    from trackfuse.io.video import VideoWriter

    width, height = (int(v) for v in image_size)
    rows = frame_rows(tracks)
    canvas = np.full((height, width, 3), 64, np.uint8)
    with VideoWriter(path, fps, (width, height)) as writer:
        for k in range(1, num_frames + 1):
            img = canvas.copy() if read_frame is None else read_frame(k)
            if img.shape[:2] != (height, width):
                img = cv2.resize(img, (width, height))
            if k in rows:
                ids, lay, st, src, ph, sp = rows[k]
                img = draw_tracks(img, ids, lay, st, src, ph.tolist(), sp)
            cv2.putText(img, f"{k}", (8, height - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
            writer.write(img)
    return Path(path)

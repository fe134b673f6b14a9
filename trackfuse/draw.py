"""Annotated frames and videos of tracks (OpenCV drawing; kept out of the tracker).

How a box is drawn says what it is (the legend panel drawn in a corner says the same):
- observed (matched to a detection): solid, in the track's colour;
- hidden (occluded inside the image, the tracker's guess): dashed, thinner;
- predicted (source `predicted`: a gap filler wrote it): dotted, with a translucent fill; its
  spread, when present, is a thin box grown by one standard deviation;
- out of view: the box clipped to the image edge (dashed, or dotted when predicted), with an
  arrow towards where it is.
The legend also carries the frame number; it goes in the corner the tracks cover least
(render_video: over the whole video) and is left out of small images (then a frame tag
bottom-left).
Labels read `id [state] [phone id]` (state: hidden, pred, out; none when observed) on a filled
background: the track's colour when observed, dark when not. Sizes scale with the image (the
unit is min(width, height) / 720), and labels are placed greedily so that they do not overlap
each other or the legend (above the box, below, inside its top, shifted; then shortened to the
id; then left out). Colours are a stable function of the id, so an id keeps its colour
across frames and runs.

Functions: `draw_frame` (one still from a list of tracks), `draw_tracks` (one frame's arrays),
`render_video` (an mp4), `place_labels` (the label layout, for reuse and tests).
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx
from trackfuse.types import Source, State, Track

__all__ = [
    "CORNERS",
    "DrawStyle",
    "best_corner",
    "draw_frame",
    "draw_legend",
    "draw_tracks",
    "frame_rows",
    "legend_rect",
    "place_labels",
    "render_video",
    "style_for",
    "track_colour",
]

U8Image = NDArray[np.uint8]
Colour = tuple[int, int, int]
Rect = tuple[int, int, int, int]  # x, y, width, height

CORNERS = ("top-right", "top-left", "bottom-right", "bottom-left")
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_DARK: Colour = (32, 32, 32)
_PRED_ALPHA = 0.22  # fill opacity of a predicted box
_LEGEND_ALPHA = 0.72  # background opacity of the legend panel

# label word per kind of box (observed: none, the solid box says it)
_OBSERVED, _HIDDEN, _PREDICTED, _OUT = 0, 1, 2, 3
_KIND_TEXT = {_OBSERVED: "", _HIDDEN: "hidden", _PREDICTED: "pred", _OUT: "out"}


def track_colour(track_id: int) -> Colour:
    """A stable, well-spread BGR colour for a track id.

    Golden-ratio hues; saturation and value cycle with id % 4 (vivid, pastel, deep, muted), so
    ids whose hues land close (13 or 21 apart) still differ in shade."""
    i = int(track_id)
    hue = (i * 0.618033988749895) % 1.0
    s, v = ((0.85, 0.95), (0.5, 1.0), (1.0, 0.72), (0.65, 0.8))[i % 4]
    r, g, b = colorsys.hsv_to_rgb(hue, s, v)
    return int(b * 255), int(g * 255), int(r * 255)


@dataclass(frozen=True)
class DrawStyle:
    """Sizes for one image resolution (see `style_for`)."""

    unit: float  # min(width, height) / 720, bounded
    font_scale: float  # labels
    text_thickness: int
    pad: int  # label padding, px
    line: int  # observed box outline
    thin: int  # hidden / predicted / spread outlines
    dash: int  # dash length, px

    @property
    def legend_scale(self) -> float:
        return self.font_scale * 0.8


@lru_cache(maxsize=32)
def style_for(width: int, height: int) -> DrawStyle:
    """Font scale, thicknesses and dash length for a `width` x `height` image.

    About 0.6 font scale at 720p, 0.9 at 1080p, not under 0.42 (legible at 640x480)."""
    unit = float(np.clip(min(int(width), int(height)) / 720.0, 0.3, 6.0))
    return DrawStyle(
        unit=unit,
        font_scale=max(0.42, 0.6 * unit),
        text_thickness=max(1, int(round(1.4 * unit))),
        pad=max(2, int(round(4 * unit))),
        line=max(2, int(round(2 * unit))),
        thin=max(1, int(round(1.4 * unit))),
        dash=max(4, int(round(9 * unit))),
    )


# -- label layout ------------------------------------------------------------------------------


def _fit(x: int, y: int, w: int, h: int, width: int, height: int) -> Rect:
    """Shift a rect into the image (as far as it fits)."""
    x = min(max(x, 0), max(width - w, 0))
    y = min(max(y, 0), max(height - h, 0))
    return x, y, w, h


# candidate spots, preferred first, as (x from x1 | x2 - w | x1 - w | x2, y in label rows):
# above, below, inside the top, then right-aligned, one row further, beside the top
_SPOTS = np.array(
    [
        (0, -1, 0), (0, 0, 1), (0, 0, 0), (1, -1, 0), (1, 0, 1), (0, -2, 0), (1, -2, 0),
        (2, 0, 0), (3, 0, 0), (0, 1, 1), (0, 1, 0), (0, -3, 0),
    ],
    np.int64,
)  # fmt: skip


def _candidates(
    boxes: NDArray, w: NDArray, h: NDArray, width: int, height: int
) -> NDArray[np.int64]:
    """(..., C, 4) candidate rects as x1, y1, x2, y2 (x2, y2 exclusive), inside the image, for
    labels of size `w` x `h` (...,) against `boxes` (..., 4) xyxy."""
    b = np.rint(np.asarray(boxes, np.float64)).astype(np.int64)[..., None, :]
    w, h = np.asarray(w, np.int64)[..., None], np.asarray(h, np.int64)[..., None]
    x1, y1, x2, y2 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    xs = np.stack(np.broadcast_arrays(x1, x2 - w, x1 - w, x2), axis=-1)[..., 0, :]
    xs = xs[..., _SPOTS[:, 0]]
    ys = np.where(_SPOTS[:, 2] == 1, y2, y1) + _SPOTS[:, 1] * h
    xs = np.clip(xs, 0, np.maximum(width - w, 0))
    ys = np.clip(ys, 0, np.maximum(height - h, 0))
    return np.stack(np.broadcast_arrays(xs, ys, xs + w, ys + h), axis=-1)


def place_labels(
    boxes: NDArray[np.float64],
    sizes: Sequence[Sequence[tuple[int, int]]],
    image_size: tuple[int, int],
    blocked: Iterable[Rect] = (),
) -> list[tuple[int, Rect] | None]:
    """Greedy, non-overlapping label rects, in the order given (earlier labels win).

    Args:
        boxes: (K, 4) xyxy boxes the labels belong to.
        sizes: per box, the (width, height) of its label variants, preferred first (e.g. the
            full text, then the id alone).
        image_size: (width, height); rects are kept inside it.
        blocked: rects (x, y, w, h) nothing may overlap (e.g. the legend).
    Returns: per box, (variant index, (x, y, w, h)), or None where no spot was free.
    """
    width, height = (int(v) for v in image_size)
    k_n = len(boxes)
    if k_n == 0:
        return []
    n_var = max(len(v) for v in sizes)
    wh = np.array([[v[min(i, len(v) - 1)] for i in range(n_var)] for v in sizes], np.int64)
    boxes = np.asarray(boxes, np.float64).reshape(k_n, 1, 4)
    cand = _candidates(boxes, wh[..., 0], wh[..., 1], width, height)  # (K, V, C, 4)
    fixed = np.array(list(blocked), dtype=np.int64).reshape(-1, 4)
    fixed[:, 2:] += fixed[:, :2]
    taken = np.concatenate([fixed, np.zeros((k_n, 4), np.int64)])
    n = len(fixed)
    out: list[tuple[int, Rect] | None] = []
    for k in range(k_n):
        found = None
        for v in range(len(sizes[k])):
            c = cand[k, v]
            if n:
                t = taken[:n]
                hit = (
                    (c[:, None, 0] < t[:, 2]) & (t[:, 0] < c[:, None, 2])
                    & (c[:, None, 1] < t[:, 3]) & (t[:, 1] < c[:, None, 3])
                ).any(axis=1)  # fmt: skip
                if hit.all():
                    continue
                i = int(np.argmin(hit))
            else:
                i = 0
            x1, y1, x2, y2 = (int(q) for q in c[i])
            taken[n] = c[i]
            n += 1
            found = (v, (x1, y1, x2 - x1, y2 - y1))
            break
        out.append(found)
    return out


# -- primitives ----------------------------------------------------------------------------


def _rect_segments(p1: tuple[int, int], p2: tuple[int, int], on: float, off: float) -> NDArray:
    """(N, 2, 2) int32 segments of a dashed rectangle (on == 0: dots)."""
    (x1, y1), (x2, y2) = p1, p2
    corners = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2], [x1, y1]], np.float64)
    a, b = corners[:-1], corners[1:]
    length = np.maximum(np.abs(b - a).max(axis=1), 1.0)
    per = on + off
    count = np.ceil(length / per).astype(np.int64)
    edge = np.repeat(np.arange(4), count)
    s = (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)) * per
    f0 = (s / length[edge])[:, None]
    f1 = (np.minimum(s + on, length[edge]) / length[edge])[:, None]
    d = (b - a)[edge]
    seg = np.stack([a[edge] + d * f0, a[edge] + d * f1], axis=1)
    return np.rint(seg).astype(np.int32)


def _dashed_rect(
    img: U8Image, p1: tuple[int, int], p2: tuple[int, int], colour: Colour, dash: int, thick: int
) -> None:
    cv2.polylines(img, _rect_segments(p1, p2, dash, dash * 0.7), False, colour, thick)


def _dotted_rect(
    img: U8Image, p1: tuple[int, int], p2: tuple[int, int], colour: Colour, thick: int
) -> None:
    segs = _rect_segments(p1, p2, 0.0, 3.5 * (thick + 1))
    cv2.polylines(img, segs, False, colour, thick + 1, cv2.LINE_8)


def _tint(img: U8Image, p1: tuple[int, int], p2: tuple[int, int], colour: Colour, a: float) -> None:
    """Blend `colour` into the rect p1..p2 (inclusive) with opacity `a`."""
    (x1, y1), (x2, y2) = p1, p2
    roi = img[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1]
    if roi.size:
        cv2.convertScaleAbs(roi, dst=roi, alpha=1.0 - a)
        cv2.add(roi, tuple(float(c) * a for c in colour) + (0.0,), dst=roi)


def _lighten(colour: Colour, a: float = 0.45) -> Colour:
    """`colour` mixed with white (text on the dark background of a hidden track's label)."""
    b, g, r = (int(round(c + (255 - c) * a)) for c in colour)
    return b, g, r


def _text_colour(bg: Colour) -> Colour:
    b, g, r = bg
    return (0, 0, 0) if 0.299 * r + 0.587 * g + 0.114 * b > 140 else (255, 255, 255)


@lru_cache(maxsize=4096)
def _text_box(text: str, scale: float, thick: int, pad: int) -> tuple[int, int, int]:
    """(width, height, baseline y from the top) of a padded label."""
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, thick)
    return tw + 2 * pad, th + base + 2 * pad, pad + th


@lru_cache(maxsize=4096)
def _label_sprite(
    text: str, colour: Colour, filled: bool, scale: float, thick: int, pad: int
) -> U8Image:
    """A label rendered once: text on a filled background (the colour, or dark with a border
    in the colour); pasted as is, so a frame's labels cost array copies, not text drawing."""
    w, h, y = _text_box(text, scale, thick, pad)
    bg = colour if filled else _DARK
    sprite = np.empty((h, w, 3), np.uint8)
    sprite[:] = bg
    if not filled:
        cv2.rectangle(sprite, (0, 0), (w - 1, h - 1), colour, 1)
    fg = _text_colour(bg) if filled else _lighten(colour)
    cv2.putText(sprite, text, (pad, y), _FONT, scale, fg, thick, cv2.LINE_AA)
    sprite.flags.writeable = False
    return sprite


def _draw_label(
    img: U8Image, xy: tuple[int, int], text: str, colour: Colour, filled: bool,
    scale: float, thick: int, pad: int,
) -> None:  # fmt: skip
    sprite = _label_sprite(text, colour, filled, scale, thick, pad)
    x, y = xy
    roi = img[y : y + sprite.shape[0], x : x + sprite.shape[1]]
    roi[:] = sprite[: roi.shape[0], : roi.shape[1]]


def _arrow(img: U8Image, cx: float, cy: float, colour: Colour, st: DrawStyle) -> None:
    """An arrow at the image edge pointing towards (cx, cy) outside the image."""
    h, w = img.shape[:2]
    m = int(round(36 * st.unit)) + 2
    tip = (int(np.clip(cx, 1, w - 2)), int(np.clip(cy, 1, h - 2)))
    tail = (int(np.clip(cx, m, w - 1 - m)), int(np.clip(cy, m, h - 1 - m)))
    if tip != tail:
        cv2.arrowedLine(img, tail, tip, colour, st.line, cv2.LINE_AA, tipLength=0.45)


def _kinds(states: NDArray, sources: NDArray) -> NDArray[np.int64]:
    st = np.asarray(states, np.int64)
    src = np.asarray(sources, np.int64)
    return np.select(
        [st == State.OBSERVED, st == State.OUT_OF_VIEW, src == Source.PREDICTED],
        [_OBSERVED, _OUT, _PREDICTED],
        _HIDDEN,
    )


# -- the legend ----------------------------------------------------------------------------

_LEGEND_ROWS = (
    (_OBSERVED, "observed (detected)"),
    (_HIDDEN, "hidden (tracker guess)"),
    (_PREDICTED, "pred: gap filler, +1 sd box"),
    (_OUT, "out: out of view"),
    (-1, "label: id state phone"),
)


@lru_cache(maxsize=8)
def _legend_panel(width: int, height: int) -> U8Image:
    """The legend, rendered once per resolution: light glyphs and text on black (blended in
    by darkening the image under it, then taking the per-pixel max with this)."""
    st = style_for(width, height)
    scale, thick = st.legend_scale, st.text_thickness
    pad = st.pad * 2
    (_, th), base = cv2.getTextSize("Ag", _FONT, scale, thick)
    row = th + base + 2 * st.pad
    glyph_w = int(round(row * 1.8))
    text_w = max(cv2.getTextSize(t, _FONT, scale, thick)[0][0] for _, t in _LEGEND_ROWS)
    head = row  # the header line (frame number) is drawn per frame
    pw = pad + glyph_w + pad + text_w + pad
    ph = pad + head + len(_LEGEND_ROWS) * row + pad
    panel = np.zeros((ph, pw, 3), np.uint8)
    c: Colour = (235, 235, 235)
    for i, (kind, text) in enumerate(_LEGEND_ROWS):
        y0 = pad + head + i * row
        g1 = (pad, y0 + st.pad)
        g2 = (pad + glyph_w - 1, y0 + row - st.pad - 1)
        if kind == _OBSERVED:
            cv2.rectangle(panel, g1, g2, c, st.line, cv2.LINE_AA)
        elif kind == _HIDDEN:
            _dashed_rect(panel, g1, g2, c, max(3, st.dash // 2), st.thin)
        elif kind == _PREDICTED:
            _tint(panel, g1, g2, c, _PRED_ALPHA * 1.5)
            _dotted_rect(panel, g1, g2, c, st.thin)
            o = max(2, st.pad // 2)
            cv2.rectangle(panel, (g1[0] - o, g1[1] - o), (g2[0] + o, g2[1] + o), c, 1)
        elif kind == _OUT:
            mid = (g1[1] + g2[1]) // 2
            cv2.arrowedLine(panel, (g1[0], mid), (g2[0], mid), c, st.line, cv2.LINE_AA,
                            tipLength=0.4)  # fmt: skip
        else:
            cv2.putText(panel, "12", (g1[0], y0 + st.pad + th), _FONT, scale, c, thick,
                        cv2.LINE_AA)  # fmt: skip
        x = pad + glyph_w + pad
        cv2.putText(panel, text, (x, y0 + st.pad + th), _FONT, scale, c, thick, cv2.LINE_AA)
    panel.flags.writeable = False
    return panel


def legend_rect(width: int, height: int, corner: str = "top-right") -> Rect | None:
    """Where the legend panel goes in a `width` x `height` image: (x, y, w, h); None where it
    would take more than 45 % of the width or height (a small image goes without)."""
    if corner not in CORNERS:
        raise ValueError(f"corner must be one of {CORNERS}, got {corner!r}")
    panel = _legend_panel(int(width), int(height))
    ph, pw = panel.shape[:2]
    if pw > 0.45 * width or ph > 0.45 * height:
        return None
    m = style_for(width, height).pad * 2
    x = width - pw - m if corner.endswith("right") else m
    y = m if corner.startswith("top") else height - ph - m
    return x, y, pw, ph


def draw_legend(img: U8Image, corner: str = "top-right", header: str = "") -> Rect | None:
    """Draw the legend panel into `img` in place, darkening the image under it, with `header`
    (e.g. the frame number) on its first line; returns its rect (None: too small an image)."""
    h, w = img.shape[:2]
    rect = legend_rect(w, h, corner)
    if rect is None:
        return None
    x, y, pw, ph = rect
    roi = img[y : y + ph, x : x + pw]
    cv2.convertScaleAbs(roi, dst=roi, alpha=1.0 - _LEGEND_ALPHA)
    cv2.max(roi, _legend_panel(w, h), dst=roi)
    if header:
        st = style_for(w, h)
        (_, th), _ = cv2.getTextSize(header, _FONT, st.legend_scale, st.text_thickness)
        org = (x + st.pad * 2, y + st.pad * 2 + th)
        cv2.putText(img, header, org, _FONT, st.legend_scale, (255, 255, 255), st.text_thickness,
                    cv2.LINE_AA)  # fmt: skip
    return rect


def _frame_tag(img: U8Image, text: str) -> Rect:
    """The frame number in the bottom-left corner, on a dark tag (used without a legend)."""
    h, w = img.shape[:2]
    st = style_for(w, h)
    bw, bh, _ = _text_box(text, st.legend_scale, st.text_thickness, st.pad)
    x, y, _, _ = _fit(st.pad, h - bh - st.pad, bw, bh, w, h)
    _draw_label(img, (x, y), text, (255, 255, 255), False, st.legend_scale, st.text_thickness,
                st.pad)  # fmt: skip
    return x, y, bw, bh


def best_corner(tracks: list[Track], width: int, height: int) -> str:
    """The legend corner that the tracks' boxes cover least over the whole video."""
    if not tracks:
        return CORNERS[0]
    xyxy = bx.layout_to_xyxy(np.concatenate([t.layouts for t in tracks]))
    cover = []
    for c in CORNERS:
        rect = legend_rect(width, height, c)
        if rect is None:
            return CORNERS[0]
        x, y, w, h = rect
        iw = np.clip(np.minimum(xyxy[:, 2], x + w) - np.maximum(xyxy[:, 0], x), 0, None)
        ih = np.clip(np.minimum(xyxy[:, 3], y + h) - np.maximum(xyxy[:, 1], y), 0, None)
        cover.append(float(np.nansum(iw * ih)))
    return CORNERS[int(np.argmin(cover))]  # ties: the first, top-right


# -- frames --------------------------------------------------------------------------------


def _phone_text(p: object) -> str:
    if p is None or (isinstance(p, float) and not np.isfinite(p)):
        return ""
    return str(p)


def _draw_into(
    img: U8Image,
    ids: NDArray[np.int64],
    layouts: NDArray[np.float64],
    states: NDArray[np.int8],
    sources: NDArray[np.int8],
    phone_ids: Iterable[object] | None,
    spread: NDArray[np.float64] | None,
    blocked: Sequence[Rect] = (),
) -> None:
    h, w = img.shape[:2]
    st = style_for(w, h)
    ids = np.asarray(ids, np.int64).reshape(-1)
    n = len(ids)
    if n == 0:
        return
    lay = np.asarray(layouts, dtype=np.float64).reshape(-1, 5)
    finite = np.isfinite(lay[:, :4]).all(axis=1)
    if not finite.all():  # a box without a position: nothing to draw
        keep = np.flatnonzero(finite)
        phone_ids = None if phone_ids is None else [list(phone_ids)[i] for i in keep]
        spread = None if spread is None else np.asarray(spread).reshape(-1, 5)[keep]
        ids, lay = ids[keep], lay[keep]
        states, sources = np.asarray(states)[keep], np.asarray(sources)[keep]
        n = len(ids)
    phones = [""] * n if phone_ids is None else [_phone_text(p) for p in phone_ids]
    kinds = _kinds(states, sources)
    clipped = np.rint(bx.clip_xyxy(bx.layout_to_xyxy(lay), w - 1, h - 1)).astype(np.int64)
    colours = [track_colour(int(i)) for i in ids]

    # fills first (under every outline), then spreads, then outlines
    for k in np.flatnonzero(kinds == _PREDICTED):
        x1, y1, x2, y2 = clipped[k]
        _tint(img, (x1, y1), (x2, y2), colours[k], _PRED_ALPHA)
    anchors = clipped.copy()  # what each label is placed against: the box, or its spread box
    if spread is not None:
        sp = np.asarray(spread, np.float64).reshape(-1, 5)
        ok = np.isfinite(sp[:, :4]).all(axis=1) & (kinds != _OBSERVED) & (sp[:, :4] > 0).any(1)
        for k in np.flatnonzero(ok):
            half = lay[k, 2:4] / 2 + sp[k, 2:4] + sp[k, :2]
            g = np.r_[lay[k, :2] - half, lay[k, :2] + half]
            g = np.rint(bx.clip_xyxy(g, w - 1, h - 1)).astype(int)
            cv2.rectangle(img, (g[0], g[1]), (g[2], g[3]), colours[k], max(1, st.thin - 1))
            anchors[k] = g
    for k in range(n):
        x1, y1, x2, y2 = (int(v) for v in clipped[k])
        kind, colour = kinds[k], colours[k]
        if kind == _OBSERVED:
            cv2.rectangle(img, (x1, y1), (x2, y2), colour, st.line)
        elif kind == _PREDICTED or (kind == _OUT and sources[k] == Source.PREDICTED):
            _dotted_rect(img, (x1, y1), (x2, y2), colour, st.thin)
        else:
            _dashed_rect(img, (x1, y1), (x2, y2), colour, st.dash, st.thin)
        if kind == _OUT:
            _arrow(img, lay[k, 0], lay[k, 1], colour, st)

    # labels: observed first, then nearer (taller) boxes
    texts, sizes = [], []
    small, small_pad = st.font_scale * 0.8, max(1, st.pad // 2)
    for k in range(n):
        words = [str(int(ids[k])), _KIND_TEXT[int(kinds[k])], phones[k]]
        full = " ".join(t for t in words if t)
        texts.append((full, str(int(ids[k]))))
        sizes.append(
            [
                _text_box(full, st.font_scale, st.text_thickness, st.pad)[:2],
                _text_box(texts[-1][1], small, st.text_thickness, small_pad)[:2],
            ]
        )
    order = np.lexsort((-(clipped[:, 3] - clipped[:, 1]), kinds != _OBSERVED))
    spots = place_labels(anchors[order].astype(np.float64), [sizes[k] for k in order], (w, h),
                         blocked)  # fmt: skip
    for k, spot in zip(order, spots):
        if spot is None:
            continue
        v, rect = spot
        scale, pad = (st.font_scale, st.pad) if v == 0 else (small, small_pad)
        filled = bool(kinds[k] == _OBSERVED)
        _draw_label(img, rect[:2], texts[k][v], colours[k], filled, scale, st.text_thickness, pad)


def draw_tracks(
    image: U8Image,
    ids: NDArray[np.int64],
    layouts: NDArray[np.float64],
    states: NDArray[np.int8],
    sources: NDArray[np.int8],
    phone_ids: Iterable[str] | None = None,
    spread: NDArray[np.float64] | None = None,
    *,
    legend: bool | str = False,
    header: str = "",
) -> U8Image:
    """Draw one frame's tracks onto a copy of `image` ((H, W, 3) BGR uint8).

    Args:
        ids (K,), layouts (K, 5), states (K,), sources (K,): the frame's tracks (FrameTracks
            arrays, or rows of Tracks at one frame).
        phone_ids: (K,) phone id per track ('' or None: none).
        spread: optional (K, 5) standard deviations of predicted layouts.
        legend: False, True (top-right) or a corner name (`CORNERS`): draw the legend there;
            labels keep out of it.
        header: text for the legend's first line (e.g. "frame 12"); without a legend, a tag
            in the bottom-left corner.
    """
    img = np.ascontiguousarray(image, dtype=np.uint8).copy()
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) BGR, got {img.shape}")
    rect = None
    if legend:
        rect = draw_legend(img, "top-right" if legend is True else str(legend), header)
    if header and rect is None:
        rect = _frame_tag(img, header)
    _draw_into(img, ids, layouts, states, sources, phone_ids, spread, [rect] if rect else [])
    return img


def _rows_at(tracks: list[Track], frame: int) -> tuple[NDArray, ...]:
    picked = []
    for t in tracks:
        j = int(np.searchsorted(t.frames, frame))
        if j < len(t.frames) and t.frames[j] == frame:
            picked.append((t, j))
    sp = [t.spread[j] if t.spread is not None else np.full(5, np.nan) for t, j in picked]
    return (
        np.array([t.id for t, _ in picked], np.int64),
        np.array([t.layouts[j] for t, j in picked], np.float64).reshape(-1, 5),
        np.array([t.states[j] for t, j in picked], np.int8),
        np.array([t.sources[j] for t, j in picked], np.int8),
        np.array([t.phone_rows()[j] for t, j in picked], dtype=object),
        np.array(sp, np.float64).reshape(-1, 5),
    )


def draw_frame(
    image: U8Image | None,
    tracks: list[Track],
    frame: int,
    *,
    image_size: tuple[int, int] | None = None,
    legend: bool | str = True,
    num_frames: int | None = None,
) -> U8Image:
    """One annotated still: `tracks` at `frame` (1-based) drawn on a copy of `image`.

    Args:
        image: (H, W, 3) BGR; None: a grey canvas of `image_size` (width, height).
        legend: True (the corner the tracks cover least), a corner name, or False.
        num_frames: shown as "frame k / n" in the legend (or a tag bottom-left without one).
    """
    if image is None:
        if image_size is None:
            raise ValueError("draw_frame needs an image or an image_size")
        image = np.full((int(image_size[1]), int(image_size[0]), 3), 64, np.uint8)
    h, w = image.shape[:2]
    corner: bool | str = legend
    if legend is True:
        corner = best_corner(tracks, w, h)
    header = f"frame {frame}" + (f" / {num_frames}" if num_frames else "")
    ids, lay, st, src, ph, sp = _rows_at(tracks, int(frame))
    return draw_tracks(image, ids, lay, st, src, ph.tolist(), sp, legend=corner, header=header)


def frame_rows(tracks: list[Track]) -> dict[int, tuple[NDArray, ...]]:
    """Group tracks by frame: {frame: (ids, layouts, states, sources, phone_ids, spread)}."""
    if not tracks:
        return {}
    frames = np.concatenate([t.frames for t in tracks])
    ids = np.concatenate([np.full(len(t), t.id, np.int64) for t in tracks])
    lay = np.concatenate([t.layouts for t in tracks])
    state = np.concatenate([t.states for t in tracks])
    source = np.concatenate([t.sources for t in tracks])
    phone = np.concatenate([t.phone_rows() for t in tracks])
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
    read_frame: Callable[[int], U8Image] | None = None,
    *,
    legend: bool | str = True,
) -> Path:
    """Write an annotated mp4 of `tracks` over frames 1..num_frames (atomic).

    `read_frame(k)` gives frame k (1-based) as BGR; without it (a sequence with no images)
    the boxes are drawn on a grey canvas of `image_size`. `legend`: True (in the corner the
    tracks cover least over the video, fixed for the whole video), a corner name, or False.
    """
    from trackfuse.io.video import VideoWriter

    width, height = (int(v) for v in image_size)
    rows = frame_rows(tracks)
    canvas = np.full((height, width, 3), 64, np.uint8)
    corner = (best_corner(tracks, width, height) if legend is True else legend) or None
    with VideoWriter(path, fps, (width, height)) as writer:
        for k in range(1, num_frames + 1):
            img = canvas if read_frame is None else read_frame(k)
            if img.shape[:2] != (height, width):
                img = cv2.resize(img, (width, height))
            else:  # drawn in place: never on the caller's array
                img = np.array(img, dtype=np.uint8, copy=True)
            header = f"frame {k} / {num_frames}"
            rect = draw_legend(img, str(corner), header) if corner else None
            if rect is None:
                rect = _frame_tag(img, header)
            if k in rows:
                ids, lay, st, src, ph, sp = rows[k]
                _draw_into(img, ids, lay, st, src, ph.tolist(), sp, [rect])
            writer.write(img)
    return Path(path)

"""Rendered frames: person pixels inside their ground-truth boxes, occlusion in the pixels,
background subtraction finding people, video.mp4 and the preview video."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from trackfuse.io import datasets as ds
from trackfuse.sim import simulate_scene, write_preview, write_scene
from trackfuse.sim.render import Renderer
from trackfuse.sim.world import static_world


@pytest.fixture(scope="module")
def campus():
    return simulate_scene("campus", 5, frames=60)


def test_person_pixels_fall_inside_their_boxes(campus):
    r = campus.renderer()
    g = campus.gt
    drawn = 0
    for k in range(0, 60, 6):
        img, lab = r.frame(k, labels=True)
        assert img.shape == (720, 1280, 3) and img.dtype == np.uint8
        for j in range(campus.world.people.n):
            ys, xs = np.nonzero(lab == j + 1)
            if len(xs) == 0:
                # Nothing drawn: out of view or (nearly) fully hidden.
                assert not g.in_view[k, j] or g.visibility[k, j] < 0.2
                continue
            x, y, w, h = g.tlwh[k, j]
            assert g.in_view[k, j]
            inside = (
                (xs + 0.5 >= x - 1)
                & (xs + 0.5 <= x + w + 1)
                & (ys + 0.5 >= y - 1)
                & (ys + 0.5 <= y + h + 1)
            )
            assert inside.all(), f"frame {k} person {j}: {np.count_nonzero(~inside)} pixels outside"
            drawn += len(xs)
            if g.visibility[k, j] > 0.9:  # a visible person fills a fair part of the box
                assert len(xs) > 0.2 * w * h
    assert drawn > 0


def test_pixels_respect_occluders():
    # A person fully behind a wall leaves no pixel; half behind, about half the pixels.
    full = Renderer(static_world([[0.0, 10.0]], walls=[(0.0, 6.0, 4.0, 0.3, 3.0)]))
    _, lab = full.frame(0, labels=True)
    assert not (lab == 1).any()
    free = Renderer(static_world([[0.0, 10.0]]))
    half = Renderer(static_world([[0.0, 10.0]], walls=[(-2.0, 6.0, 4.0, 0.3, 3.0)]))
    n_free = (free.frame(0, labels=True)[1] == 1).sum()
    n_half = (half.frame(0, labels=True)[1] == 1).sum()
    assert n_free > 500
    assert 0.3 < n_half / n_free < 0.7


def test_background_subtraction_finds_walking_people(campus):
    r = campus.renderer()
    g = campus.gt
    pos = campus.world.people.positions[campus.world.frame_sample_index()]
    speed = np.linalg.norm(np.gradient(pos, axis=0), axis=-1) * 10.0  # m/s per frame
    mog = cv2.createBackgroundSubtractorMOG2(history=30, varThreshold=16, detectShadows=False)
    inside, outside = [], []
    for k in range(45):
        fg = mog.apply(r.frame(k)) > 0
        if k < 25:
            continue
        covered = np.zeros_like(fg)
        for j in np.flatnonzero(g.in_view[k]):
            x, y, w, h = g.tlwh[k, j]
            x1, y1 = max(int(x), 0), max(int(y), 0)
            x2, y2 = min(int(np.ceil(x + w)), 1280), min(int(np.ceil(y + h)), 720)
            covered[y1:y2, x1:x2] = True
            if g.visibility[k, j] > 0.8 and speed[k, j] > 0.5 and h > 40:
                inside.append(fg[y1:y2, x1:x2].mean())
        outside.append(fg[~covered].mean())
    assert len(inside) > 10
    assert np.median(inside) > 0.15  # walking people light up their boxes
    assert np.mean(outside) < 0.005  # and almost nothing else does


def test_video_and_preview(tmp_path):
    scene = simulate_scene("street", 2, frames=12)
    out = write_scene(scene, tmp_path / "street-2", video=True)
    seq = ds.Sequence.open(out)
    assert seq.info.video == "video.mp4" and seq.has_frames and seq.num_frames == 12
    frame = seq.read_frame(6)
    assert frame.shape == (720, 1280, 3)
    direct = scene.renderer().frame(5)
    assert np.abs(frame.astype(int) - direct.astype(int)).mean() < 12  # mp4v compression only
    seq.close()
    preview = write_preview(out, tmp_path / "preview.mp4")
    frames = list(ds.read_video_frames(preview))
    assert len(frames) == 12 and frames[0].shape == (720, 1280, 3)
    # Without frames the preview draws on a grey canvas.
    bare = write_scene(
        simulate_scene("crowd", 1, frames=4, render=False), tmp_path / "bare", video=False
    )
    assert len(list(ds.read_video_frames(write_preview(bare, tmp_path / "bare.mp4")))) == 4
    with pytest.raises(FileNotFoundError):
        write_preview(tmp_path / "missing", tmp_path / "x.mp4")

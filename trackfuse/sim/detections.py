"""A person-detector model: what a detector would report given the ground truth.

- Detection probability p = p_max * s((vis - vis_lo) / (vis_hi - vis_lo)) * size factor, with
  s the smoothstep clipped to [0, 1]. A fully hidden person (visibility 0 <= vis_lo) is never
  detected. Raising `vis_lo` drops more partly hidden people (more misses, fewer boxes that
  cover only a sliver of the person); raising `vis_hi` makes moderate occlusion hurt more.
  Boxes shorter than `min_height_px` are never detected; the size factor ramps to 1 over the
  next `min_height_px` pixels.
- Box jitter proportional to size: centre N(0, jitter_center * (w, h)), log-size
  N(0, jitter_size); boxes are then clipped to the image (a detector reports in-image boxes).
- Scores: Beta with mean 0.35 + 0.6 * vis * size factor (concentration `score_concentration`),
  so visible, large people score high; false positives score Beta(2, 5).
- False positives: Poisson(`fp_per_frame`) per frame, person-shaped boxes standing on the
  ground at a random place in view.
- Depth estimate (the 11th column of det.txt): true depth * exp(N(0, depth_rel_noise)), a
  monocular-depth-like relative error; false positives get the depth of their ground point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse.config import Config, bounded
from trackfuse.sim.camera import CameraModel
from trackfuse.sim.visibility import GroundTruthFrames, cylinder_boxes

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class DetectorConfig(Config):
    """Detector model parameters (see the module docstring; bounds in field metadata)."""

    p_max: float = bounded(0.97, 0.0, 1.0, "detection probability of a visible, large person")
    vis_lo: float = bounded(0.1, 0.0, 1.0, "visibility at or below which nobody is detected")
    vis_hi: float = bounded(0.6, 0.0, 1.0, "visibility from which occlusion stops lowering p")
    min_height_px: float = bounded(12.0, 0.0, 500.0, "shortest detectable box, pixels")
    jitter_center: float = bounded(
        0.04, 0.0, 1.0, "std of the box centre noise, fraction of (w, h)"
    )
    jitter_size: float = bounded(0.05, 0.0, 1.0, "std of the box log-size noise")
    score_concentration: float = bounded(12.0, 1.0, 1000.0, "Beta concentration of scores")
    fp_per_frame: float = bounded(0.3, 0.0, 50.0, "mean false positives per frame")
    depth_rel_noise: float = bounded(0.08, 0.0, 2.0, "std of the log depth-estimate noise")

    def __post_init__(self) -> None:
        super().__post_init__()  # the bounded fields
        if self.vis_hi <= self.vis_lo:
            raise ValueError(
                f"DetectorConfig needs vis_hi > vis_lo, got {self.vis_hi} <= {self.vis_lo}"
            )


@dataclass(frozen=True, eq=False)
class SimDetections:
    """All detections of a scene: frames (D,) 1-based, tlwh (D, 4) pixels, scores (D,),
    depth (D,) metres, person (D,) index of the true person or -1 for a false positive."""

    frames: NDArray[np.int64]
    tlwh: F64
    scores: F64
    depth: F64
    person: NDArray[np.int64]


def detection_probability(visibility: F64, height_px: F64, config: DetectorConfig) -> F64:
    """p(detected) for visibility (...) in 0..1 and box height (...) pixels."""
    x = np.clip((visibility - config.vis_lo) / (config.vis_hi - config.vis_lo), 0.0, 1.0)
    smooth = x * x * (3 - 2 * x)
    size = np.clip((height_px - config.min_height_px) / max(config.min_height_px, 1e-9), 0.0, 1.0)
    return config.p_max * smooth * size


def simulate_detections(
    gt: GroundTruthFrames, camera: CameraModel, rng: np.random.Generator, config: DetectorConfig
) -> SimDetections:
    """Detect the in-view people of every frame and add false positives (vectorised)."""
    fi, ni = np.nonzero(gt.in_view)
    tlwh = gt.tlwh[fi, ni]
    vis = gt.visibility[fi, ni]
    size = np.clip((tlwh[:, 3] - config.min_height_px) / max(config.min_height_px, 1e-9), 0, 1)
    p = detection_probability(vis, tlwh[:, 3], config)
    hit = rng.random(len(fi)) < p
    n_det = int(hit.sum())
    fi, ni, tlwh, vis, size = fi[hit], ni[hit], tlwh[hit], vis[hit], size[hit]
    centre = (
        tlwh[:, :2]
        + tlwh[:, 2:] / 2
        + rng.normal(0, config.jitter_center, (n_det, 2)) * tlwh[:, 2:]
    )
    wh = tlwh[:, 2:] * np.exp(rng.normal(0, config.jitter_size, (n_det, 2)))
    mean = np.clip(0.35 + 0.6 * vis * size, 0.01, 0.99)
    scores = rng.beta(mean * config.score_concentration, (1 - mean) * config.score_concentration)
    depth = gt.depth[fi, ni] * np.exp(rng.normal(0, config.depth_rel_noise, n_det))

    # False positives: person-shaped boxes on random ground points in view.
    n_frames = gt.in_view.shape[0]
    counts = rng.poisson(config.fp_per_frame, n_frames)
    fp_frames = np.repeat(np.arange(n_frames), counts)
    m = len(fp_frames)
    # Image rows below the horizon (with a margin), where a ground point exists.
    v_top = np.clip(
        camera.cy - camera.fy * np.tan(camera.pitch[fp_frames]) + 0.05 * camera.height,
        0,
        camera.height - 1,
    )
    v = v_top + rng.random(m) * (camera.height - v_top)
    uv = np.stack([rng.uniform(0, camera.width, m), v], -1)
    ground = np.full((m, 2), np.nan)
    for k in np.unique(fp_frames):  # one ground lift per frame that has false positives
        sel = fp_frames == k
        ground[sel] = camera.ground_points(uv[sel], int(k))
    ok = np.isfinite(ground).all(-1)
    if ok.any():
        fxy = ground[ok][None]  # (1, M', 2) - project each at its own frame
        fr = fp_frames[ok]
        heights = rng.uniform(1.0, 1.9, ok.sum())
        radii = np.full(ok.sum(), 0.25)
        xyxy = np.empty((len(fr), 4))
        fdepth = np.empty(len(fr))
        for k in np.unique(fr):
            sel = fr == k
            b, d, _ = cylinder_boxes(camera, fxy[:, sel], radii[sel], heights[sel], np.array([k]))
            xyxy[sel] = b[0]
            fdepth[sel] = d[0]
        good = np.isfinite(xyxy).all(-1) & (fdepth > 0.5)
        fp_c = (xyxy[good, :2] + xyxy[good, 2:]) / 2
        fp_wh = xyxy[good, 2:] - xyxy[good, :2]
        fp_f = fr[good]
        fp_d = fdepth[good] * np.exp(rng.normal(0, config.depth_rel_noise, good.sum()))
        fp_s = rng.beta(2.0, 5.0, good.sum())
    else:
        fp_c = np.zeros((0, 2))
        fp_wh = np.zeros((0, 2))
        fp_f = np.zeros(0, np.int64)
        fp_d = np.zeros(0)
        fp_s = np.zeros(0)

    c_all = np.concatenate([centre, fp_c])
    wh_all = np.concatenate([wh, fp_wh])
    x1 = np.clip(c_all - wh_all / 2, 0, [camera.width, camera.height])
    x2 = np.clip(c_all + wh_all / 2, 0, [camera.width, camera.height])
    box = np.concatenate([x1, x2 - x1], -1)
    frames = np.concatenate([fi, fp_f]).astype(np.int64) + 1
    person = np.concatenate([ni, np.full(len(fp_f), -1)]).astype(np.int64)
    scores_all = np.concatenate([scores, fp_s])
    depth_all = np.concatenate([depth, fp_d])
    keep = (box[:, 2] >= 2) & (box[:, 3] >= 2)
    order = np.lexsort((person[keep], frames[keep]))
    sel = np.flatnonzero(keep)[order]
    return SimDetections(
        frames=frames[sel],
        tlwh=np.round(box[sel], 2),
        scores=np.clip(np.round(scores_all[sel], 4), 1e-4, 0.9999),
        depth=np.round(depth_all[sel], 3),
        person=person[sel],
    )

"""What a phone matcher sees of one scene, per frame: ground-truth tracks and resampled phones.

`SceneStream` is the input of the matcher experiments (trackfuse.experiments.association)
and of X-Translator training (association.xtranslator); `stream_from_sequence` builds one
from a sequence folder on disk (gt, gt/depth.txt, phones, owners). Streams of in-memory
simulated scenes are built by `trackfuse.experiments.association.scene_stream`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx

__all__ = ["SceneStream", "stream_from_sequence"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SceneStream:
    """What a matcher sees of one scene (simulated, or a sequence folder), per frame, with
    ground-truth tracks.

    Attributes:
        name: "<preset>-<seed>" (simulated) or the sequence folder's name.
        times: (F,) seconds.
        ids: per frame, (N_k,) gt ids of the people shown (visibility >= min_visibility).
        layouts: per frame, (N_k, 5) [cx, cy, w, h, depth] px / m, depth with detector noise.
        phones: per frame, a PhoneFrame (or None).
        owners: phone id -> gt id.
        camera: the scene's camera intrinsics (fx, fy, cx, cy, height_m, pitch_deg).
        image_size: (width, height) px. frame_rate: Hz.
    """

    name: str
    times: F64
    ids: list[NDArray[np.int64]]
    layouts: list[F64]
    phones: list
    owners: dict[str, int]
    camera: object
    image_size: tuple[int, int]
    frame_rate: float


def stream_from_sequence(
    seq, *, min_visibility: float = 0.1, depth_rel_noise: float = 0.08, seed: int = 0
) -> SceneStream:
    """A SceneStream of a sequence folder (`trackfuse.io.datasets.Sequence`) with gt, phones and
    owners: its gt boxes (visibility >= min_visibility where known) with gt/depth.txt times
    exp(N(0, depth_rel_noise)) as tracks (NaN depth without gt/depth.txt)."""
    gt = seq.gt
    if gt is None:
        raise ValueError(f"{seq.path}: no gt/gt.txt")
    n = seq.num_frames
    times = seq.frame_times()
    stream = seq.phones()
    series = stream.on_frames(times) if stream is not None else None
    rng = np.random.default_rng([seed, 17])
    vis = np.nan_to_num(gt.visibility, nan=1.0)
    keep = gt.consider & (vis >= min_visibility)
    ids_l, lay_l, ph_l = [], [], []
    for k in range(1, n + 1):
        sel = keep & (gt.frames == k)
        ids = gt.ids[sel].astype(np.int64)
        d = (
            seq.gt_depth.lookup(np.full(len(ids), k), ids)
            if seq.gt_depth is not None
            else np.full(len(ids), np.nan)
        )
        d = d * np.exp(depth_rel_noise * rng.normal(size=len(ids)))
        ids_l.append(ids)
        lay_l.append(bx.tlwh_to_layout(gt.tlwh[sel], d))
        ph_l.append(series.frame(k - 1) if series is not None else None)
    return SceneStream(
        seq.path.name,
        np.asarray(times, dtype=np.float64),
        ids_l,
        lay_l,
        ph_l,
        dict(seq.owners or {}),
        seq.camera,
        tuple(int(v) for v in seq.info.image_size),
        float(seq.info.frame_rate),
    )

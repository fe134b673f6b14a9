"""What a phone matcher sees of one scene, per frame: ground-truth tracks and resampled phones.

`SceneStream` is the input of the matcher experiments (trackfuse.experiments.association)
and of X-Translator training (association.xtranslator); `stream_from_sequence` builds one
from a sequence folder on disk (gt, gt/depth.txt, phones, owners). Streams of in-memory
simulated scenes are built by `scene_stream`, and the simulator's corpus splits by
`main_streams`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx

__all__ = ["SceneStream", "main_streams", "scene_stream", "stream_from_sequence"]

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


def scene_stream(
    scene,
    *,
    phone_fraction: float | None = None,
    min_visibility: float = 0.1,
    depth_rel_noise: float = 0.08,
    seed: int = 0,
) -> SceneStream:
    """Ground-truth tracks and resampled phones of a `trackfuse.sim.SimScene`.

    Args:
        scene: SimScene.
        phone_fraction: None keeps the scene's phones; else phones are re-synthesised (the
            simulator's sensor model, `scene.config.sensors`) for round(fraction * people in
            view) people, at least one.
        min_visibility: people less visible than this are not shown to the matcher.
        depth_rel_noise: relative (log-normal) error put on the true depth, like the
            simulator's detector.
        seed: randomness of the depth noise and of the phone re-synthesis.
    """
    from trackfuse.io.phones import PhoneStream
    from trackfuse.sim.scene import phone_tables

    fps = float(scene.config.frame_rate)
    gt = scene.gt
    n_frames = gt.tlwh.shape[0]
    times = np.arange(n_frames, dtype=np.float64) / fps
    phones, owners = scene.phones, dict(scene.owners)
    if phone_fraction is not None:
        phones, owners = _resynthesise_phones(scene, phone_fraction, seed)
    imu, wifi = phone_tables(phones)
    series = PhoneStream(imu, wifi).on_frames(times) if phones else None
    rng = np.random.default_rng([seed, 17])
    vis = np.nan_to_num(gt.visibility, nan=1.0)
    ids_l, lay_l, ph_l = [], [], []
    for k in range(n_frames):
        sel = np.flatnonzero(gt.in_view[k] & (vis[k] >= min_visibility))
        d = gt.depth[k, sel] * np.exp(depth_rel_noise * rng.normal(size=len(sel)))
        ids_l.append((sel + 1).astype(np.int64))
        lay_l.append(bx.tlwh_to_layout(gt.tlwh[k, sel], d))
        ph_l.append(series.frame(k) if series is not None else None)
    return SceneStream(
        scene.name,
        times,
        ids_l,
        lay_l,
        ph_l,
        owners,
        _scene_camera(scene),
        (int(scene.config.width), int(scene.config.height)),
        fps,
    )


def _scene_camera(scene) -> object:
    """The intrinsics the scene's camera.json holds (as `write_scene` writes them)."""
    from trackfuse.geometry import CameraModel

    return CameraModel(**scene.world.camera.json_dict())


def _resynthesise_phones(scene, fraction: float, seed: int) -> tuple[dict, dict[str, int]]:
    from trackfuse.sim.sensors import synthesize_phone

    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"phone fraction must be in (0, 1], got {fraction}")
    world, gt, cfg = scene.world, scene.gt, scene.config
    seen = np.flatnonzero(gt.in_view.any(axis=0))
    rng = np.random.default_rng([seed, 23])
    n = max(1, round(fraction * len(seen)))
    chosen = np.sort(rng.permutation(seen)[:n])
    ppl, cam = world.people, world.camera
    cam_xy = np.stack(
        [np.interp(ppl.times, world.frame_times(), cam.position[:, j]) for j in range(2)], -1
    )
    n_frames = gt.tlwh.shape[0]
    frame_of_sample = np.clip(np.rint(ppl.times * cfg.frame_rate).astype(int), 0, n_frames - 1)
    phones, owners = {}, {}
    for j, person in enumerate(chosen.tolist()):
        pid = f"phone_{j + 1}"
        phones[pid] = synthesize_phone(
            ppl.times,
            ppl.positions[:, person],
            cam_xy,
            np.random.default_rng([seed, 29, j]),
            cfg.sensors,
            los_blocked=gt.los_blocked[frame_of_sample, person],
            receiver_height_m=float(cam.position[0, 2]),
        )
        owners[pid] = person + 1
    return phones, owners


def main_streams(
    split: str, presets: Sequence[str], n: int, frames: int | None, **stream_kw
) -> dict[str, list[SceneStream]]:
    """Scene streams per preset of a corpus split ("train" | "val" | "test"), seeds as
    `trackfuse simulate-corpus` draws them."""
    from trackfuse.sim.corpus import corpus_seeds
    from trackfuse.sim.scene import SimConfig, simulate_scene

    sensors = stream_kw.pop("sensors", None)
    cfg = SimConfig() if sensors is None else SimConfig(sensors=sensors)
    out: dict[str, list[SceneStream]] = {}
    for preset in presets:
        seeds = corpus_seeds(split, n)
        out[preset] = [
            scene_stream(
                simulate_scene(preset, int(s), frames=frames, render=False, config=cfg),
                seed=int(s),
                **stream_kw,
            )
            for s in seeds
        ]
    return out

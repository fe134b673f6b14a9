"""`trackfuse experiments association`: phone identity precision (IDP) of the matcher.

IDP as ViTag defines it: over all (track, frame) pairs that the matcher gave a phone, the
fraction whose phone is the track's person's own. Tracks are the simulator's ground-truth
boxes (people at least `min_visibility` visible), with the detector model's monocular depth
error (x exp(N(0, 0.08))), so the figures measure the matcher, not the tracker.

Sweeps (each on the simulated test corpus, seeds from `trackfuse.sim.corpus_seeds("test")`):
- window length W in frames (1, 3, 5, 10, 30),
- FTM noise (SensorConfig.ftm_sigma_m from 0.5 to 3 m),
- the fraction of people carrying phones (phones synthesised with the simulator's own sensor
  model, `trackfuse.sim.synthesize_phone`, for a chosen fraction of the people in view),
for three cost variants: physics-only (range, range bias, motion, turn, RSSI), learned-only
(the X-Translator distance, association.xtranslator) and combined. Results go to
OUT/association.md, OUT/association.json and OUT/association.png; ViTag's published 88.4 %
IDP (10-frame windows on Vi-Fi) is the reference line.

    trackfuse experiments association --out DIR [--quick] [--n-test N] [--frames N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from trackfuse import boxes as bx

F64 = NDArray[np.float64]

#: ViTag's published IDP on Vi-Fi (10-frame windows), shared/specs/vifi-format.md.
VITAG_IDP = 0.884
WINDOWS = (1, 3, 5, 10, 30)
FTM_SIGMAS = (0.5, 1.0, 1.5, 2.0, 3.0)
PHONE_FRACTIONS = (0.25, 0.5, 0.75, 1.0)
VARIANTS = ("physics", "learned", "combined")


@dataclass(frozen=True, eq=False)
class SceneStream:
    """What a matcher sees of one simulated scene, per frame, with ground-truth tracks.

    Attributes:
        name: "<preset>-<seed>".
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


def _camera_of(scene) -> object:
    from trackfuse.datasets import CameraModel

    cam = scene.world.camera
    k = cam.intrinsics if hasattr(cam, "intrinsics") else None
    if k is not None and hasattr(k, "fx"):
        return k
    # the sequence folder's camera.json is what a reader would get
    meta = scene.camera_model() if hasattr(scene, "camera_model") else None
    if meta is not None:
        return meta
    return CameraModel.default(scene.config.width, scene.config.height)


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
    from trackfuse.phones import PhoneStream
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
    """The intrinsics the scene's camera.json holds (as `write_scene` writes it)."""
    from trackfuse.sim.scene import camera_model_of  # type: ignore[attr-defined]

    return camera_model_of(scene)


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


@dataclass
class IdpCounts:
    """Correct and total assigned (track, frame) pairs, summed over scenes."""

    correct: int = 0
    total: int = 0

    @property
    def idp(self) -> float:
        return self.correct / self.total if self.total else math.nan

    def __iadd__(self, other: IdpCounts) -> IdpCounts:
        self.correct += other.correct
        self.total += other.total
        return self


def run_matcher(stream: SceneStream, config, *, learned=None) -> IdpCounts:
    """Run a PhoneMatcher with `config` over a SceneStream; count IDP pairs.

    Args:
        stream: SceneStream.
        config: MatcherConfig.
        learned: optional learned cost (association.xtranslator.XTranslatorCost).
    """
    from trackfuse.association.matcher import PhoneMatcher

    m = PhoneMatcher(
        config,
        camera=stream.camera,
        image_size=stream.image_size,
        frame_rate=stream.frame_rate,
        learned_cost=learned,
    )
    out = IdpCounts()
    for k in range(len(stream.times)):
        assignment = m.update(
            stream.times[k], stream.ids[k], stream.layouts[k], None, stream.phones[k]
        )
        for tid, pid in assignment.items():
            out.total += 1
            out.correct += int(stream.owners.get(pid) == tid)
    return out


def idp_over(streams: Iterable[SceneStream], config, *, learned=None) -> IdpCounts:
    """IdpCounts summed over scenes."""
    total = IdpCounts()
    for s in streams:
        total += run_matcher(s, config, learned=learned)
    return total


def variant_config(base, variant: str, window: int | None = None):
    """MatcherConfig for a cost variant: "physics" (no learned term), "learned" (only the
    learned term) or "combined"."""
    w = {"window_frames": window} if window is not None else {}
    if variant == "physics":
        return dataclasses.replace(base, weight_learned=0.0, **w)
    if variant == "learned":
        return dataclasses.replace(
            base,
            weight_range=0.0,
            weight_bias=0.0,
            weight_motion=0.0,
            weight_turn=0.0,
            weight_rssi=0.0,
            weight_learned=max(base.weight_learned, 1.0),
            **w,
        )
    if variant == "combined":
        return dataclasses.replace(base, weight_learned=max(base.weight_learned, 1.0), **w)
    raise ValueError(f"unknown variant {variant!r}; choose from {VARIANTS}")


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


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "association",
        help="phone identity precision against window, FTM noise and phone fraction",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="a tiny version (2 short scenes)")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:  # filled in below
    raise NotImplementedError


__all__ = ["VITAG_IDP", "IdpCounts", "SceneStream", "idp_over", "run_matcher", "scene_stream"]
_ = (json, time)

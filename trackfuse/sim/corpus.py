"""Many simulated scenes for training and testing (the predictor and the phone matcher).

Each split owns a disjoint seed range, so no train scene shares a seed with a val or test
scene: scene i of split s has seed SPLIT_SEED_BASE[s] + i (i < SPLIT_SIZE_MAX). Presets cycle
in the order given (default campus, street, crowd). Layout:

    OUT/<split>/<preset>-<seed:07d>/   one sequence folder per scene (trackfuse.sim.scene)
    OUT/<split>/corpus.json            the index: split, seeds, presets, folder names

A scene folder that already holds the same scene (sim.json, written last, names the same
preset, seed and frames; video.mp4 present when asked for) is kept, so an interrupted corpus
run continues where it stopped; any other folder content is rewritten.

`random_north`: every scene's phones get their own north (`SensorConfig.north_offset_deg`
uniform in [-180, 180) from a generator seeded by the scene seed alone, so the rest of the
scene is the same scene): the simulated cameras all look along world +y, so without it the
compass heading tells the direction of walking in the image, which no real recording
promises (a model that reads it fails on other cameras).

`ftm_model`: the phones' FTM error model (`trackfuse.sim.sensors.FTM_MODEL_NAMES`; default
the simulator's, "correlated"); sim.json records it, so a folder simulated with another model
is rewritten (a sim.json from before the choice existed counts as "legacy").
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from trackfuse.io.atomic import atomic_write_text
from trackfuse.sim.scene import DEFAULT_FRAMES, SimConfig, simulate_scene, write_scene
from trackfuse.sim.sensors import DEFAULT_FTM_MODEL, FTM_MODEL_NAMES
from trackfuse.sim.world import PRESETS

SPLIT_SEED_BASE: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000}
SPLIT_SIZE_MAX = 1_000_000


def corpus_seeds(split: str, n: int) -> list[int]:
    """The seeds of the first n scenes of a split."""
    if split not in SPLIT_SEED_BASE:
        raise ValueError(f"unknown split {split!r}; expected one of {list(SPLIT_SEED_BASE)}")
    if not 0 <= n <= SPLIT_SIZE_MAX:
        raise ValueError(f"n must be in 0..{SPLIT_SIZE_MAX}, got {n}")
    base = SPLIT_SEED_BASE[split]
    return list(range(base, base + n))


def north_offset_deg(seed: int) -> float:
    """The phones' north of scene `seed` under `random_north`, degrees in [-180, 180)."""
    return float(np.random.default_rng([int(seed), 7]).uniform(-180.0, 180.0))


def _complete(
    folder: Path,
    preset: str,
    seed: int,
    frames: int | None,
    video: bool,
    north: float = 0.0,
    ftm_model: str = DEFAULT_FTM_MODEL,
) -> bool:
    """Whether `folder` already holds this exact scene (sim.json is written last)."""
    try:
        meta = json.loads((folder / "sim.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    want = DEFAULT_FRAMES if frames is None else frames
    same = (meta.get("preset"), meta.get("seed"), meta.get("frames")) == (preset, seed, want)
    sensors = meta.get("config", {}).get("sensors", {})
    same = same and float(sensors.get("north_offset_deg", 0.0)) == north
    same = same and sensors.get("ftm_model", "legacy") == ftm_model
    return same and (not video or (folder / "video.mp4").is_file())


def simulate_corpus(
    out: str | Path,
    split: str,
    n: int,
    frames: int | None = None,
    video: bool = False,
    *,
    presets: Sequence[str] | None = None,
    progress: bool = True,
    random_north: bool = False,
    ftm_model: str = DEFAULT_FTM_MODEL,
) -> list[Path]:
    """Write n scenes of one split under out/<split>/; returns their folders.

    Args:
        frames: frames per scene (default the simulator's 600).
        video: render video.mp4 for each scene (slow: about 10-60 s a scene).
        presets: presets to cycle through (default all).
        progress: a tqdm bar over scenes.
        random_north: a north per scene for the phones' compass (module docstring).
        ftm_model: the phones' FTM error model, one of `FTM_MODEL_NAMES`.
    """
    chosen = tuple(PRESETS if presets is None else presets)
    if not chosen:
        raise ValueError("presets must name at least one preset")
    for p in chosen:
        if p not in PRESETS:
            raise ValueError(f"unknown preset {p!r}; expected one of {list(PRESETS)}")
    if ftm_model not in FTM_MODEL_NAMES:
        raise ValueError(
            f"unknown FTM model {ftm_model!r}; expected one of {list(FTM_MODEL_NAMES)}"
        )
    seeds = corpus_seeds(split, n)
    root = Path(out) / split
    root.mkdir(parents=True, exist_ok=True)
    folders: list[Path] = []
    entries = []
    for i, seed in enumerate(tqdm(seeds, desc=f"simulate {split}", disable=not progress)):
        preset = chosen[i % len(chosen)]
        folder = root / f"{preset}-{seed:07d}"
        north = north_offset_deg(seed) if random_north else 0.0
        if not _complete(folder, preset, seed, frames, video, north, ftm_model):
            base = SimConfig()
            sensors = replace(base.sensors, north_offset_deg=north, ftm_model=ftm_model)
            config = replace(base, sensors=sensors)
            scene = simulate_scene(preset, seed, frames, render=video, config=config)
            write_scene(scene, folder, video=video)
        folders.append(folder)
        entries.append({"folder": folder.name, "preset": preset, "seed": seed,
                        "north_offset_deg": north})  # fmt: skip
    index = {"split": split, "frames": frames, "video": video, "random_north": random_north,
             "ftm_model": ftm_model, "scenes": entries}  # fmt: skip
    atomic_write_text(root / "corpus.json", json.dumps(index, indent=1) + "\n")
    return folders

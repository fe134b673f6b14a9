"""Predictor checkpoints: one file with weights, config, normalisation and data description.

Layout of the file (torch.save of a dict of plain types and tensors, loaded weights_only):

    format "trackfuse-predictor", version 2, model (name), config (dict), normalizer (dict),
    window (WindowConfig as dict), data (free description: sources, counts, seed),
    state_dict (the best weights), train_state (None, or everything `--resume` needs:
    last weights, optimiser, learning-rate schedule, random generators, epoch, history).

The stored config holds every field of the model's config: a file lacking one is refused
rather than read with a default that may not be what it was trained as. Version 2 dropped
version 1's fill-in of the fields added after version-1 files were first written (version
2's configs are those of version 1 with every field present); a version-1 file is refused
with one line that says to retrain. Written atomically (temporary file + rename). Loading a
file of another format or version, or one whose config or weights do not fit this
trackfuse, raises ValueError naming the file and the mismatch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from trackfuse.io.atomic import atomic_path
from trackfuse.predictor.baselines import REGRESSION_MODELS, BaselineConfig, build_baseline
from trackfuse.predictor.model import LTrajDiff, LTrajDiffConfig, mid_config
from trackfuse.predictor.normalize import Normalizer
from trackfuse.predictor.windows import WindowConfig

FORMAT = "trackfuse-predictor"
VERSION = 2  # 2: no legacy fill-in of missing config fields (version 1 had one)
DIFFUSION_MODELS = ("ltrajdiff", "mid")
MODEL_NAMES = (*DIFFUSION_MODELS, *REGRESSION_MODELS)
DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "ltrajdiff.pt"


def _fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def make_config(name: str, **overrides: Any) -> LTrajDiffConfig | BaselineConfig:
    """The config of model `name` with field overrides (ValueError for an unknown field)."""
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose from {MODEL_NAMES}")
    cls = LTrajDiffConfig if name in DIFFUSION_MODELS else BaselineConfig
    unknown = set(overrides) - _fields(cls)
    if unknown:
        raise ValueError(
            f"model {name!r} has no settings {sorted(unknown)}; known: {sorted(_fields(cls))}"
        )
    if name == "ltrajdiff":
        return LTrajDiffConfig(**overrides)
    if name == "mid":
        return mid_config(**overrides)
    return BaselineConfig(**{**overrides, "name": name})


def build_model(name: str, cfg: LTrajDiffConfig | BaselineConfig) -> nn.Module:
    if name in DIFFUSION_MODELS:
        return LTrajDiff(cfg)  # type: ignore[arg-type]
    return build_baseline(cfg)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A loaded checkpoint (the model is in eval mode, on the CPU)."""

    name: str
    model: nn.Module
    config: LTrajDiffConfig | BaselineConfig
    normalizer: Normalizer
    window: WindowConfig
    data: dict
    train_state: dict | None
    path: Path | None = None


def save_checkpoint(
    path: str | Path,
    *,
    name: str,
    model: nn.Module,
    normalizer: Normalizer,
    window: WindowConfig,
    data: dict | None = None,
    train_state: dict | None = None,
    state_dict: dict | None = None,
) -> Path:
    """Write a checkpoint atomically. `state_dict` (default: the model's) are the weights
    loaded for inference; `train_state` what `--resume` needs."""
    cfg = model.cfg  # type: ignore[attr-defined]
    window_dict = dataclasses.asdict(window)
    window_dict["channels"] = list(window.channels)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model": name,
        "config": cfg.to_dict(),
        "normalizer": normalizer.to_dict(),
        "window": window_dict,
        "data": data or {},
        "state_dict": {k: v.detach().cpu() for k, v in (state_dict or model.state_dict()).items()},
        "train_state": train_state,
    }
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_payload(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt file, pickle of another kind, ...
        raise ValueError(f"{path} is not a trackfuse predictor checkpoint ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(
            f"{path} is not a trackfuse predictor checkpoint (format {FORMAT!r} expected)"
        )
    if payload.get("version") != VERSION:
        raise ValueError(
            f"{path}: checkpoint version {payload.get('version')!r} is not supported (this "
            f"trackfuse reads version {VERSION}); retrain it with `trackfuse train`"
        )
    return payload


def config_dict(name: str, stored: dict) -> dict:
    """The stored config of model `name` as `make_config` keyword arguments.

    Raises:
        ValueError: a field of the model's config is missing (the file was not written by
            `save_checkpoint` of this version).
    """
    d = dict(stored)
    if name not in DIFFUSION_MODELS:
        d.pop("name", None)
    if name in MODEL_NAMES:
        cls = LTrajDiffConfig if name in DIFFUSION_MODELS else BaselineConfig
        missing = sorted(_fields(cls) - set(d) - {"name"})
        if missing:
            raise ValueError(f"config lacks the fields {missing}")
    return d


def load_checkpoint(path: str | Path | None = None) -> Checkpoint:
    """Load a checkpoint (default: the shipped weights/ltrajdiff.pt)."""
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    payload = read_payload(path)
    name = payload["model"]
    try:
        cfg = make_config(name, **config_dict(name, payload["config"]))
        window = WindowConfig(
            **{**payload["window"], "channels": tuple(payload["window"]["channels"])}
        )
        normalizer = Normalizer.from_dict(payload["normalizer"])
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: checkpoint config does not fit this trackfuse ({exc})") from exc
    if len(normalizer.channels) != cfg.phone_dim:
        raise ValueError(
            f"{path}: normaliser has {len(normalizer.channels)} channels, model expects {cfg.phone_dim}"
        )
    model = build_model(name, cfg)
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[:3]
        raise ValueError(f"{path}: weights do not fit the model config: {' '.join(first)}") from exc
    model.eval()
    return Checkpoint(name, model, cfg, normalizer, window, dict(payload.get("data") or {}),
                      payload.get("train_state"), path)  # fmt: skip

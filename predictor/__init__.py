"""trackfuse.predictor: LTrajDiff, its sampler, the learned baselines, training, checkpoints.

Public entry points (imported lazily, so `import trackfuse.predictor` does not load torch):
- `PredictorInfiller(path=None, **kw)` / `LTrajDiffInfiller`: any checkpoint behind
  trackfuse.fill.base.Infiller (None: the shipped weights/ltrajdiff.pt); the `--infill` spec
  factory that wraps them for tracks of any length is `trackfuse.fill.registry.make_infiller`.
- `train(name, train_windows, val_windows, ...)`, `TrainConfig`: the one training loop.
- `load_windows(folders, WindowConfig())`, `Windows`: windows cut from sequence folders.
- `load_checkpoint(path)`, `save_checkpoint(...)`; `LTrajDiff`, `LTrajDiffConfig`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "PredictorInfiller": "infiller",
    "LTrajDiffInfiller": "infiller",
    "train": "train",
    "TrainConfig": "train",
    "load_windows": "windows",
    "Windows": "windows",
    "WindowConfig": "windows",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "DEFAULT_WEIGHTS": "checkpoint",
    "LTrajDiff": "model",
    "LTrajDiffConfig": "model",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"trackfuse.predictor.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'trackfuse.predictor' has no attribute {name!r}")

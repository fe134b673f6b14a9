"""The pipeline with a (tiny, freshly trained) LTrajDiff checkpoint: phone-conditioned
extensions with a spread from several samples, long tracks cut into model windows, and the
demo's third row."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from trackfuse.fill.registry import make_infiller
from trackfuse.fill.window import SpanWindowInfiller
from trackfuse.pipeline import Pipeline, PipelineConfig
from trackfuse.tracker import Tracker
from trackfuse.types import Detections, PhoneFrame, Source

TINY = {"d_model": 16, "d_ff": 32, "n_heads": 2, "n_enc_layers": 1, "n_dec_layers": 1,
        "diffusion_steps": 20}  # fmt: skip


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from trackfuse.predictor.train import TrainConfig, train
    from trackfuse.predictor.windows import synthetic_windows

    torch.manual_seed(0)
    torch.set_num_threads(1)
    tr, va = synthetic_windows(4, seed=1, frames=70), synthetic_windows(2, seed=2, frames=60)
    out = tmp_path_factory.mktemp("ck") / "ltrajdiff.pt"
    train("ltrajdiff", tr, va, model_overrides=TINY, cfg=TrainConfig(epochs=1, batch_size=16),
          out=out, progress=False)  # fmt: skip
    return out


class OnePhone:
    def __init__(self) -> None:
        self.assignment: dict[int, str] = {}

    def on_frame(self, snapshot, phones):  # noqa: ANN001, ANN201
        out = {int(t): f"p{t}" for t, had in zip(snapshot.ids, snapshot.phone_ids) if not had}
        self.assignment.update(out)
        return out or None

    def reidentify(self, new_tracks, candidates):  # noqa: ANN001, ANN201
        return {}

    def last_owner(self, phone_id: str) -> int | None:
        return next((t for t, p in self.assignment.items() if p == phone_id), None)


# LTrajDiff conditions only on boxes with a depth (predictor/infiller.py): give one.
def test_ltrajdiff_extensions_carry_a_spread_from_several_samples(checkpoint: Path) -> None:
    inf = make_infiller(str(checkpoint), samples=4, max_gap_s=10.0)
    assert isinstance(inf, SpanWindowInfiller)
    pipe = Pipeline(None, Tracker(image_size=(640, 480), frame_rate=10.0), OnePhone(), inf,
                    config=PipelineConfig(lag_frames=0, max_spread_frac=100.0))  # fmt: skip
    out = []
    for k in range(1, 21):
        t = (k - 1) / 10
        x = 50.0 + 8 * k
        dets = Detections.empty() if k > 10 else Detections(np.array([[x, 100, x + 40, 200.0]]),
                                                             np.array([0.9]), depth=[6.0])  # fmt: skip
        ph = PhoneFrame(t, ["p1"], np.zeros((1, 19)), np.array([[5.0, 1.0]]), np.array([-50.0]))
        out.append(pipe.step(dets, ph, t))
    ext = [r for r in out[10:] if len(r)]
    assert ext, "a hidden track with a phone must be extended"
    for r in ext:
        assert r.sources[0] == Source.PREDICTED
        assert np.isfinite(r.spread[0, :4]).all() and (r.spread[0, :2] > 0).all()
    assert pipe.fill_calls == 2  # 10 hidden frames, 5 predicted per call (extension_stride)
    # the bound: a spread above 0 px stops the extension at once
    strict = Pipeline(None, Tracker(image_size=(640, 480), frame_rate=10.0), OnePhone(),
                      make_infiller(str(checkpoint), samples=4),
                      config=PipelineConfig(lag_frames=0, max_spread_frac=0.0))  # fmt: skip
    n = 0
    for k in range(1, 21):
        t = (k - 1) / 10
        x = 50.0 + 8 * k
        dets = Detections.empty() if k > 10 else Detections(np.array([[x, 100, x + 40, 200.0]]),
                                                             np.array([0.9]), depth=[6.0])  # fmt: skip
        ph = PhoneFrame(t, ["p1"], np.zeros((1, 19)), np.array([[5.0, 1.0]]), np.array([-50.0]))
        n += len(strict.step(dets, ph, t)) if k > 10 else 0
    assert n == 0


def test_demo_runs_all_rows_with_a_checkpoint(checkpoint: Path, tmp_path: Path) -> None:
    from trackfuse.cli import main

    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "40", "--no-video",
               "--checkpoint", str(checkpoint)])  # fmt: skip
    assert rc == 0
    import json

    rows = json.loads((out / "results.json").read_text())
    assert [r["name"] for r in rows] == [
        "camera-only + linear", "camera + phones", "camera + phones + PDR",
        "camera + phones + LTrajDiff",
    ]  # fmt: skip
    assert not any(r.get("skipped") for r in rows)
    assert (out / "comparison.png").stat().st_size > 1000


def test_make_infiller_samples_with_two_ddim_steps_unless_told(checkpoint: Path) -> None:
    """y_0-predicting checkpoints (the shipped kind) sample with DDIM 2 in the pipeline by
    default; `steps` overrides; a step count below 1 is refused before anything loads."""

    def n_steps(inf: SpanWindowInfiller) -> int:
        return len(inf.inner.scheduler.timesteps)  # type: ignore[attr-defined]

    assert n_steps(make_infiller(str(checkpoint))) == 2
    assert n_steps(make_infiller(str(checkpoint), steps=5)) == 5
    with pytest.raises(ValueError, match="steps must be >= 1"):
        make_infiller(str(checkpoint), steps=0)

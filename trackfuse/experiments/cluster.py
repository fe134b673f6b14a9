"""The trainings of `trackfuse experiments predictor` as pure jobs, run in turn or on Ray.

One job is one training of the protocol: one (model, variant, seed), i.e. one row of a table
for one seed. `run_training_job` is a function of the job and the two window sets alone: it
seeds every generator it touches, sets torch's thread count for its duration, trains (or
resumes) the model into the job's checkpoint path and returns what it learned. The same job
gives bit-identical weights wherever it runs, as long as it runs with the same number of
torch threads on the same kind of CPU (a float reduction split over more threads, or run with
other vector instructions, may round differently).

`run_jobs_on_ray` runs a list of jobs as Ray tasks (`pip install 'trackfuse[cluster]'`):
a local Ray on this machine by default (`address=None`), or a running cluster
(`address="HOST:6379"`, `"auto"`, or `"ray://HOST:10001"` with Ray Client installed).
Nothing needs shared storage: the windows go to the workers once through Ray's object store,
and each checkpoint comes back to this process as bytes, written under the job's path here
(a resumed job takes its checkpoint along the same way). The workers need trackfuse and its
dependencies installed, at the same version as here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import random
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trackfuse.io.atomic import atomic_write_bytes
from trackfuse.predictor.train import TrainConfig, train
from trackfuse.predictor.windows import Windows

#: what to tell a user who asked for Ray without having it
RAY_MISSING = "--ray needs Ray, which is not installed: pip install 'trackfuse[cluster]'"


@dataclass(frozen=True, kw_only=True)
class TrainingJob:
    """One training of the protocol.

    Attributes:
        name: the model ("ltrajdiff", "mid" or a baseline; trackfuse.predictor.checkpoint).
        variant: the table row it belongs to ("full", "no-RMS", ...).
        seed: the training seed (also in `cfg.seed`).
        model_overrides: every model config field that differs from the default (d_model,
            diffusion_steps, the ablation's switch, ...).
        cfg: the training settings (epochs, patience, batch size, budget, seed).
        path: the checkpoint to write (and to resume from when `resume`).
        resume: continue the training state stored at `path`.
        threads: torch intra-op threads while the job runs (>= 1).
        data_description: written into the checkpoint's "data" entry.
    """

    name: str
    variant: str
    seed: int
    model_overrides: dict[str, Any] = field(default_factory=dict)
    cfg: TrainConfig = field(default_factory=TrainConfig)
    path: Path
    resume: bool = False
    threads: int = 1
    data_description: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError(f"TrainingJob.threads must be >= 1, got {self.threads}")
        if self.cfg.seed != self.seed:
            raise ValueError(f"TrainingJob: seed {self.seed} but cfg.seed {self.cfg.seed}")

    @property
    def label(self) -> str:
        """How the job is named in progress lines and errors: "ltrajdiff no-LEM seed 0"."""
        return f"{self.name} {self.variant} seed {self.seed}"


@dataclass(frozen=True)
class TrainingOutcome:
    """What one job learned (the weights are in the checkpoint at `path`).

    Attributes:
        label: TrainingJob.label.
        path: the checkpoint written.
        best_val: the best validation loss (the model's training loss on fixed masks/noise).
        epochs_run: epochs trained by this call (a resumed job counts its new epochs only).
        stopped_early: True when patience ran out.
        history: one dict per epoch of the whole run (train_loss, val_loss, lr, seconds).
    """

    label: str
    path: Path
    best_val: float
    epochs_run: int
    stopped_early: bool
    history: list[dict]


@dataclass(frozen=True, kw_only=True)
class RaySettings:
    """Where and how wide the trainings run on Ray.

    Attributes:
        address: None for a fresh local Ray on this machine; else what `ray.init(address=...)`
            takes ("HOST:6379", "auto", "ray://HOST:10001").
        cpus_per_job: CPUs each training task reserves; also its torch thread count.
        num_cpus: CPUs of the local Ray (None: all of this machine's); only without `address`.
    """

    address: str | None = None
    cpus_per_job: int = 1
    num_cpus: int | None = None

    def __post_init__(self) -> None:
        if self.cpus_per_job < 1:
            raise ValueError(f"--ray-cpus-per-job must be >= 1, got {self.cpus_per_job}")
        if self.num_cpus is not None and self.num_cpus < 1:
            raise ValueError(f"--ray-num-cpus must be >= 1, got {self.num_cpus}")
        if self.num_cpus is not None and self.address is not None:
            raise ValueError(
                "--ray-num-cpus sizes a local Ray; a cluster at --ray ADDRESS has its own CPUs"
            )


class TrainingJobError(RuntimeError):
    """A training job failed on a Ray worker; the message names the job, `__cause__` is the
    worker's exception (with its remote traceback)."""


@contextlib.contextmanager
def _seeded(seed: int, threads: int) -> Iterator[None]:
    """Seed Python's, numpy's and torch's global generators and set torch's thread count for
    the block; the caller's generator states and thread count are put back afterwards."""
    py_state, np_state = random.getstate(), np.random.get_state()  # noqa: NPY002
    torch_state, old_threads = torch.get_rng_state(), torch.get_num_threads()
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (the legacy global generator: seeded for any user of it)
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002
        torch.set_rng_state(torch_state)
        torch.set_num_threads(old_threads)


def run_training_job(
    job: TrainingJob,
    train_windows: Windows,
    val_windows: Windows,
    *,
    path: str | Path | None = None,
    progress: bool = False,
) -> TrainingOutcome:
    """Run one training job: a pure function of `job` and the two window sets.

    Args:
        job: what to train and where (`job.path`).
        train_windows, val_windows: the corpus windows (N, T = 50 frames at 10 Hz).
        path: write (and resume from) this checkpoint instead of `job.path` (a Ray worker's
            scratch copy).
        progress: training progress bars and epoch lines on stderr.
    Returns:
        TrainingOutcome; the checkpoint at `path` (or `job.path`) holds the best weights and
        the training state.
    """
    out = Path(path) if path is not None else job.path
    with _seeded(job.seed, job.threads):
        res = train(job.name, train_windows, val_windows, model_overrides=dict(job.model_overrides),
                    cfg=job.cfg, out=out, resume=job.resume, progress=progress,
                    data_description=dict(job.data_description))  # fmt: skip
    return TrainingOutcome(job.label, out, float(res.best_val), int(res.epochs_run),
                           bool(res.stopped_early), list(res.history))  # fmt: skip


def _train_on_worker(
    job: TrainingJob, train_windows: Windows, val_windows: Windows, checkpoint: bytes | None
) -> tuple[TrainingOutcome, bytes]:
    """The body of one Ray task: the job in a scratch folder of the worker; returns the
    outcome and the checkpoint's bytes (`checkpoint`: the one to resume from, else None)."""
    with tempfile.TemporaryDirectory(prefix="trackfuse-job-") as tmp:
        scratch = Path(tmp) / job.path.name
        if checkpoint is not None:
            scratch.write_bytes(checkpoint)
        outcome = run_training_job(job, train_windows, val_windows, path=scratch)
        blob = scratch.read_bytes()
    return dataclasses.replace(outcome, path=job.path), blob


def require_ray() -> Any:  # noqa: ANN401  (the ray module, an optional dependency)
    """The `ray` module, or ImportError with the one line saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_MISSING) from exc
    return ray


def _init_ray(ray: Any, settings: RaySettings) -> bool:  # noqa: ANN401
    """Start or join Ray quietly (no dashboard, no worker output, errors only); True when this
    call did (and so should shut it down), False when Ray was already up in this process."""
    if ray.is_initialized():
        return False
    quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.ERROR}
    if settings.address is None:
        ray.init(address="local", num_cpus=settings.num_cpus or os.cpu_count() or 1, **quiet)
    else:
        try:
            ray.init(address=settings.address, **quiet)
        except ConnectionError as exc:
            raise ConnectionError(
                f"{exc} (a cluster with token authentication, as `ray start` sets one up by "
                "default, also needs RAY_AUTH_MODE=token and its token here: RAY_AUTH_TOKEN or "
                "~/.ray/auth_token)"
            ) from exc
    return True


def run_jobs_on_ray(
    jobs: Sequence[TrainingJob],
    train_windows: Windows,
    val_windows: Windows,
    settings: RaySettings = RaySettings(),
    *,
    progress: bool = True,
) -> list[TrainingOutcome]:
    """Run `jobs` as Ray tasks, `settings.cpus_per_job` CPUs (and torch threads) each, and
    write each checkpoint to its `job.path` here as it finishes.

    Args:
        jobs: the trainings (their `threads` are replaced by `settings.cpus_per_job`).
        train_windows, val_windows: put once into the object store, shared by every task.
        settings: the cluster (a local Ray by default, shut down afterwards; a Ray already
            initialised in this process is used as it is and left running).
        progress: a tqdm bar on stderr, advanced as jobs finish (in any order).
    Returns:
        the outcomes, in the order of `jobs`.
    Raises:
        ImportError: Ray is not installed (the message says how to install it).
        TrainingJobError: a job failed; the other jobs are cancelled.
    """
    if not jobs:
        return []
    ray = require_ray()
    from tqdm import tqdm

    started = _init_ray(ray, settings)
    pending: dict = {}
    try:
        task = ray.remote(num_cpus=settings.cpus_per_job, max_retries=0)(_train_on_worker)
        train_ref, val_ref = ray.put(train_windows), ray.put(val_windows)
        for i, job in enumerate(jobs):
            job = dataclasses.replace(job, threads=settings.cpus_per_job)
            blob = job.path.read_bytes() if job.resume else None
            pending[task.remote(job, train_ref, val_ref, blob)] = (i, job)
        outcomes: list[TrainingOutcome | None] = [None] * len(jobs)
        with tqdm(total=len(jobs), desc="trainings on Ray", unit="job", disable=not progress,
                  file=sys.stderr) as bar:  # fmt: skip
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                i, job = pending.pop(ref)
                try:
                    outcome, blob = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    cause = getattr(exc, "cause", None) or exc
                    first = (str(cause).strip().splitlines() or [""])[0]
                    raise TrainingJobError(
                        f"training job {job.label} failed on Ray: {type(cause).__name__}: {first}"
                    ) from exc
                atomic_write_bytes(job.path, blob)
                outcomes[i] = outcome
                bar.set_postfix_str(job.label, refresh=False)
                bar.update(1)
        return [o for o in outcomes if o is not None]
    finally:
        for ref in pending:  # a failure or an interrupt: the rest are not waited for
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        if started:
            ray.shutdown()

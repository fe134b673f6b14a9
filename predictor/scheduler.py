"""Diffusion schedules and samplers, separate from the network (diffusers style).

    forward:  y_k = sqrt(a_bar_k) y_0 + sqrt(1 - a_bar_k) eps,   a_bar_k = prod_{j<=k} (1 - beta_j)
    DDPM:     y_{k-1} = 1/sqrt(alpha_k) (y_k - beta_k / sqrt(1 - a_bar_k) eps_hat) + sigma_k z
    DDIM:     y_prev = sqrt(a_bar_prev) y0_hat + sqrt(1 - a_bar_prev - s^2) eps_hat + s z,
              s = eta sqrt((1 - a_bar_prev)/(1 - a_bar_k)) sqrt(1 - a_bar_k / a_bar_prev)

`set_timesteps(n)` chooses the reverse steps, `step(eps_hat, k, y)` makes one, returning the
previous sample and the predicted clean sample. `apply_conditioning` writes the seen frames back
after each step (jannerm/diffuser's inpainting): decision — the seen frames are written back
noised to the level of the step just reached (q(y_prev | y_0), RePaint style), since the
network was trained on uniformly noised inputs; the last step writes them back clean.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch


def beta_schedule(num_steps: int, schedule: str = "cosine") -> torch.Tensor:
    """(K,) float64 betas. "cosine": Nichol & Dhariwal (s = 0.008, beta <= 0.999);
    "linear": 1e-4 .. 0.02 scaled to K = 1000 (Ho et al.)."""
    if num_steps < 2:
        raise ValueError(f"need at least 2 diffusion steps, got {num_steps}")
    if schedule == "cosine":
        s = 0.008
        t = torch.linspace(0, num_steps, num_steps + 1, dtype=torch.float64) / num_steps
        f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
        a_bar = f / f[0]
        return (1 - a_bar[1:] / a_bar[:-1]).clamp(max=0.999)
    if schedule == "linear":
        scale = 1000.0 / num_steps
        return torch.linspace(scale * 1e-4, scale * 0.02, num_steps, dtype=torch.float64)
    raise ValueError(f"unknown beta schedule {schedule!r} (cosine, linear)")


@dataclass(frozen=True)
class SchedulerOutput:
    prev_sample: torch.Tensor  # y_{k_prev} (B, T, 5)
    pred_original_sample: torch.Tensor  # y0_hat (B, T, 5)


class DDPMScheduler:
    """Ancestral sampler over every training step (Ho et al. 2020), posterior variance beta~."""

    def __init__(
        self,
        num_train_timesteps: int = 1000,
        *,
        schedule: str = "cosine",
        clip_sample: float = 10.0,
        prediction_type: str = "epsilon",
    ):
        if prediction_type not in ("epsilon", "sample"):
            raise ValueError(
                f"prediction_type must be 'epsilon' or 'sample', got {prediction_type!r}"
            )
        self.prediction_type = prediction_type
        self.num_train_timesteps = num_train_timesteps
        self.schedule = schedule
        self.clip_sample = clip_sample
        self.betas = beta_schedule(num_train_timesteps, schedule)  # (K,)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)  # a_bar_k
        self.timesteps = torch.arange(num_train_timesteps - 1, -1, -1)

    def set_timesteps(self, num_inference_steps: int | None = None) -> None:
        """DDPM runs every step; any other count is refused (use DDIMScheduler)."""
        n = num_inference_steps or self.num_train_timesteps
        if n != self.num_train_timesteps:
            raise ValueError(
                f"DDPM samples with all {self.num_train_timesteps} steps; use DDIMScheduler for {n}"
            )
        self.timesteps = torch.arange(self.num_train_timesteps - 1, -1, -1)

    def previous_timestep(self, k: int) -> int:
        return k - 1

    def _a_bar(self, k: int, like: torch.Tensor) -> torch.Tensor:
        return (self.alphas_cumprod[k] if k >= 0 else torch.tensor(1.0, dtype=torch.float64)).to(
            like
        )

    def add_noise(
        self, x0: torch.Tensor, noise: torch.Tensor, k: torch.Tensor | int
    ) -> torch.Tensor:
        """q(y_k | y_0): (B, T, D) with per-window steps k (B,) or one int step."""
        if isinstance(k, int):
            a = self._a_bar(k, x0)
            return a.sqrt() * x0 + (1 - a).sqrt() * noise
        a = self.alphas_cumprod.to(x0.device)[k].to(x0.dtype).view(-1, *([1] * (x0.ndim - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def _x0(self, model_output: torch.Tensor, k: int, y: torch.Tensor) -> torch.Tensor:
        a = self._a_bar(k, y)
        if self.prediction_type == "sample":
            x0 = model_output  # the network predicts y0 directly
        else:
            x0 = (
                y - (1 - a).sqrt() * model_output
            ) / a.sqrt()  # y0_hat = (y_k - sqrt(1-a_bar) eps) / sqrt(a_bar)
        return x0.clamp(-self.clip_sample, self.clip_sample) if self.clip_sample else x0

    def step(
        self,
        model_output: torch.Tensor,
        timestep: int,
        sample: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> SchedulerOutput:
        k = int(timestep)
        a_bar, a_bar_prev = self._a_bar(k, sample), self._a_bar(k - 1, sample)
        beta = self.betas[k].to(sample)
        x0 = self._x0(model_output, k, sample)
        # posterior mean  mu~ = sqrt(a_bar_prev) beta / (1 - a_bar) x0 + sqrt(alpha) (1 - a_bar_prev) / (1 - a_bar) y_k
        mean = (a_bar_prev.sqrt() * beta / (1 - a_bar)) * x0 + (
            (1 - beta).sqrt() * (1 - a_bar_prev) / (1 - a_bar)
        ) * sample
        if k > 0:
            var = beta * (1 - a_bar_prev) / (1 - a_bar)  # beta~_k
            z = torch.randn(sample.shape, generator=generator, dtype=sample.dtype).to(sample.device)
            mean = mean + var.sqrt() * z
        return SchedulerOutput(mean, x0)


class DDIMScheduler(DDPMScheduler):
    """DDIM (Song et al. 2021) with any number of steps; eta = 0 is deterministic."""

    def __init__(
        self,
        num_train_timesteps: int = 1000,
        *,
        schedule: str = "cosine",
        eta: float = 0.0,
        clip_sample: float = 10.0,
        prediction_type: str = "epsilon",
    ):
        super().__init__(num_train_timesteps, schedule=schedule, clip_sample=clip_sample,
                         prediction_type=prediction_type)  # fmt: skip
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"DDIM eta must be in [0, 1], got {eta}")
        self.eta = eta
        self.set_timesteps(50 if num_train_timesteps >= 50 else num_train_timesteps)

    def set_timesteps(self, num_inference_steps: int | None = None) -> None:
        """Evenly spaced steps from K-1 down to 0 ("trailing" spacing, so the first step
        starts from pure noise)."""
        n = num_inference_steps or self.num_train_timesteps
        if not 1 <= n <= self.num_train_timesteps:
            raise ValueError(f"DDIM steps must be in [1, {self.num_train_timesteps}], got {n}")
        steps = torch.linspace(self.num_train_timesteps - 1, 0, n).round().long()
        self.timesteps = torch.unique_consecutive(steps)
        self._prev = {int(a): int(b) for a, b in zip(self.timesteps[:-1], self.timesteps[1:])}
        self._prev[int(self.timesteps[-1])] = -1

    def previous_timestep(self, k: int) -> int:
        return self._prev[int(k)]

    def step(
        self,
        model_output: torch.Tensor,
        timestep: int,
        sample: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> SchedulerOutput:
        k = int(timestep)
        k_prev = self.previous_timestep(k)
        a_bar, a_bar_prev = self._a_bar(k, sample), self._a_bar(k_prev, sample)
        x0 = self._x0(model_output, k, sample)
        eps = (sample - a_bar.sqrt() * x0) / (1 - a_bar).sqrt()  # eps re-derived after clipping
        s = self.eta * ((1 - a_bar_prev) / (1 - a_bar)).sqrt() * (1 - a_bar / a_bar_prev).sqrt()
        prev = a_bar_prev.sqrt() * x0 + (1 - a_bar_prev - s**2).clamp(min=0).sqrt() * eps
        if self.eta > 0 and k_prev >= 0:
            z = torch.randn(sample.shape, generator=generator, dtype=sample.dtype).to(sample.device)
            prev = prev + s * z
        return SchedulerOutput(prev, x0)


def apply_conditioning(
    sample: torch.Tensor, known: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Write the known frames into the sample: (B, T, D) where mask (B, T) is True."""
    return torch.where(mask[..., None], known, sample)


def sample_loop(
    denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    scheduler: DDPMScheduler,
    shape: tuple[int, ...],
    *,
    known: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
    x_T: str = "noise",
) -> torch.Tensor:
    """Run the reverse process from N(0, I) (or from 0: `x_T`).

    Args:
        denoise: (y (B, T, D), k (B,)) -> eps_hat (B, T, D) (the condition is bound inside).
        scheduler: with `set_timesteps` already called.
        known, mask: optional (B, T, D) clean values and (B, T) bool; when given, the known
            frames are written back after every step (noised to the step reached, clean at 0).
        x_T: "noise" (x_T ~ N(0, I), the sampler) or "zero" (x_T = 0 and the written-back
            frames noised with 0, i.e. their mean: with a deterministic scheduler, DDIM eta 0,
            one deterministic path that approximates the conditional mean).
    Returns:
        y_0 (B, T, D).
    """
    if x_T not in ("noise", "zero"):
        raise ValueError(f"x_T must be 'noise' or 'zero', got {x_T!r}")
    zero = x_T == "zero"
    y = (
        torch.zeros(shape, device=device)
        if zero
        else torch.randn(shape, generator=generator).to(device)
    )
    write_back = known is not None and mask is not None
    for k in scheduler.timesteps.tolist():
        kk = torch.full((shape[0],), k, dtype=torch.long, device=device)
        y = scheduler.step(denoise(y, kk), k, y, generator=generator).prev_sample
        if write_back:
            k_prev = scheduler.previous_timestep(k)
            if k_prev >= 0:
                noise = (
                    torch.zeros(shape, device=device)
                    if zero
                    else torch.randn(shape, generator=generator).to(device)
                )
                y = apply_conditioning(y, scheduler.add_noise(known, noise, k_prev), mask)
            else:
                y = apply_conditioning(y, known, mask)
    return y

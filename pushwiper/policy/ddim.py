"""DDIM with sample (x0) prediction, written in closed form (no diffusers).

Forward process: ``x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps`` with ``abar`` the
cumulative product of ``1 - beta``.  The network predicts ``x0`` directly
(``prediction_type="sample"``).  A deterministic DDIM step (eta = 0) from ``t`` to
``t_prev`` is::

    x0_hat  = clip(model(x_t, t), -1, 1)                    # if clip_sample
    eps_hat = (x_t - sqrt(abar_t) x0_hat) / sqrt(1 - abar_t)
    x_prev  = sqrt(abar_prev) x0_hat + sqrt(1 - abar_prev) eps_hat

with ``abar_prev = 1`` past the last step (diffusers' ``set_alpha_to_one=True``).
``eps_hat`` is derived from the *clipped* x0 (diffusers' ``use_clipped_model_output``),
so the final sample equals the last clipped prediction.  Note that diffusers 0.11-0.14
used ``x0_hat`` in place of ``eps_hat`` in the direction term for sample prediction;
this module does not.  Timesteps use diffusers' "leading" spacing: 10 of 100 gives
``[90, 80, ..., 0]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pushwiper.errors import InvalidInputError


def betas_for(schedule: str, num_train_timesteps: int) -> np.ndarray:
    """(T,) float64 noise variances of ``schedule`` ("squaredcos_cap_v2" or "linear")."""
    T = int(num_train_timesteps)
    if T < 1:
        raise InvalidInputError(f"num_train_timesteps must be >= 1, got {num_train_timesteps}")
    if schedule == "linear":
        return np.linspace(1e-4, 0.02, T, dtype=np.float64)
    if schedule == "squaredcos_cap_v2":

        def alpha_bar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

        return np.array(
            [min(1 - alpha_bar((i + 1) / T) / alpha_bar(i / T), 0.999) for i in range(T)],
            dtype=np.float64,
        )
    raise InvalidInputError(f"schedule must be 'squaredcos_cap_v2' or 'linear', got {schedule!r}")


def inference_timesteps(num_train_timesteps: int, num_inference_steps: int) -> np.ndarray:
    """Descending int timesteps, "leading" spacing: (100, 10) -> [90, 80, ..., 0]."""
    if not 1 <= num_inference_steps <= num_train_timesteps:
        raise InvalidInputError(
            f"num_inference_steps must be in [1, {num_train_timesteps}], got {num_inference_steps}"
        )
    ratio = num_train_timesteps // num_inference_steps
    return (np.arange(num_inference_steps) * ratio)[::-1].astype(np.int64)


class DDIM:
    """Noise schedule + DDIM sampler for a sample-predicting network (torch tensors)."""

    def __init__(
        self,
        num_train_timesteps: int = 100,
        num_inference_steps: int = 10,
        beta_schedule: str = "squaredcos_cap_v2",
        clip_sample: bool = True,
    ) -> None:
        self.num_train_timesteps = int(num_train_timesteps)
        self.betas = betas_for(beta_schedule, num_train_timesteps)
        self.alphas_cumprod = np.cumprod(1.0 - self.betas)
        self.timesteps = inference_timesteps(num_train_timesteps, num_inference_steps)
        self.clip_sample = bool(clip_sample)
        self._cache: dict = {}

    def _abar(self, like):
        """alphas_cumprod as a tensor on ``like``'s device/dtype (cached)."""
        key = (like.device, like.dtype)
        if key not in self._cache:
            import torch

            self._cache[key] = torch.as_tensor(self.alphas_cumprod, dtype=like.dtype).to(
                like.device
            )
        return self._cache[key]

    def add_noise(self, x0, noise, t):
        """``x_t`` for clean ``x0`` (B, ...), ``noise`` like x0 and int timesteps ``t`` (B,)."""
        abar = self._abar(x0)[t].reshape(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def step(self, x0_pred, t: int, x_t, t_prev: int):
        """One DDIM update (eta = 0) from ``t`` to ``t_prev`` (< 0: the final step)."""
        abar = self.alphas_cumprod
        a_t = float(abar[t])
        a_prev = float(abar[t_prev]) if t_prev >= 0 else 1.0
        if self.clip_sample:
            x0_pred = x0_pred.clamp(-1.0, 1.0)
        eps = (x_t - math.sqrt(a_t) * x0_pred) / math.sqrt(1.0 - a_t)
        return math.sqrt(a_prev) * x0_pred + math.sqrt(1.0 - a_prev) * eps

    def sample(self, model: Callable, x_T):
        """Run the reverse process from ``x_T`` with ``model(x_t, t_int) -> x0``."""
        x = x_T
        ts = self.timesteps.tolist()
        for i, t in enumerate(ts):
            t_prev = ts[i + 1] if i + 1 < len(ts) else -1
            x = self.step(model(x, t), t, x, t_prev)
        return x

"""DDIM sampler against the closed-form DDIM trajectory (sample prediction)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError  # noqa: E402
from pushwiper.policy.ddim import DDIM, betas_for, inference_timesteps  # noqa: E402


def test_leading_timesteps_match_diffusers_default():
    assert inference_timesteps(100, 10).tolist() == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
    with pytest.raises(InvalidInputError, match="num_inference_steps"):
        inference_timesteps(100, 101)


@pytest.mark.parametrize("schedule", ["squaredcos_cap_v2", "linear"])
def test_schedule_is_a_valid_variance_schedule(schedule):
    b = betas_for(schedule, 100)
    assert b.shape == (100,) and np.all(b > 0) and np.all(b <= 0.999)
    abar = np.cumprod(1 - b)
    assert np.all(np.diff(abar) < 0)
    # the cosine schedule's closed form: abar_t = f(t) / f(0), f(t) = cos^2((t/T + s)/(1 + s) pi/2)
    if schedule == "squaredcos_cap_v2":

        def f(t):
            return np.cos((t / 100 + 0.008) / 1.008 * np.pi / 2) ** 2

        t = np.arange(1, 100)
        np.testing.assert_allclose(abar[:-1], f(t) / f(0), rtol=1e-9)


def test_oracle_model_retraces_the_deterministic_trajectory():
    """With a model that returns the true x0, every DDIM state is exactly
    sqrt(abar_t) x0 + sqrt(1 - abar_t) eps for the eps fixed by x_T (eta = 0)."""
    d = DDIM(100, 10, clip_sample=True)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand((4, 16, 3), generator=g, dtype=torch.float64) * 2 - 1
    eps = torch.randn((4, 16, 3), generator=g, dtype=torch.float64)
    ts = d.timesteps.tolist()
    abar = d.alphas_cumprod
    x = np.sqrt(abar[ts[0]]) * x0 + np.sqrt(1 - abar[ts[0]]) * eps
    for i, t in enumerate(ts):
        t_prev = ts[i + 1] if i + 1 < len(ts) else -1
        x = d.step(x0, t, x, t_prev)
        a_prev = abar[t_prev] if t_prev >= 0 else 1.0
        expected = np.sqrt(a_prev) * x0 + np.sqrt(1 - a_prev) * eps
        torch.testing.assert_close(x, expected, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(x, x0)


def test_sample_returns_the_oracle_x0_and_differs_from_the_old_diffusers_bug():
    d = DDIM(100, 10)
    g = torch.Generator().manual_seed(1)
    x0 = torch.rand((2, 16, 3), generator=g, dtype=torch.float64) * 2 - 1
    xT = torch.randn((2, 16, 3), generator=g, dtype=torch.float64)
    out = d.sample(lambda x, t: x0, xT)
    torch.testing.assert_close(out, x0)
    # diffusers 0.11-0.14 used x0 in the direction term: x_prev = sqrt(a') x0 + sqrt(1-a') x0
    t, t_prev = 90, 80
    a_t, a_p = d.alphas_cumprod[t], d.alphas_cumprod[t_prev]
    buggy = np.sqrt(a_p) * x0 + np.sqrt(1 - a_p) * x0
    right = d.step(x0, t, xT, t_prev)
    eps = (xT - np.sqrt(a_t) * x0) / np.sqrt(1 - a_t)
    torch.testing.assert_close(right, np.sqrt(a_p) * x0 + np.sqrt(1 - a_p) * eps)
    assert not torch.allclose(right, buggy)


def test_clip_sample_clips_the_prediction():
    d = DDIM(100, 10, clip_sample=True)
    x = torch.zeros((1, 16, 3), dtype=torch.float64)
    out = d.step(torch.full_like(x, 5.0), 0, x, -1)  # final step returns the clipped x0
    torch.testing.assert_close(out, torch.ones_like(x))
    d2 = DDIM(100, 10, clip_sample=False)
    torch.testing.assert_close(d2.step(torch.full_like(x, 5.0), 0, x, -1), torch.full_like(x, 5.0))


def test_add_noise_is_variance_preserving():
    d = DDIM(100, 10)
    g = torch.Generator().manual_seed(2)
    x0 = torch.zeros((20000, 1), dtype=torch.float64)
    t = torch.full((20000,), 50, dtype=torch.long)
    xt = d.add_noise(x0, torch.randn((20000, 1), generator=g, dtype=torch.float64), t)
    assert abs(float(xt.var()) - (1 - d.alphas_cumprod[50])) < 0.03

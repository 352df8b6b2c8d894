"""The schedule on its own: golden numbers, noising, and the DDIM/DDPM steps."""
import math

import pytest
import torch

from runtime.model.schedule import DiffusionSchedule, ScheduleConfig


def test_cosine_schedule_golden_values():
    s = DiffusionSchedule()
    ab = s.alphas_cumprod
    assert len(ab) == 1000 and torch.all(ab[1:] < ab[:-1])
    f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
    assert ab[0].item() == pytest.approx(f(1 / 1000) / f(0), rel=1e-12)
    assert ab[499].item() == pytest.approx(f(0.5) / f(0), rel=1e-9)
    assert ab[-1].item() < 1e-6 and s.betas.max().item() <= 0.999


def test_add_noise_matches_the_closed_form():
    s = DiffusionSchedule()
    x0, noise = torch.randn(2, 5, 3), torch.randn(2, 5, 3)
    t = torch.tensor([0, 700])
    out = s.add_noise(x0, noise, t)
    ab = s.alphas_cumprod[700].float()
    torch.testing.assert_close(out[1], ab.sqrt() * x0[1] + (1 - ab).sqrt() * noise[1])


def test_respaced_timesteps_start_from_pure_noise():
    s = DiffusionSchedule()
    steps = s.set_timesteps(10)
    assert steps.tolist()[0] == 999 and steps.tolist()[-1] == 0 and len(steps) == 10
    assert len(s.set_timesteps(mode="ddpm")) == 1000
    with pytest.raises(ValueError):
        s.set_timesteps(0)
    with pytest.raises(ValueError):
        s.set_timesteps(10, mode="euler")


def test_ddim_step_with_the_true_x0_lands_on_q_sample():
    """Deterministic DDIM from x_t with the exact x0 gives x_prev = q(x_prev | x0, eps)."""
    s = DiffusionSchedule()
    s.set_timesteps(10)
    x0, eps = torch.randn(1, 4, 2, dtype=torch.float64), torch.randn(1, 4, 2, dtype=torch.float64)
    t, prev = 999, s.previous_timestep(999)
    x_t = s.add_noise(x0, eps, torch.tensor([t]))
    x_prev = s.step(x0, t, x_t)
    torch.testing.assert_close(x_prev, s.add_noise(x0, eps, torch.tensor([prev])))
    assert torch.equal(s.step(x0, 0, x_t), x0)  # the last step returns x0


def test_ddpm_step_variance_is_the_posterior_variance():
    s = DiffusionSchedule()
    s.set_timesteps(mode="ddpm")
    x0 = torch.zeros(20000, 1, dtype=torch.float64)
    x_t = torch.zeros_like(x0)
    out = s.step(x0, 500, x_t, torch.Generator().manual_seed(0))
    ab_t, ab_prev = s.alphas_cumprod[500], s.alphas_cumprod[499]
    posterior = (1 - ab_prev) / (1 - ab_t) * s.betas[500]
    assert out.var().item() == pytest.approx(posterior.item(), rel=0.05)


def test_randomness_only_through_the_generator():
    s = DiffusionSchedule()
    s.set_timesteps(mode="ddpm")
    x = torch.randn(3, 4)
    a = s.step(x, 100, x, torch.Generator().manual_seed(5))
    b = s.step(x, 100, x, torch.Generator().manual_seed(5))
    assert torch.equal(a, b)

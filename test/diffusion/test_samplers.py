"""The schedulers' steps against their closed forms."""

import pytest
import torch

from difftraj_ros.diffusion.samplers import build_scheduler
from difftraj_ros.diffusion.schedule import NoiseSchedule


def test_unknown_sampler_is_rejected():
    with pytest.raises(ValueError, match="ddpm"):
        build_scheduler("euler", NoiseSchedule(10))


def test_ddim_step_is_the_closed_form_and_ends_at_the_predicted_x0():
    schedule = NoiseSchedule(100)
    scheduler = build_scheduler("ddim", schedule)
    scheduler.set_timesteps(5)
    t = scheduler.timesteps[1]
    p = scheduler.prev_timestep(t)
    x, eps = torch.randn(3, 4, dtype=torch.float64), torch.randn(3, 4, dtype=torch.float64)
    abar_t, abar_p = float(schedule.alpha_bar[t]), float(schedule.alpha_bar[p])
    x0 = (x - (1 - abar_t) ** 0.5 * eps) / abar_t ** 0.5
    torch.testing.assert_close(scheduler.step(eps, t, x), abar_p ** 0.5 * x0 + (1 - abar_p) ** 0.5 * eps)
    last = scheduler.timesteps[-1]
    torch.testing.assert_close(scheduler.step(eps, last, x), scheduler.predicted_x0(eps, last, x))


def test_dpm_solver_first_step_equals_ddim_and_the_second_uses_the_history():
    schedule = NoiseSchedule(100)
    ddim, dpm = build_scheduler("ddim", schedule), build_scheduler("dpmpp2m", schedule)
    ddim.set_timesteps(6)
    dpm.set_timesteps(6)
    x, eps = torch.randn(3, 4, dtype=torch.float64), torch.randn(3, 4, dtype=torch.float64)
    t0, t1 = dpm.timesteps[:2]
    torch.testing.assert_close(dpm.step(eps, t0, x), ddim.step(eps, t0, x))
    assert not torch.allclose(dpm.step(eps + 1.0, t1, x), ddim.step(eps + 1.0, t1, x))
    dpm.set_timesteps(6)   # a new sequence forgets the history
    torch.testing.assert_close(dpm.step(eps, t0, x), ddim.step(eps, t0, x))

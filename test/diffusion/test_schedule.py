import math

import pytest
import torch

from difftraj_ros.diffusion.schedule import NoiseSchedule


def test_cosine_schedule_matches_closed_form():
    schedule = NoiseSchedule(1000)
    s = 0.008

    def f(u):
        return math.cos((u / 1000 + s) / (1 + s) * math.pi / 2) ** 2

    for t in (0, 1, 10, 250, 500, 900):
        assert float(schedule.alpha_bar[t]) == pytest.approx(f(t + 1) / f(0), rel=1e-9)
        assert float(schedule.betas[t]) == pytest.approx(1 - f(t + 1) / f(t), rel=1e-7)
    assert float(schedule.betas.max()) <= 0.999
    assert torch.allclose(schedule.alpha_bar, torch.cumprod(1 - schedule.betas, 0))
    assert torch.allclose(schedule.sigmas ** 2, 1 - schedule.alpha_bar)


def test_alpha_bar_decreases_from_one_to_zero():
    schedule = NoiseSchedule(100)
    assert torch.all(schedule.alpha_bar[1:] < schedule.alpha_bar[:-1])
    assert float(schedule.alpha_bar[0]) > 0.999
    assert float(schedule.alpha_bar[-1]) < 1e-6
    assert float(schedule.alpha_bar_at(-1)) == 1.0


def test_add_noise_is_the_forward_process():
    schedule = NoiseSchedule(50)
    x0, noise = torch.randn(3, 20, 17), torch.randn(3, 20, 17)
    t = torch.tensor([0, 20, 49])
    x_t = schedule.add_noise(x0, noise, t)
    for i in range(3):
        abar = float(schedule.alpha_bar[t[i]])
        assert torch.allclose(x_t[i], abar ** 0.5 * x0[i] + (1 - abar) ** 0.5 * noise[i], atol=1e-6)


def test_timesteps_start_where_the_signal_is_not_vanishing():
    schedule = NoiseSchedule(1000)
    start = schedule.sampling_start
    assert float(schedule.alpha_bar[start]) >= 1e-4 > float(schedule.alpha_bar[start + 1])
    assert 985 < start < 999
    steps = schedule.timesteps(20)
    assert steps[0] == start and steps[-1] == 0 and len(steps) == 20
    assert all(a > b for a, b in zip(steps, steps[1:]))
    assert schedule.timesteps(start + 1) == list(range(start, -1, -1))
    log_snr = torch.log(schedule.alpha_bar / (1 - schedule.alpha_bar))
    gaps = torch.diff(log_snr[steps])
    assert float(gaps.max()) < 1.5 * float(gaps.median())  # uniform in log-SNR, up to rounding
    for count in (2, 3, 50, 500, start):
        small = schedule.timesteps(count)
        assert len(small) == count and small[0] == start and small[-1] == 0
        assert all(a > b for a, b in zip(small, small[1:]))
    with pytest.raises(ValueError, match=f"1..{start + 1}"):
        schedule.timesteps(start + 2)
    with pytest.raises(ValueError):
        NoiseSchedule(1)

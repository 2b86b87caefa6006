"""Samplers against distributions whose exact score is known.

For data x_0 ~ N(μ, s² I) the noised marginal is N(√ᾱ μ, (ᾱ s² + 1 − ᾱ) I), so the exact
ε-prediction is ε*(x, t) = σ_t (x − √ᾱ μ) / (ᾱ s² + 1 − ᾱ), and both samplers must recover
N(μ, s² I).
"""

import pytest
import torch

from difftraj_ros.diffusion.samplers import resampling_plan, reverse_sample
from difftraj_ros.diffusion.schedule import NoiseSchedule

MU, S = 1.5, 0.3


def exact_eps(schedule):
    def eps(x, t):
        abar = float(schedule.alpha_bar[t])
        return (1 - abar) ** 0.5 * (x - abar ** 0.5 * MU) / (abar * S * S + 1 - abar)
    return eps


@pytest.mark.parametrize("sampler, steps", [("ddpm", None), ("ddim", 198)])
def test_sampler_recovers_gaussian(sampler, steps):
    schedule = NoiseSchedule(200)
    x = reverse_sample(exact_eps(schedule), schedule, (4000, 2), sampler=sampler, steps=steps,
                       generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert float(x.mean()) == pytest.approx(MU, abs=0.02)
    assert float(x.std()) == pytest.approx(S, rel=0.05)


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_fewer_steps_shrink_the_spread_less_as_steps_grow(sampler):
    """Respaced sampling with an exact score under-disperses (Cauchy–Schwarz per step); the error
    must fall as steps are added."""
    schedule = NoiseSchedule(200)
    errors = []
    for steps in (10, 40, 198):
        x = reverse_sample(exact_eps(schedule), schedule, (4000, 2), sampler=sampler, steps=steps,
                           generator=torch.Generator().manual_seed(1), dtype=torch.float64)
        errors.append(abs(float(x.std()) - S))
    assert errors[0] > errors[1] > errors[2]


def test_ddim_is_deterministic_given_the_initial_noise():
    schedule = NoiseSchedule(100)
    a = reverse_sample(exact_eps(schedule), schedule, (5, 3), steps=10, generator=torch.Generator().manual_seed(3))
    b = reverse_sample(exact_eps(schedule), schedule, (5, 3), steps=10, generator=torch.Generator().manual_seed(3))
    c = reverse_sample(exact_eps(schedule), schedule, (5, 3), steps=10, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_callback_sees_every_step_then_the_result():
    schedule = NoiseSchedule(100)
    seen = []
    out = reverse_sample(exact_eps(schedule), schedule, (2, 2), steps=5, callback=lambda t, x: seen.append((t, x)),
                         generator=torch.Generator().manual_seed(0))
    assert [t for t, _ in seen] == schedule.timesteps(5) + [-1]
    assert torch.equal(seen[-1][1], out)


def test_unknown_sampler_is_rejected():
    with pytest.raises(ValueError, match="ddpm"):
        reverse_sample(lambda x, t: x, NoiseSchedule(10), (1, 1), sampler="euler")


@pytest.mark.parametrize("resample, jump", [(3, 1), (3, 4)])
def test_resampling_plan_walks_to_the_end_with_the_stated_reverse_steps(resample, jump):
    count = 10
    plan = resampling_plan(count, resample, jump)
    assert plan[0][0] == 0 and plan[-1][1] == count
    assert all(b == a + 1 or b == a - jump for a, b in plan)
    assert all(later[0] == earlier[1] for earlier, later in zip(plan, plan[1:]))
    assert sum(b == a + 1 for a, b in plan) == count + (resample - 1) * jump * ((count - 1) // jump)


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_resample_one_is_the_plain_sampler(sampler):
    schedule = NoiseSchedule(100)
    plain = reverse_sample(exact_eps(schedule), schedule, (5, 3), sampler=sampler, steps=20,
                           generator=torch.Generator().manual_seed(2))
    once = reverse_sample(exact_eps(schedule), schedule, (5, 3), sampler=sampler, steps=20, resample=1, jump=5,
                          generator=torch.Generator().manual_seed(2))
    assert torch.equal(plain, once)


@pytest.mark.parametrize("jump", [1, 5])
def test_resampling_with_an_exact_score_keeps_the_distribution(jump):
    """1000 steps: each revisit adds the per-step discretization error (with 200, jump 1: std −5 %)."""
    schedule = NoiseSchedule(1000)
    x = reverse_sample(exact_eps(schedule), schedule, (4000, 2), sampler="ddpm", resample=3, jump=jump,
                       generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert float(x.mean()) == pytest.approx(MU, abs=0.02)
    assert float(x.std()) == pytest.approx(S, rel=0.05)

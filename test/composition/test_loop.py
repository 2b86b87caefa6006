"""The sampling loop and its schedulers against distributions whose exact score is known.

For data x_0 ~ N(μ, s² I) the noised marginal is N(√ᾱ μ, (ᾱ s² + 1 − ᾱ) I), so the exact
ε-prediction is ε*(x, t) = σ_t (x − √ᾱ μ) / (ᾱ s² + 1 − ᾱ), and every sampler must recover
N(μ, s² I).
"""

import pytest
import torch

from difftraj_ros.composition.loop import Known, reverse_process
from difftraj_ros.diffusion.samplers import build_scheduler, default_steps
from difftraj_ros.diffusion.schedule import NoiseSchedule

MU, S = 1.5, 0.3


def exact_eps(schedule):
    def eps(x, t):
        abar = float(schedule.alpha_bar[t])
        return (1 - abar) ** 0.5 * (x - abar ** 0.5 * MU) / (abar * S * S + 1 - abar)
    return eps


def run(schedule, shape, sampler="ddim", steps=None, seed=0, **options):
    steps = default_steps(sampler, schedule) if steps is None else steps
    return reverse_process(exact_eps(schedule), build_scheduler(sampler, schedule), shape, steps,
                           torch.Generator().manual_seed(seed), **options)


@pytest.mark.parametrize("sampler, steps", [("ddpm", None), ("ddim", 198), ("dpmpp2m", 50)])
def test_sampler_recovers_gaussian(sampler, steps):
    schedule = NoiseSchedule(200)
    x = run(schedule, (4000, 2), sampler, steps, dtype=torch.float64)
    assert float(x.mean()) == pytest.approx(MU, abs=0.02)
    assert float(x.std()) == pytest.approx(S, rel=0.05)


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_fewer_steps_shrink_the_spread_less_as_steps_grow(sampler):
    """Respaced sampling with an exact score under-disperses; the error must fall as steps are added."""
    schedule = NoiseSchedule(200)
    errors = [abs(float(run(schedule, (4000, 2), sampler, steps, seed=1, dtype=torch.float64).std()) - S)
              for steps in (4, 10, 198)]
    assert errors[0] > errors[1] > errors[2]


def test_second_order_beats_ddim_at_few_steps():
    schedule = NoiseSchedule(1000)
    error = {sampler: abs(float(run(schedule, (4000, 2), sampler, 5, seed=1, dtype=torch.float64).std()) - S)
             for sampler in ("ddim", "dpmpp2m")}
    assert error["dpmpp2m"] < 0.5 * error["ddim"]


def test_ddim_is_deterministic_given_the_initial_noise():
    schedule = NoiseSchedule(100)
    a, b, c = (run(schedule, (5, 3), steps=10, seed=seed) for seed in (3, 3, 4))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_callback_sees_every_step_then_the_result():
    schedule = NoiseSchedule(100)
    seen = []
    out = run(schedule, (2, 2), steps=5, callback=lambda t, x: seen.append((t, x)))
    assert [t for t, _ in seen] == schedule.timesteps(5) + [-1]
    assert torch.equal(seen[-1][1], out)


@pytest.mark.parametrize("forward_only", [False, True])
def test_should_stop_ends_sampling_before_the_next_evaluation(forward_only):
    schedule = NoiseSchedule(100)
    calls = []

    def eps(x, t):
        calls.append(t)
        return exact_eps(schedule)(x, t)

    asked = iter(range(100))
    out = reverse_process(eps, build_scheduler("ddim", schedule), (2, 2), 10, torch.Generator().manual_seed(0),
                          should_stop=lambda: next(asked) >= 3, forward_only=forward_only)
    assert out is None and len(calls) == 3


def test_forward_only_runs_without_autograd_state():
    schedule = NoiseSchedule(100)
    modes = []

    def eps(x, t):
        modes.append((torch.is_inference_mode_enabled(), torch.is_grad_enabled()))
        return exact_eps(schedule)(x, t)

    reverse_process(eps, build_scheduler("ddim", schedule), (2, 2), 4, torch.Generator(), forward_only=True)
    assert modes == [(True, False)] * 4


def test_known_entries_hold_at_every_step_and_at_the_end():
    schedule = NoiseSchedule(100)
    mask = torch.zeros(3, 2, dtype=torch.bool)
    mask[0, 1] = True
    values = torch.full((3, 2), 7.0)
    seen = []
    out = run(schedule, (4, 3, 2), steps=6, known=Known(mask, values), callback=lambda t, x: seen.append(x))
    assert all(bool((x[:, 0, 1] == 7.0).all()) for x in seen) and bool((out[:, 0, 1] == 7.0).all())

"""MCMC correctors on Gaussian targets ``E(x) = ½‖x − μ‖² / v`` whose moments are known.

The correctors take step sizes ``s_t = step_scale · σ_t²``; ``scale_for`` inverts that so each test
states the step ``s`` it means. Far starts are 10 standard deviations away.
"""

import pytest
import torch

from difftraj_ros.composition.mcmc import (
    CORRECTORS,
    HMC,
    MALA,
    Langevin,
    build_corrector,
    energy_and_grad,
    kinetic_energy,
    leapfrog,
    mala_log_acceptance,
)
from difftraj_ros.diffusion.schedule import NoiseSchedule

SCHEDULE = NoiseSchedule(100)
T_NOISY = 80
MU, STD = 1.5, 0.5
CHAINS, DIMS = 2000, 3


def gaussian_energy(mu=MU, std=STD):
    def energy(x, t):
        return 0.5 * ((x - mu) ** 2).reshape(x.shape[0], -1).sum(dim=1) / std ** 2
    return energy


def scale_for(step_size, t=T_NOISY):
    return step_size / float(SCHEDULE.sigmas[t]) ** 2


def generator(seed=0):
    return torch.Generator().manual_seed(seed)


def far_start(chains=CHAINS, dims=DIMS):
    return torch.full((chains, dims), MU + 10 * STD, dtype=torch.float64)


def run(corrector_class, step_size, moves, chains=CHAINS, dims=DIMS, **options):
    corrector = corrector_class(gaussian_energy(), SCHEDULE, steps=moves, step_scale=scale_for(step_size),
                                generator=generator(), **options)
    return corrector(far_start(chains, dims), T_NOISY), corrector


@pytest.mark.parametrize("corrector_class, step_size, moves, options", [
    (Langevin, 0.02 * STD ** 2, 600, {}),
    (MALA, 0.5 * STD ** 2, 300, {}),
    (HMC, 0.2 * STD ** 2, 150, {"leapfrog_steps": 3}),
], ids=["ula", "mala", "hmc"])
def test_corrector_reaches_gaussian_target(corrector_class, step_size, moves, options):
    x, _ = run(corrector_class, step_size, moves, **options)
    assert float(x.mean()) == pytest.approx(MU, abs=0.03)
    assert float(x.std()) == pytest.approx(STD, rel=0.05)


def test_mala_is_unbiased_where_ula_inflates_the_variance():
    # ULA on N(μ, v) with step s has stationary variance v / (1 − s / 2v): doubled for s = v.
    step_size = STD ** 2
    ula, _ = run(Langevin, step_size, 200)
    mala, corrector = run(MALA, step_size, 400)
    assert float(ula.std()) == pytest.approx(STD * 2 ** 0.5, rel=0.05)
    assert float(mala.std()) == pytest.approx(STD, rel=0.05)
    assert float(mala.mean()) == pytest.approx(MU, abs=0.04)
    assert 0.3 < corrector.mean_accept_rate < 0.95


def test_mala_accepts_per_sample():
    # The second half of the batch sits in a well 10⁶ times sharper: every proposal overshoots
    # it by far and is rejected, while the first half moves.
    half = 500
    precision = torch.cat([torch.ones(half), torch.full((half,), 1e6)]).double()

    def energy(x, t):
        return 0.5 * precision * x[:, 0] ** 2

    corrector = MALA(energy, SCHEDULE, steps=20, step_scale=scale_for(0.5), generator=generator())
    start = torch.full((2 * half, 1), 1e-3, dtype=torch.float64)
    x = corrector(start, T_NOISY)
    assert torch.equal(x[half:], start[half:])
    assert torch.all(corrector.last_accept_rate[half:] == 0)
    assert float(corrector.last_accept_rate[:half].mean()) > 0.5
    assert len(torch.unique(corrector.last_accept_rate[:half])) > 3


def test_mala_log_acceptance_matches_hand_computation():
    # E = x²/2, ∇E = x; x = 1 → x' = 0.5 with s = 0.1 (proposal variance 2s = 0.2):
    #   log q(x'|x) = −(0.5 − 1 + 0.1·1)² / 0.4 = −0.4,  log q(x|x') = −(1 − 0.5 + 0.1·0.5)² / 0.4 = −0.75625
    #   log α = (0.5 − 0.125) − 0.75625 + 0.4 = 0.01875
    x, proposal = torch.tensor([[1.0]], dtype=torch.float64), torch.tensor([[0.5]], dtype=torch.float64)
    energy, grad = energy_and_grad(lambda y, t: 0.5 * y[:, 0] ** 2, x, 0)
    proposal_energy, proposal_grad = energy_and_grad(lambda y, t: 0.5 * y[:, 0] ** 2, proposal, 0)
    log_ratio = mala_log_acceptance(x, energy, grad, proposal, proposal_energy, proposal_grad, 0.1)
    assert float(log_ratio) == pytest.approx(0.01875, abs=1e-12)


def test_hmc_with_one_leapfrog_step_is_mala():
    step_scale = scale_for(0.5 * STD ** 2)
    mala = MALA(gaussian_energy(), SCHEDULE, steps=5, step_scale=step_scale, generator=generator(3))
    hmc = HMC(gaussian_energy(), SCHEDULE, steps=5, step_scale=step_scale, generator=generator(3), leapfrog_steps=1)
    start = torch.randn((200, DIMS), generator=generator(4), dtype=torch.float64)
    torch.testing.assert_close(hmc(start, T_NOISY), mala(start, T_NOISY))
    assert torch.equal(hmc.last_accept_rate, mala.last_accept_rate)


def test_adjusted_hmc_is_exact_where_unadjusted_is_biased():
    # h = 1.8·std is close to the leapfrog stability limit 2·std, so the energy error is large.
    step_size = 0.5 * (1.8 * STD) ** 2
    adjusted, corrector = run(HMC, step_size, 300, dims=1, leapfrog_steps=2)
    unadjusted, _ = run(HMC, step_size, 300, dims=1, leapfrog_steps=2, adjusted=False)
    assert float(adjusted.std()) == pytest.approx(STD, rel=0.05)
    assert float(adjusted.mean()) == pytest.approx(MU, abs=0.04)
    assert float(unadjusted.std()) > 1.3 * STD
    assert corrector.mean_accept_rate < 0.95


def test_leapfrog_energy_error_shrinks_with_step_size():
    energy_fn = gaussian_energy()
    x = MU + STD * torch.randn((CHAINS, DIMS), generator=generator(1), dtype=torch.float64)
    momentum = torch.randn((CHAINS, DIMS), generator=generator(2), dtype=torch.float64)
    energy, grad = energy_and_grad(energy_fn, x, 0)

    def mean_energy_error(h):
        # Fixed trajectory length 1.2·std, so halving h doubles the steps.
        _, end_momentum, end_energy, _ = leapfrog(energy_fn, x, momentum, grad, 0, h, round(1.2 * STD / h))
        return float((end_energy + kinetic_energy(end_momentum) - energy - kinetic_energy(momentum)).abs().mean())

    errors = [mean_energy_error(h) for h in (0.2 * STD, 0.1 * STD, 0.05 * STD)]
    assert errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3


@pytest.mark.parametrize("kind", ["ula", "mala", "hmc"])
def test_corrector_is_reproducible_and_keeps_dtype(kind):
    def corrected(seed):
        corrector = build_corrector(kind, gaussian_energy(), SCHEDULE, generator(seed), steps=3)
        return corrector(torch.zeros((50, 4, 2)), T_NOISY)

    first = corrected(0)
    assert first.dtype == torch.float32 and first.shape == (50, 4, 2)
    assert torch.equal(first, corrected(0))
    assert not torch.equal(first, corrected(1))


def test_corrector_leaves_clean_steps_untouched():
    corrector = build_corrector("mala", gaussian_energy(), SCHEDULE, generator(), t_min_fraction=0.3)
    x = torch.zeros((10, 2))
    assert corrector(x, 29) is x
    assert corrector.last_accept_rate is None
    assert corrector(x, 30) is not x
    assert corrector.last_accept_rate.shape == (10,)


def test_accept_rate_accumulates_over_calls():
    corrector = MALA(gaussian_energy(), SCHEDULE, steps=2, step_scale=scale_for(STD ** 2), generator=generator())
    x = far_start(100, 1) - 10 * STD
    assert corrector.mean_accept_rate != corrector.mean_accept_rate  # NaN before any move
    rates = []
    for _ in range(3):
        x = corrector(x, T_NOISY)
        rates.append(corrector.last_accept_rate.mean())
    assert corrector.mean_accept_rate == pytest.approx(float(torch.stack(rates).mean()))


def test_build_corrector_kinds_and_errors():
    energy_fn = gaussian_energy()
    assert build_corrector("none", energy_fn, SCHEDULE) is None
    assert isinstance(build_corrector("hmc", energy_fn, SCHEDULE, leapfrog_steps=4), HMC)
    with pytest.raises(ValueError, match="unknown corrector.*" + ".*".join(CORRECTORS)):
        build_corrector("gibbs", energy_fn, SCHEDULE)
    for options, name in [({"step_scale": 0.0}, "step_scale"), ({"step_scale": -1.0}, "step_scale"),
                          ({"steps": 0}, "steps"), ({"t_min_fraction": 1.5}, "t_min_fraction"),
                          ({"leapfrog_steps": 0}, "leapfrog_steps")]:
        with pytest.raises(ValueError, match=name):
            build_corrector("hmc", energy_fn, SCHEDULE, **options)


def test_energy_with_wrong_shape_is_rejected():
    corrector = Langevin(lambda x, t: x.sum(), SCHEDULE, t_min_fraction=0.0)
    with pytest.raises(ValueError, match="energy_fn must return shape"):
        corrector(torch.zeros((4, 2)), 0)

"""Score-form composition: the composed ε is the linear combination of the terms' ε, the analytic
terms' closed-form gradients are their autograd gradients, and an ε-model composes by negation."""

import numpy as np
import pytest
import torch

from difftraj_ros.composition import energies
from difftraj_ros.composition.composed import ComposedSampler, CompositionConfig
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.composition.terms import Mixture, ModelEnergy, TrajectoryEnergy
from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline

K = 20


@pytest.fixture(scope="module")
def pipeline(tiny_model_file):
    return TrajectoryPipeline.from_file(tiny_model_file, device="cpu")


@pytest.fixture(scope="module")
def eps_pipeline(pipeline):
    """The tiny model's backbone read as an ε-network (random-ish but fixed weights)."""
    info = dict(pipeline.info, model=dict(pipeline.info["model"], parameterization="eps"))
    model = build_model(**info["model"])
    model.load_state_dict(pipeline.model.state_dict())
    return TrajectoryPipeline(model.eval(), pipeline.scaler, pipeline.schedule, info, device="cpu")


@pytest.fixture(scope="module")
def risk_map():
    rng = np.random.default_rng(0)
    return RiskMap(rng.uniform(0.0, 1.0, (16, 16)), (-4.0, -4.0), 0.5)


def autograd(fn, z):
    z = z.detach().clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(fn(z).sum(), z)
    return grad


def trajectories(count=6):
    z = torch.randn(count, K, 17, dtype=torch.float64)
    z[:, :, 2] = torch.linspace(3.0, 0.0, K) + 0.3 * z[:, :, 2]   # some nodes inside, some outside the cone
    return z


def test_closed_form_glideslope_gradient_is_the_autograd_gradient():
    z = trajectories()
    for deg in (0.0, 30.0, 60.0):
        torch.testing.assert_close(energies.glideslope_energy_grad(z, deg, 0.7),
                                   autograd(lambda z: energies.glideslope_energy(z, deg, 0.7), z))


def test_closed_form_risk_gradient_is_the_autograd_gradient(risk_map):
    z = trajectories()
    z[:, :, :2] = torch.rand(6, K, 2, dtype=torch.float64) * 9.0 - 4.5   # some off the map
    nodes, weights = (-5, -3, -1, 4), (1.0, 2.0, 0.5, 1.5)
    got = energies.risk_energy_grad(z, risk_map, nodes, weights, 0.6, 2.0)
    torch.testing.assert_close(got, autograd(lambda z: energies.risk_energy(z, risk_map, nodes, weights, 0.6, 2.0), z))
    assert got.abs().sum() > 0
    xy = z[:, :, :2]
    value, grad = energies.risk_lookup_grad(risk_map, xy)
    torch.testing.assert_close(value, energies.risk_lookup(risk_map, xy))
    torch.testing.assert_close(grad, autograd(lambda p: energies.risk_lookup(risk_map, p), xy))


def test_analytic_term_score_is_sigma_times_its_energy_gradient(pipeline):
    x, t = torch.randn(3, K, 17), 30
    closed = TrajectoryEnergy(lambda z: energies.glideslope_energy(z, 30.0, 1.0), pipeline, weight=2.0,
                              time_scaling="sine", grad=lambda z: energies.glideslope_energy_grad(z, 30.0, 1.0))
    by_autograd = TrajectoryEnergy(closed.fn, pipeline, weight=2.0, time_scaling="sine")
    expected = float(pipeline.schedule.sigmas[t]) * autograd(lambda x: closed(x, t), x)
    torch.testing.assert_close(closed.eps(x, t), expected, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(by_autograd.eps(x, t), expected, rtol=1e-4, atol=1e-6)
    with torch.inference_mode():   # autograd on the analytic term alone works inside the forward-only loop
        torch.testing.assert_close(by_autograd.eps(x, t), expected, rtol=1e-4, atol=1e-6)


def test_composed_score_equals_the_gradient_of_the_composed_energy(pipeline, risk_map):
    """Energy model: score form (1 + α_glideslope) ε − Σ α σ∇E_j is σ∇ of the energy form, term by term (the
    risk term does not sharpen the model: the paper's p_traj / p_risk^α)."""
    config = CompositionConfig.from_mapping({"glideslope": {"alpha": 0.4, "penalty": 5.0}, "risk": {"alpha": 0.2}})
    term = ComposedSampler(pipeline, config, glideslope_deg=30.0, risk_map=risk_map).composed()
    x, t = torch.randn(4, K, 17), 25
    sigma = float(pipeline.schedule.sigmas[t])
    energy_form = sigma * autograd(lambda x: term(x, t), x)
    torch.testing.assert_close(term.eps(x, t), energy_form, rtol=1e-4, atol=1e-4)
    glideslope, risk = term.negated
    linear = 1.4 * pipeline.eps(x, t) - 0.4 * glideslope.eps(x, t) - 0.2 * risk.eps(x, t)
    torch.testing.assert_close(term.eps(x, t), linear)


def test_mixture_scores(pipeline):
    x, t = torch.randn(3, K, 17), 10
    a = ModelEnergy(pipeline)
    b = TrajectoryEnergy(lambda z: energies.glideslope_energy(z, 20.0, 3.0), pipeline)
    sigma = float(pipeline.schedule.sigmas[t])
    mixture = Mixture(a, b, weights=[0.3, 0.7])
    torch.testing.assert_close(mixture.eps(x, t), sigma * autograd(lambda x: mixture(x, t), x), rtol=1e-4, atol=1e-4)


def test_an_eps_model_composes_by_negation_with_forward_passes_only(eps_pipeline, risk_map):
    config = CompositionConfig.from_mapping({"glideslope": {"penalty": 5.0}})
    sampler = ComposedSampler(eps_pipeline, config, glideslope_deg=30.0, risk_map=risk_map)
    term = sampler.composed()
    x, t = torch.randn(2, K, 17), 40
    glideslope, risk = term.negated
    with torch.inference_mode():
        composed = term.eps(x, t)
        plain = eps_pipeline.eps(x, t)
    torch.testing.assert_close(composed, 1.3 * plain - 0.3 * glideslope.eps(x, t) - 0.3 * risk.eps(x, t))
    with pytest.raises(TypeError, match="no energy"):
        term(x, t)
    state = np.array([1.5, -1.0, 3.0, -0.3, -0.4, -0.8, 1, 0, 0, 0, 0.1, -0.1, 0, 4.0])
    inpainting = Inpainting.initial_state(state, K)
    modes = []
    samples = ComposedSampler(eps_pipeline, config, glideslope_deg=30.0, risk_map=risk_map,
                              inpainting=inpainting).sample(5, steps=4, seed=0,
                                                            callback=lambda t, x: modes.append(x.is_inference()))
    assert samples.shape == (5, K, 17) and np.all(np.isfinite(samples))
    assert inpainting.max_error(samples) == 0.0
    assert all(modes)


def test_mcmc_needs_an_energy_model(eps_pipeline):
    with pytest.raises(ConfigError, match="energies"):
        ComposedSampler(eps_pipeline, mcmc="mala")


def test_should_stop_ends_sampling_and_returns_none(pipeline):
    asked = []

    def should_stop():
        asked.append(1)
        return len(asked) > 2

    steps_seen = []
    result = ComposedSampler(pipeline, glideslope_deg=30.0).sample(
        8, steps=6, seed=0, callback=lambda t, x: steps_seen.append(t), should_stop=should_stop)
    assert result is None and len(steps_seen) == 2
    assert ComposedSampler(pipeline).sample(2, steps=3, should_stop=lambda: False).shape == (2, K, 17)

import json

import numpy as np
import pytest
import torch

from difftraj_ros.composition import energies
from difftraj_ros.composition.composed import ComposedSampler, CompositionConfig
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.composition.terms import Mixture, ModelEnergy, Negation, TrajectoryEnergy
from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline


@pytest.fixture(scope="module")
def pipeline(tiny_model_file):
    return TrajectoryPipeline.from_file(tiny_model_file, device="cpu")


K = L.HORIZON


def quadratic(center):
    """A term E(x, t) = ½‖x − center‖² (no time dependence)."""
    return lambda x, t: 0.5 * ((x - center) ** 2).sum(dim=(1, 2))


def energy_eps(energy, schedule, x, t):
    """``σ_t ∇ₓ E(x, t)`` by autograd through everything (the energy form of a composed ε)."""
    x = x.detach().requires_grad_(True)
    (grad,) = torch.autograd.grad(energy(x, t).sum(), x)
    return float(schedule.sigmas[int(t)]) * grad


def test_model_energy_alone_is_the_plain_eps(pipeline):
    x = torch.randn(3, 20, 17)
    eps = energy_eps(ModelEnergy(pipeline), pipeline.schedule, x, 17)
    torch.testing.assert_close(eps, pipeline.eps(x, 17), rtol=1e-4, atol=1e-5)  # σ·∇(Ê/σ), float32
    torch.testing.assert_close(ModelEnergy(pipeline).eps(x, 17), pipeline.eps(x, 17))


def test_negation_with_weight_zero_reproduces_the_plain_sampler(pipeline):
    plain = ComposedSampler(pipeline).sample(6, steps=8, seed=5)
    config = CompositionConfig.from_mapping({"glideslope": {"alpha": 0.0}})
    composed = ComposedSampler(pipeline, config, glideslope_deg=30.0).sample(6, steps=8, seed=5)
    np.testing.assert_allclose(composed, plain, rtol=1e-4, atol=1e-5)


def test_negated_constraint_adds_its_scaled_gradient(pipeline):
    """ε_composed − ε_plain = −α σ_t ∇ₓ(E_c / σ_t²) with E_c the glideslope energy."""
    x, t, alpha = torch.randn(2, 20, 17), 40, 0.3
    constraint = TrajectoryEnergy(lambda z: energies.glideslope_energy(z, 30.0, 10.0), pipeline)
    composed = energy_eps(Negation(ModelEnergy(pipeline), constraint, alpha), pipeline.schedule, x, t)
    plain = pipeline.eps(x, t)
    xg = x.clone().requires_grad_(True)
    (grad_c,) = torch.autograd.grad(constraint(xg, t).sum(), xg)
    sigma = float(pipeline.schedule.sigmas[t])
    torch.testing.assert_close(composed, (1 + alpha) * plain - alpha * sigma * grad_c, rtol=1e-4, atol=1e-4)


def test_composed_glideslope_and_risk_each_keep_their_own_settings(pipeline):
    """Regression: both terms' energies were built with the last term's penalty."""
    from difftraj_ros.core.risk_map import RiskMap
    risk_map = RiskMap(np.linspace(0.0, 1.0, 64).reshape(8, 8), (-4.0, -4.0), 1.0)
    config = CompositionConfig.from_mapping({"glideslope": {"penalty": 0.03}, "risk": {"penalty": 2.0}})
    sampler = ComposedSampler(pipeline, config, glideslope_deg=30.0, risk_map=risk_map)
    glideslope, risk = sampler.composed().negated
    z = torch.randn(3, 20, 17, dtype=torch.float64)
    torch.testing.assert_close(glideslope.fn(z), energies.glideslope_energy(z, 30.0, 0.03))
    risk_term = config.risk
    torch.testing.assert_close(risk.fn(z), energies.risk_energy(z, risk_map, risk_term.nodes, risk_term.weights,
                                                                risk_term.threshold, 2.0))


def test_mixture_and_negation_combine_energies():
    x = torch.randn(4, 3, 2)
    a, b = quadratic(torch.zeros(3, 2)), quadratic(torch.ones(3, 2))
    torch.testing.assert_close(Negation(a, b, 0.3)(x, 0), 1.3 * a(x, 0) - 0.3 * b(x, 0))
    mixture = Mixture(a, b, weights=[0.25, 0.75])(x, 0)
    expected = -torch.log(0.25 * torch.exp(-a(x, 0)) + 0.75 * torch.exp(-b(x, 0)))
    torch.testing.assert_close(mixture, expected)
    # A mixture of one distribution with itself is that distribution (up to a constant).
    torch.testing.assert_close(Mixture(a, a)(x, 0), a(x, 0) - np.log(2.0))


def test_negative_weights_are_rejected():
    a = quadratic(torch.zeros(1))
    with pytest.raises(ValueError, match="mixture"):
        Mixture(a, a, weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="negation"):
        Negation(a, a, alpha=-0.3)
    with pytest.raises(ConfigError, match="glideslope.alpha"):
        CompositionConfig.from_mapping({"glideslope": {"alpha": -1}})
    with pytest.raises(ConfigError, match="mcmc.kind"):
        CompositionConfig.from_mapping({"mcmc": {"kind": "gibbs"}})


def test_composition_yaml_matches_the_defaults():
    assert CompositionConfig.from_yaml("config/composition.yaml") == CompositionConfig()


def test_inpainted_entries_are_exact_at_every_step(pipeline):
    x0 = np.array([1.5, -1.0, 3.0, -0.3, -0.4, -0.8, 1, 0, 0, 0, 0.1, -0.1, 0, 4.0])
    constraints = Inpainting.initial_state(x0, K).merged(
        Inpainting.from_entries([{"node": 10, "channel": "r_x", "value": 0.5},
                                 {"node": -1, "channel": 2, "value": 0}], K))
    center, scale = pipeline.scaler.entries(list(constraints.nodes), list(constraints.channels))
    scaled = (np.asarray(constraints.values) - center) / scale
    seen = []

    def check(t, x):
        seen.append(np.abs(x[:, list(constraints.nodes), list(constraints.channels)].numpy() - scaled).max())

    for sampler in ("ddim", "ddpm", "dpmpp2m"):
        samples = ComposedSampler(pipeline, inpainting=constraints).sample(5, sampler=sampler, steps=6, seed=1,
                                                                          callback=check)
        assert constraints.max_error(samples) == 0.0
        assert samples[:, 0, L.R].tolist() == [[1.5, -1.0, 3.0]] * 5
    assert max(seen) < 1e-6  # every visited step (float32 scaled values)


def test_inpainting_input_errors(tmp_path):
    with pytest.raises(ConfigError, match="node"):
        Inpainting.from_entries([{"node": 20, "channel": 0, "value": 1.0}], K)
    with pytest.raises(ConfigError, match="unknown channel"):
        Inpainting.from_entries([{"node": 0, "channel": "r_w", "value": 1.0}], K)
    with pytest.raises(ConfigError, match="out of range"):
        Inpainting.from_entries([{"node": 0, "channel": 17, "value": 1.0}], K)
    with pytest.raises(ConfigError, match="finite"):
        Inpainting.from_entries([{"node": 0, "channel": 0, "value": float("nan")}], K)
    with pytest.raises(ConfigError, match="twice"):
        Inpainting.from_entries([{"node": 19, "channel": 0, "value": 1.0}, {"node": -1, "channel": 0, "value": 2.0}], K)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"node": 0}))
    with pytest.raises(ConfigError, match="non-empty list"):
        Inpainting.from_json(path, K)


def test_a_mixture_of_two_landing_sites_lands_at_each_and_one_component_is_the_conditional(bundled_pipeline):
    """The paper's mixture (``sample(mixture=...)``, ``difftraj sample --problem A --problem B``)."""
    import dataclasses

    from difftraj_ros.diffusion.conditioning import condition_vector
    from difftraj_ros.vehicle.problem import Problem

    base = Problem.from_json("config/default_problem.json")
    a, b = (condition_vector(dataclasses.replace(base, landing_site=site)) for site in ((2.0, 2.0), (-2.0, -2.0)))
    composed = ComposedSampler(bundled_pipeline)
    assert np.array_equal(composed.sample(2, steps=10, seed=0, mixture=[a]),
                          composed.sample(2, steps=10, seed=0, condition=a))
    landing = composed.sample(8, steps=10, seed=0, mixture=[a, b])[:, -1, L.R_XY]
    to_a, to_b = (np.linalg.norm(landing - site, axis=1) for site in ((2.0, 2.0), (-2.0, -2.0)))
    assert np.all(np.minimum(to_a, to_b) < 1.0) and (to_a < 1.0).any() and (to_b < 1.0).any()


def test_a_mixture_needs_a_conditioned_energy_model(pipeline):
    with pytest.raises(ConfigError, match="conditioned energy model"):
        ComposedSampler(pipeline).sample(2, steps=3, mixture=np.zeros((2, 20)))


def test_the_signal_scaling_grows_a_negation_with_the_signal_and_an_unsharpened_one_keeps_the_base(pipeline):
    """``signal``: α_j(t) = α_j √ᾱ_t, so at the sampling start the negation all but vanishes; ``sharpen=False``:
    ε = ε_base − α ε_term (the paper's p_traj / p_risk^α), the base's weight 1 whatever α."""
    base = ModelEnergy(pipeline)
    def bowl(z):
        return 0.5 * ((z - 0.5) ** 2).sum(dim=(1, 2))

    term = TrajectoryEnergy(bowl, pipeline, time_scaling="signal")
    x = torch.randn(2, 20, 17)
    for t in (0, pipeline.schedule.sampling_start):
        alpha = 0.3 * float(pipeline.schedule.alpha_bar[t]) ** 0.5
        sharpened = Negation(base, term, 0.3).eps(x, t)
        torch.testing.assert_close(sharpened, (1 + alpha) * base.eps(x, t) - alpha * term.eps(x, t))
        plain = Negation(base, term, 0.3, sharpen=False).eps(x, t)
        torch.testing.assert_close(plain, base.eps(x, t) - alpha * term.eps(x, t))
    assert TrajectoryEnergy(bowl, pipeline).alpha_scale(5) == 1.0
    with pytest.raises(ValueError, match="sharpen"):
        Negation(base, [term, term], [0.3, 0.3], sharpen=[True])

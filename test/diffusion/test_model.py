import pytest
import torch

from difftraj_ros.diffusion.model import build_model, log_density_energy
from difftraj_ros.diffusion.schedule import NoiseSchedule


@pytest.fixture(params=["unet1d", "unet2d"])
def energy_model(request):
    torch.manual_seed(0)
    widths = (8, 16) if request.param == "unet1d" else (8, 8, 8, 8)
    return build_model(request.param, "energy", widths=widths, time_dim=16).double()


def test_network_keeps_the_trajectory_shape(energy_model):
    x, t = torch.randn(3, 20, 17, dtype=torch.float64), torch.tensor([0, 5, 999])
    assert energy_model.network(x, t).shape == (3, 20, 17)
    assert energy_model.energy(x, t).shape == (3,)
    assert energy_model.point_energy(x, t).shape == (3, 20, 17)


def test_eps_is_the_energy_gradient(energy_model):
    """ε_θ = ∇ₓ Ê_θ, checked against central finite differences of the energy."""
    x, t = torch.randn(2, 20, 17, dtype=torch.float64), torch.tensor([3, 400])
    eps = energy_model.eps(x, t)
    h = 1e-6
    for b, k, c in [(0, 0, 0), (0, 7, 13), (1, 19, 16), (1, 10, 6)]:
        dx = torch.zeros_like(x)
        dx[b, k, c] = h
        with torch.no_grad():
            fd = (energy_model.energy(x + dx, t)[b] - energy_model.energy(x - dx, t)[b]) / (2 * h)
        assert float(eps[b, k, c]) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)


def test_eps_parameterization_is_the_network_output():
    torch.manual_seed(0)
    model = build_model("unet1d", "eps", widths=(8, 16), time_dim=16)
    x, t = torch.randn(2, 20, 17), torch.tensor([1, 2])
    assert torch.equal(model.eps(x, t), model.network(x, t))
    with pytest.raises(TypeError, match="no energy"):
        model.energy(x, t)


def test_log_density_energy_scales_with_sigma(energy_model):
    schedule = NoiseSchedule(1000)
    x = torch.randn(2, 20, 17, dtype=torch.float64)
    energy = energy_model.energy(x, torch.full((2,), 300))
    assert torch.allclose(log_density_energy(energy_model, x, 300, schedule), energy / schedule.sigmas[300])


def test_training_loss_backpropagates_through_the_gradient(energy_model):
    """Double backprop: the ε-matching loss of an energy model has parameter gradients."""
    energy_model.train()
    x0 = torch.randn(4, 20, 17, dtype=torch.float64)
    loss = energy_model.loss(x0, torch.tensor([1, 10, 100, 999]), torch.randn_like(x0), NoiseSchedule(1000))
    loss.backward()
    grads = [p.grad for p in energy_model.network.parameters()]
    assert all(g is not None for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0


def test_unknown_names_are_rejected():
    with pytest.raises(ValueError, match="architecture"):
        build_model("transformer")
    with pytest.raises(ValueError, match="parameterization"):
        build_model("unet1d", "score")
    with pytest.raises(ValueError, match="divisible"):
        build_model("unet1d", horizon=18, widths=(8, 16, 32, 64))


def test_the_mlp_network_is_conditioned_and_keeps_the_shape():
    model = build_model("mlp", "v", widths=(32, 32), time_dim=16, condition_dim=22)
    x, t = torch.randn(3, 20, 17), torch.tensor([0, 10, 100])
    cond = torch.randn(3, 22)
    out = model.network(x, t, cond)
    assert out.shape == (3, 20, 17)
    assert not torch.allclose(out, model.network(x, t, None))   # the condition reaches the output
    with pytest.raises(ValueError, match="one width"):
        build_model("mlp", widths=(32, 64))


def test_a_basis_model_denoises_into_the_spline_span_and_trains():
    """x̂_0 = (x − σ ε) / √ᾱ of a v model with a basis is a spline in the state channels at every step."""
    torch.manual_seed(0)
    model = build_model("mlp", "v", widths=(32, 32), time_dim=16, basis={"points": [6, 10, 12, 12, 6], "degree": 3})
    schedule = NoiseSchedule(1000)
    x, t = torch.randn(3, 20, 17), torch.tensor([0, 300, 900])
    abar = schedule.alpha_bar_at(t).float().view(-1, 1, 1)
    x0 = (x - (1 - abar).sqrt() * model.eps(x, t)) / abar.sqrt()
    torch.testing.assert_close(model.basis.project(x0), x0, atol=1e-4, rtol=1e-4)
    loss = model.loss(torch.randn(3, 20, 17), t, torch.randn(3, 20, 17), schedule)
    loss.backward()
    assert torch.isfinite(loss) and model.network.inner.weight.grad is not None


def test_a_basis_needs_the_v_parameterization():
    with pytest.raises(ValueError, match="'v' parameterization"):
        build_model("mlp", "eps", widths=(8,), time_dim=8, basis={"points": [6, 10, 12, 12, 6], "degree": 3})

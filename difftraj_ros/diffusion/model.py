"""Trajectory diffusion model: a U-Net backbone read as an energy or as an ε-prediction.

Energy parameterization (the paper's Eqs. EBM / EBM score, Du et al. 2023). With the backbone
output ``f = f_θ(x, t)`` of shape ``(B, K, C)`` (robust-scaled units)::

    e_θ(x, t)  = ½ (x − f)²              per node and channel, shape (B, K, C)
    Ê_θ(x, t)  = Σ_{k,c} e_θ             network energy, shape (B,)
    ε_θ(x, t)  = ∇_x Ê_θ(x, t)           the ε-prediction, trained with the ε-matching loss

Since the score of the noised data is ``∇ log p_t = −ε / σ_t``, the log-density energy of step
``t`` is ``E_t = Ê_θ / σ_t`` (``p_t ∝ exp(−E_t)``). The paper writes ``ε = ∇E / σ_t``, i.e. its
E is ``σ_t² E_t``; compositions must combine the ``E_t`` of their terms (``log_density_energy``).

The ε-parameterization reads the same backbone as ``ε_θ = f_θ(x, t)``: one forward pass and no
double backprop, but no energy, so it cannot be composed by negation.
"""

import torch
from torch import nn

from difftraj_ros.diffusion.networks import build_network

PARAMETERIZATIONS = ("energy", "eps")


class TrajectoryDiffusion(nn.Module):
    """``parameterization`` ``"energy"`` or ``"eps"``; ``network`` a ``networks`` backbone."""

    def __init__(self, network, parameterization="energy"):
        super().__init__()
        if parameterization not in PARAMETERIZATIONS:
            raise ValueError(f"unknown parameterization {parameterization!r}; expected one of {PARAMETERIZATIONS}")
        self.network = network
        self.parameterization = parameterization

    @property
    def has_energy(self):
        return self.parameterization == "energy"

    def point_energy(self, x, t):
        """``e_θ(x, t)``, shape ``(B, K, C)`` (energy model only)."""
        if not self.has_energy:
            raise TypeError("an ε-parameterized model has no energy")
        return 0.5 * (x - self.network(x, t)) ** 2

    def energy(self, x, t):
        """Network energy ``Ê_θ(x, t)``, shape ``(B,)``."""
        return self.point_energy(x, t).sum(dim=(1, 2))

    def eps(self, x, t, create_graph=False):
        """ε-prediction, shape of ``x``; ``create_graph`` keeps the graph for double backprop."""
        if not self.has_energy:
            return self.network(x, t)
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_(True)
            energy = self.energy(x, t)
            (grad,) = torch.autograd.grad(energy.sum(), x, create_graph=create_graph)
        return grad

    def loss(self, x0, t, noise, schedule):
        """ε-matching loss ``mean ‖ε − ε_θ(√ᾱ_t x_0 + σ_t ε, t)‖²`` for a batch."""
        x_t = schedule.add_noise(x0, noise, t)
        return ((self.eps(x_t, t, create_graph=self.training) - noise) ** 2).mean()


def log_density_energy(model, x, t, schedule):
    """``E_t = Ê_θ(x, t) / σ_t`` with ``p_t(x) ∝ exp(−E_t)``, shape ``(B,)``; ``t`` an int step."""
    steps = torch.full((x.shape[0],), int(t), dtype=torch.long, device=x.device)
    return model.energy(x, steps) / float(schedule.sigmas[int(t)])


def build_model(architecture="unet1d", parameterization="energy", horizon=20, channels=17, widths=None,
                time_dim=None):
    return TrajectoryDiffusion(build_network(architecture, horizon, channels, widths, time_dim), parameterization)

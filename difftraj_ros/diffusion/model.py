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
double backprop. It has no energy value, but it composes all the same wherever the composition is
linear in the energies: negation ``(1 + α) E − α E_c``, product ``Σ w_i E_i`` and classifier-free
guidance have the scores ``(1 + α) ε − α σ_t ∇E_c``, ``Σ w_i ε_i`` and ``(1 + w) ε(x | c) − w ε(x)``
(``composition/terms.py``). Only a mixture's weights, Metropolis-corrected MCMC and ranking by
energy need the energy model. An ε student is distilled from the energy model by ``distillation.py``.

The v-parameterization (Salimans & Ho 2022) reads it as ``v_θ = f_θ(x, t) ≈ √ᾱ_t ε − σ_t x_0``::

    ε_θ = σ_t x + √ᾱ_t v_θ,     x̂_0 = √ᾱ_t x − σ_t v_θ

so an error δ in the network output moves ``x̂_0`` by ``σ_t δ`` at every noise level, where an
ε-network's error moves it by ``(σ_t / √ᾱ_t) δ`` (×100 at ``sampling_start``): what a few-step
sampler's first steps need. It is a forward-only ε-model like ``"eps"`` (``has_energy`` False).

With a smooth ``basis`` (:class:`~difftraj_ros.diffusion.basis.SplineBasis`, the ``"v"`` parameterization)
the denoised estimate is projected onto it at every noise level, ``x̂_0 = Π (√ᾱ_t x − σ_t v_θ)``, and
``ε_θ = (x − √ᾱ_t x̂_0) / σ_t``: the state part of every ``x̂_0``, and so of a sample (a DDIM step's last
``x̂_0``), is a spline decoded by one fixed matrix, whatever the network's error. Training matches the
same projected estimate (the v-loss of ``v̂ = (√ᾱ_t x_t − x̂_0) / σ_t``).

A conditioned model (``condition_dim`` > 0, ``conditioning.py``) takes ``cond (B, condition_dim)``
in every call: ``f_θ(x, t, c)``, ``Ê_θ(x, t | c)``; ``cond=None`` is its unconditional model
(the condition dropped, as in training). Classifier-free guidance with weight ``w`` is, in the
energy view, the composition ``E = (1 + w) E(x | c) − w E(x)`` (``guided_energy``), whose gradient
is ``ε = (1 + w) ε(x | c) − w ε(x)``.
"""

import torch
from torch import nn

from difftraj_ros.diffusion.basis import SplineBasis
from difftraj_ros.diffusion.networks import build_network
from difftraj_ros.diffusion.schedule import NoiseSchedule

PARAMETERIZATIONS = ("energy", "eps", "v")


class TrajectoryDiffusion(nn.Module):
    """``parameterization`` ``"energy"``, ``"eps"`` or ``"v"``; ``network`` a ``networks`` backbone;
    ``diffusion_steps`` T of the schedule (``"v"`` reads ᾱ_t from it); ``basis`` a ``SplineBasis`` (``"v"``
    only) or None."""

    def __init__(self, network, parameterization="energy", diffusion_steps=1000, basis=None):
        super().__init__()
        if parameterization not in PARAMETERIZATIONS:
            raise ValueError(f"unknown parameterization {parameterization!r}; expected one of {PARAMETERIZATIONS}")
        if basis is not None and parameterization != "v":
            raise ValueError(f"a smooth basis needs the 'v' parameterization, not {parameterization!r}")
        self.network = network
        self.parameterization = parameterization
        self.basis = basis
        if parameterization == "v":   # not in the state dict: it follows from diffusion_steps
            self.register_buffer("alpha_bar", NoiseSchedule(diffusion_steps).alpha_bar.float(), persistent=False)

    @property
    def has_energy(self):
        return self.parameterization == "energy"

    @property
    def condition_dim(self):
        """Width of the condition input (0: an unconditioned model)."""
        return getattr(self.network, "condition_dim", 0)

    def point_energy(self, x, t, cond=None):
        """``e_θ(x, t | c)``, shape ``(B, K, C)`` (energy model only)."""
        if not self.has_energy:
            raise TypeError("an ε-parameterized model has no energy")
        return 0.5 * (x - self.network(x, t, cond)) ** 2

    def energy(self, x, t, cond=None):
        """Network energy ``Ê_θ(x, t | c)``, shape ``(B,)``."""
        return self.point_energy(x, t, cond).sum(dim=(1, 2))

    def _projected_x0(self, x, abar, v):
        """``x̂_0 = Π (√ᾱ x − σ v)`` of a ``"v"`` model with a basis (module docstring)."""
        return self.basis.project(abar.sqrt() * x - (1 - abar).sqrt() * v)

    def eps(self, x, t, cond=None, create_graph=False):
        """ε-prediction, shape of ``x``; ``create_graph`` keeps the graph for double backprop."""
        if self.parameterization == "v":
            abar = self.alpha_bar[t].to(x.dtype).view(-1, *(1,) * (x.dim() - 1))
            v = self.network(x, t, cond)
            if self.basis is not None:
                return (x - abar.sqrt() * self._projected_x0(x, abar, v)) / (1 - abar).sqrt()
            return (1 - abar).sqrt() * x + abar.sqrt() * v
        if not self.has_energy:
            return self.network(x, t, cond)
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_(True)
            energy = self.energy(x, t, cond)
            (grad,) = torch.autograd.grad(energy.sum(), x, create_graph=create_graph)
        return grad

    def loss(self, x0, t, noise, schedule, cond=None, known=None):
        """The training loss of a batch: ε-matching ``mean ‖ε − ε_θ(x_t, t | c)‖²`` with
        ``x_t = √ᾱ_t x_0 + σ_t ε``; for ``"v"`` the v-matching loss ``mean ‖v − v_θ‖²`` with
        ``v = √ᾱ_t ε − σ_t x_0`` (= the ε loss ``/ ᾱ_t``: the noisiest steps, a few-step sampler's first,
        weigh as much as the rest). ``known (B, K, C)`` bool (optional): entries shown clean in ``x_t``
        (as the inpainting sampler shows them) and left out of the loss."""
        x_t = schedule.add_noise(x0, noise, t)
        if known is not None:
            x_t = torch.where(known, x0, x_t)
        if self.parameterization == "v":
            abar = schedule.alpha_bar_at(t).to(x0.dtype).view(-1, *(1,) * (x0.dim() - 1))
            v = self.network(x_t, t, cond)
            if self.basis is not None:
                v = (abar.sqrt() * x_t - self._projected_x0(x_t, abar, v)) / (1 - abar).sqrt()
            error = v - (abar.sqrt() * noise - (1 - abar).sqrt() * x0)
        else:
            error = self.eps(x_t, t, cond, create_graph=self.training) - noise
        if known is None:
            return (error ** 2).mean()
        free = (~known).to(x0.dtype)
        return ((error * free) ** 2).sum() / free.sum().clamp(min=1.0)


def guided_energy(model, x, steps, cond, guidance=0.0):
    """``(1 + w) Ê_θ(x, t | c) − w Ê_θ(x, t)`` (classifier-free guidance as a composition), ``(B,)``.

    ``w = 0`` or ``cond=None`` is the plain (conditional or unconditional) energy.
    """
    energy = model.energy(x, steps, cond)
    if cond is None or guidance == 0.0:
        return energy
    return (1.0 + guidance) * energy - guidance * model.energy(x, steps)


def log_density_energy(model, x, t, schedule, cond=None, guidance=0.0):
    """``E_t = Ê_θ(x, t | c) / σ_t`` with ``p_t(x) ∝ exp(−E_t)``, shape ``(B,)``; ``t`` an int step;
    with ``guidance`` w the classifier-free-guided energy (``guided_energy``)."""
    steps = torch.full((x.shape[0],), int(t), dtype=torch.long, device=x.device)
    return guided_energy(model, x, steps, cond, guidance) / float(schedule.sigmas[int(t)])


def build_model(architecture="unet1d", parameterization="energy", horizon=20, channels=17, widths=None,
                time_dim=None, condition_dim=0, diffusion_steps=1000, basis=None):
    """A :class:`TrajectoryDiffusion`; ``basis`` ``{"points": P, "degree": d}`` or None (no smooth basis)."""
    smooth = SplineBasis(horizon, basis["points"], basis["degree"]) if basis else None
    return TrajectoryDiffusion(build_network(architecture, horizon, channels, widths, time_dim, condition_dim),
                               parameterization, diffusion_steps, smooth)

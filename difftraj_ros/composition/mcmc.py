"""MCMC correctors run between reverse-diffusion steps (Du et al. 2023, "Reduce, Reuse, Recycle").

A corrector is a callable ``corrector(x, t) -> x`` that the sampler calls after each reverse update,
with the batch ``x`` of shape ``(B, ...)`` at the new step ``t``. It runs ``steps`` MCMC moves that
leave ``p_t(x) ∝ exp(−E_t(x))`` invariant (exactly for MALA and adjusted HMC), where
``energy_fn(x, t) -> (B,)`` is the log-density energy of :func:`difftraj_ros.diffusion.model.log_density_energy`.
With ``g = ∇E_t(x)``, step size ``s`` and ``ξ, u`` drawn per sample::

    ULA    x' = x − s g + √(2s) ξ                                       (every move taken)
    MALA   x' as ULA, accepted when log u < E(x) − E(x') + log q(x | x') − log q(x' | x),
           log q(x' | x) = −‖x' − x + s ∇E(x)‖² / (4s)                   (proposal variance 2s)
    HMC    p ~ N(0, I), L leapfrog steps of size h = √(2s) on H(x, p) = E(x) + ½‖p‖²,
           accepted when log u < H(x, p) − H(x', p')                     (``adjusted=False``: always)

Each sample of the batch is accepted or rejected on its own. With one leapfrog step HMC is MALA:
``x' = x − (h²/2) g + h p`` and ``H(x, p) − H(x', p')`` equals the MALA log ratio.

Step size. ``p_t`` is the data distribution (scaled by √ᾱ_t) convolved with ``N(0, σ_t² I)``, so
``∇²E_t ⪯ I / σ_t²``: the gradient is ``1/σ_t²``-Lipschitz, and near data concentrated on a
low-dimensional set (trajectories obeying dynamics) the bound is reached in the normal directions.
The default rule is therefore ``s_t = step_scale · σ_t²``: it is the same fraction of the stability
limit (``s < 2σ_t²``) at every noise level, for any number of schedule steps or respacing. On a
Gaussian of variance ``σ_t²`` ULA's stationary variance is inflated by ``1 / (1 − step_scale/2)``.
Du et al. take steps ∝ β_t, which is the size of the reverse step itself read as a Langevin move
(``x_{t−1} ≈ x_t − β_t ∇E_t + √β_t z``, i.e. ``s = β_t/2``) and so depends on the resolution of the
schedule; ``σ_t²`` does not. The correctors run only for ``t ≥ t_min_fraction · T``, the noisier
part of the schedule, as in Du et al.: near the data the energy is sharpest and least accurate.

Randomness comes from ``generator`` (a CPU ``torch.Generator``, or the global CPU RNG when
``None``); draws are made on the CPU and moved to ``x.device``, so a seed fixes the result.
"""

import math

import torch

from difftraj_ros.composition.choices import CORRECTORS
from difftraj_ros.core.validation import as_int, as_scalar


def energy_and_grad(energy_fn, x, t):
    """``(E_t(x), ∇E_t(x))`` of shapes ``(B,)`` and ``x.shape``, detached from any graph."""
    with torch.enable_grad():
        x = x.detach().requires_grad_(True)
        energy = energy_fn(x, t)
        if energy.shape != (x.shape[0],):
            raise ValueError(f"energy_fn must return shape ({x.shape[0]},), got {tuple(energy.shape)}")
        (grad,) = torch.autograd.grad(energy.sum(), x)
    return energy.detach(), grad.detach()


def per_sample_sum(x):
    """Sum over all but the batch dimension: ``(B, ...) -> (B,)``."""
    return x.reshape(x.shape[0], -1).sum(dim=1)


def select(mask, new, old):
    """Per sample ``new`` where ``mask (B,)`` is true, else ``old``; ``new``, ``old`` are ``(B, ...)``."""
    return torch.where(mask.view((-1,) + (1,) * (new.dim() - 1)), new, old)


def mala_log_acceptance(x, energy, grad, proposal, proposal_energy, proposal_grad, step_size):
    """MALA log acceptance ratio, shape ``(B,)``, for the proposal ``x' = x − s ∇E(x) + √(2s) ξ``::

        log α = E(x) − E(x') + log q(x | x') − log q(x' | x),
        log q(b | a) = −‖b − a + s ∇E(a)‖² / (4s)
    """
    def log_proposal_density(to, start, start_grad):
        return -per_sample_sum((to - start + step_size * start_grad) ** 2) / (4.0 * step_size)

    return (energy - proposal_energy
            + log_proposal_density(x, proposal, proposal_grad)
            - log_proposal_density(proposal, x, grad))


def leapfrog(energy_fn, x, momentum, grad, t, step_size, steps):
    """``steps`` leapfrog steps of size ``h`` on ``H = E_t(x) + ½‖p‖²`` (unit mass)::

        p ← p − (h/2) ∇E(x);  (x ← x + h p;  p ← p − h ∇E(x)) × L, the last kick halved

    ``grad`` is ``∇E_t(x)``. Returns ``(x, p, E_t(x), ∇E_t(x))`` at the end point.
    """
    momentum = momentum - 0.5 * step_size * grad
    for i in range(steps):
        x = x + step_size * momentum
        energy, grad = energy_and_grad(energy_fn, x, t)
        kick = step_size if i + 1 < steps else 0.5 * step_size
        momentum = momentum - kick * grad
    return x, momentum, energy, grad


def kinetic_energy(momentum):
    """``½‖p‖²`` per sample, shape ``(B,)``."""
    return 0.5 * per_sample_sum(momentum ** 2)


class MCMCCorrector:
    """Shared driver of the correctors: activity threshold, step size, randomness, accept rates.

    ``last_accept_rate``: per-sample fraction of accepted moves in the last call, shape ``(B,)``
    (``None`` when that call was below the threshold and did nothing). ``mean_accept_rate``:
    accepted / proposed moves over all calls (NaN before any). Unadjusted kernels accept every move.
    """

    def __init__(self, energy_fn, schedule, steps=2, step_scale=0.1, t_min_fraction=0.1, generator=None):
        self.steps = as_int("steps", steps, 1)
        as_scalar("step_scale", step_scale, 0.0, low_open=True)
        as_scalar("t_min_fraction", t_min_fraction, 0.0, 1.0)
        self.energy_fn = energy_fn
        self.schedule = schedule
        self.step_scale = float(step_scale)
        self.t_min_fraction = float(t_min_fraction)
        self.generator = generator
        self.last_accept_rate = None
        self._accepted = 0.0
        self._proposed = 0

    def is_active(self, t):
        """True for the noisier steps ``t ≥ t_min_fraction · T`` where the corrector runs."""
        return t >= self.t_min_fraction * self.schedule.train_steps

    def step_size(self, t):
        """Langevin step ``s_t = step_scale · σ_t²`` at int step ``t``."""
        return self.step_scale * float(self.schedule.sigmas[int(t)]) ** 2

    @property
    def mean_accept_rate(self):
        return self._accepted / self._proposed if self._proposed else math.nan

    def __call__(self, x, t):
        """``steps`` moves on ``x (B, ...)`` targeting ``exp(−E_t)``; ``x`` itself when inactive."""
        if not self.is_active(t):
            self.last_accept_rate = None
            return x
        x, accepted = self._sweep(x.detach(), t, self.step_size(t))
        self.last_accept_rate = accepted.to(x.dtype) / self.steps
        self._accepted += float(accepted.sum())
        self._proposed += accepted.numel() * self.steps
        return x

    def _sweep(self, x, t, step_size):
        """Run ``self.steps`` moves; return ``(x, accepted moves per sample (B,))``."""
        raise NotImplementedError

    def _normal(self, like):
        return torch.randn(like.shape, generator=self.generator, dtype=like.dtype).to(like.device)

    def _accept(self, log_ratio):
        """Per-sample Metropolis test ``log u < log α``, ``u ~ U(0, 1)``; NaN ratios reject."""
        u = torch.rand(log_ratio.shape, generator=self.generator, dtype=torch.float64)
        return torch.log(u).to(log_ratio.device) < log_ratio.double()


class Langevin(MCMCCorrector):
    """Unadjusted Langevin (ULA): ``x ← x − s_t ∇E_t(x) + √(2 s_t) ξ``, biased by O(s_t)."""

    def _sweep(self, x, t, step_size):
        for _ in range(self.steps):
            _, grad = energy_and_grad(self.energy_fn, x, t)
            x = x - step_size * grad + math.sqrt(2.0 * step_size) * self._normal(x)
        return x, torch.full((x.shape[0],), self.steps, device=x.device)


class MALA(MCMCCorrector):
    """Metropolis-adjusted Langevin: the ULA proposal accepted or rejected per sample."""

    def _sweep(self, x, t, step_size):
        energy, grad = energy_and_grad(self.energy_fn, x, t)
        accepted = torch.zeros(x.shape[0], dtype=torch.long, device=x.device)
        for _ in range(self.steps):
            proposal = x - step_size * grad + math.sqrt(2.0 * step_size) * self._normal(x)
            proposal_energy, proposal_grad = energy_and_grad(self.energy_fn, proposal, t)
            log_ratio = mala_log_acceptance(x, energy, grad, proposal, proposal_energy, proposal_grad, step_size)
            accept = self._accept(log_ratio)
            x = select(accept, proposal, x)
            energy = torch.where(accept, proposal_energy, energy)
            grad = select(accept, proposal_grad, grad)
            accepted += accept
        return x, accepted


class HMC(MCMCCorrector):
    """Hamiltonian Monte Carlo: ``leapfrog_steps`` steps of size ``h_t = √(2 s_t)`` per move.

    ``adjusted=True`` accepts or rejects each sample on ``H(x, p) − H(x', p')``; ``False`` keeps
    every end point (unadjusted HMC, biased by the leapfrog energy error).
    """

    def __init__(self, energy_fn, schedule, steps=2, step_scale=0.1, t_min_fraction=0.1, generator=None,
                 leapfrog_steps=3, adjusted=True):
        super().__init__(energy_fn, schedule, steps, step_scale, t_min_fraction, generator)
        self.leapfrog_steps = as_int("leapfrog_steps", leapfrog_steps, 1)
        self.adjusted = bool(adjusted)

    def _sweep(self, x, t, step_size):
        h = math.sqrt(2.0 * step_size)
        energy, grad = energy_and_grad(self.energy_fn, x, t)
        accepted = torch.zeros(x.shape[0], dtype=torch.long, device=x.device)
        for _ in range(self.steps):
            momentum = self._normal(x)
            end, end_momentum, end_energy, end_grad = leapfrog(self.energy_fn, x, momentum, grad, t, h,
                                                               self.leapfrog_steps)
            if self.adjusted:
                log_ratio = energy + kinetic_energy(momentum) - end_energy - kinetic_energy(end_momentum)
                accept = self._accept(log_ratio)
            else:
                accept = torch.ones(x.shape[0], dtype=torch.bool, device=x.device)
            x = select(accept, end, x)
            energy = torch.where(accept, end_energy, energy)
            grad = select(accept, end_grad, grad)
            accepted += accept
        return x, accepted


def build_corrector(kind, energy_fn, schedule, generator=None, **options):
    """A corrector of ``kind`` in ``CORRECTORS`` (``"none"`` → ``None``); ``options`` go to its class.

    Options: ``steps``, ``step_scale``, ``t_min_fraction``; for ``"hmc"`` also ``leapfrog_steps``
    and ``adjusted``.
    """
    classes = {"ula": Langevin, "mala": MALA, "hmc": HMC}
    if kind == "none":
        return None
    if kind not in classes:
        raise ValueError(f"unknown corrector {kind!r}; expected one of {CORRECTORS}")
    return classes[kind](energy_fn, schedule, generator=generator, **options)

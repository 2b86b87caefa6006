"""Inference-time composition: one ε-prediction for the sampling loop from model and energy terms.

Every term has two faces on the scaled batch ``x (B, K, C)`` at integer step ``t``:

- ``term(x, t) -> (B,)``, the log-density energy ``E_t`` (``p_t ∝ exp(−E_t)``), and
- ``term.eps(x, t) -> (B, K, C)``, its score in ε units, ``ε = σ_t ∇ₓ E_t`` (``∇ log p_t = −ε / σ_t``).

Terms combine as in the paper (generalized composition ``p ∝ Π p_i Π c_j Π g_k``) by the two operators the
sampler uses::

    negation   E = (1 + α) E_base − α E_neg      ε = (1 + α) ε_base − α ε_neg
    mixture    E = −log Σ_i w_i exp(−E_i)        ε = Σ_i π_i ε_i,  π = softmax_i(log w_i − E_i)

Negation (and classifier-free guidance, a negation of the unconditional model) is
linear in the energies, so their scores are the same linear combinations of the terms' scores:
an ε-predicting network composes by negation with forward passes only, and the analytic terms
bring closed-form gradients (``energies.py``). Only the mixture's weights, Metropolis-corrected
MCMC (``mcmc.py``) and ranking by energy need energy values, i.e. an energy model.

Term scales. The learned model's log-density energy is ``Ê_θ / σ_t`` (``model.log_density_energy``),
so ``ModelEnergy`` alone reproduces the plain sampler. An analytic energy ``f(z)`` on physical
trajectories (``energies.py``) is written in the paper's units, where ``ε = ∇E / σ_t``; its
log-density energy is therefore ``w s(t) f(z) / σ_t²`` (``TrajectoryEnergy``). In DDIM this moves
the predicted ``x̂_0`` by ``−w s(t) ∇ₓ f / √ᾱ_t``: a hundred times more at the sampling start (ᾱ = 1e-4)
than near the data. ``s(t)`` is the time scaling: ``constant`` (1), ``sine`` (the paper's
``sin(π t / T)``) or ``signal``: the term's negation weight follows the signal in the sample,
``α_j(t) = α_j √ᾱ_t`` (:meth:`TrajectoryEnergy.alpha_scale`), so that the negation moves ``x̂_0`` by at most
``α (w ∇ₓ f + σ_t ε_θ)`` at every step, whatever the noise level: a few-step sampler's first step, from almost
pure noise, is not thrown off by a composition it cannot yet resolve.

Inpainting (the paper's Dirac-delta equality constraints) is not an energy: see
:mod:`difftraj_ros.composition.inpainting`.
"""

import math

import torch

from difftraj_ros.diffusion.model import log_density_energy

TIME_SCALINGS = ("constant", "sine", "signal")


def _check_weights(name, weights):
    weights = [float(w) for w in weights]
    for w in weights:
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"{name} weights must be finite and >= 0, got {weights}")
    return weights


class ModelEnergy:
    """The learned trajectory model as a term: ``ε = ε_θ(x, t | c)``, and for an energy model
    ``E_t = Ê_θ(x, t | c) / σ_t``.

    ``cond``: the pipeline's ``condition_input`` ``(B, D + 2)`` of a conditioned model, or None
    (unconditional). ``guidance`` w > 0 makes it the classifier-free-guided term
    ``ε = (1 + w) ε(x | c) − w ε(x)``, energy ``((1 + w) Ê_θ(x, t | c) − w Ê_θ(x, t)) / σ_t``.
    """

    def __init__(self, pipeline, cond=None, guidance=0.0):
        self.pipeline, self.model, self.schedule = pipeline, pipeline.model, pipeline.schedule
        self.cond, self.guidance = cond, float(guidance)

    def __call__(self, x, t):
        if not self.model.has_energy:
            raise TypeError("this model predicts ε directly and has no energy; mixtures, MALA/HMC and energy "
                            "ranking need an energy-parameterized model")
        return log_density_energy(self.model, x, t, self.schedule, self.cond, self.guidance)

    def eps(self, x, t):
        return self.pipeline.eps(x, t, self.cond, self.guidance)


class TrajectoryEnergy:
    """An analytic energy ``f(z) -> (B,)`` of physical trajectories: ``E_t = w s(t) f(z) / σ_t²``.

    ``z = x · scale + center`` is the robust scaler's inverse, kept differentiable. Its score is
    ``ε = σ_t ∇ₓ E_t = (w s(t) / σ_t) ∇_z f(z) ⊙ scale``, with ``grad(z) -> ∇_z f (B, K, C)`` in
    closed form when given, else by autograd on ``f`` alone (never through a network).
    """

    def __init__(self, fn, pipeline, weight=1.0, time_scaling="constant", grad=None):
        if time_scaling not in TIME_SCALINGS:
            raise ValueError(f"unknown time scaling {time_scaling!r}; expected one of {TIME_SCALINGS}")
        (self.weight,) = _check_weights("energy", [weight])
        self.fn, self.grad, self.schedule, self.time_scaling = fn, grad, pipeline.schedule, time_scaling
        self.center = torch.as_tensor(pipeline.scaler.center, dtype=torch.float32, device=pipeline.device)
        self.scale = torch.as_tensor(pipeline.scaler.scale, dtype=torch.float32, device=pipeline.device)

    def time_scale(self, t):
        """``s(t)`` of the energy (module docstring)."""
        if self.time_scaling == "sine":
            return math.sin(math.pi * t / self.schedule.train_steps)
        return 1.0

    def alpha_scale(self, t):
        """The factor of this term's negation weight at step ``t``: ``√ᾱ_t`` for ``signal``, else 1."""
        return math.sqrt(float(self.schedule.alpha_bar[int(t)])) if self.time_scaling == "signal" else 1.0

    def __call__(self, x, t):
        z = x * self.scale.to(x.dtype) + self.center.to(x.dtype)
        factor = self.weight * self.time_scale(t) / float(self.schedule.sigmas[int(t)]) ** 2
        return factor * self.fn(z)

    def eps(self, x, t):
        scale = self.scale.to(x.dtype)
        z = x * scale + self.center.to(x.dtype)
        if self.grad is not None:
            grad = self.grad(z)
        else:
            with torch.inference_mode(False), torch.enable_grad():
                z = z.clone().requires_grad_(True)
                (grad,) = torch.autograd.grad(self.fn(z).sum(), z)
        return (self.weight * self.time_scale(t) / float(self.schedule.sigmas[int(t)])) * grad * scale


class Negation:
    """``(1 + Σ_j α_j) E_base − Σ_j α_j E_j`` (Du et al.); one term with α = 0.3 is the paper's
    α₁ = 1.3, α₂ = 0.3, and α = 0 is the base model alone. A term with ``sharpen`` False leaves the base's
    weight at 1: ``E_base − α_j E_j``, the paper's ``p_avoid ∝ p_traj / p_risk^α`` (its risk-map equation).
    The ``1 + α`` weight sharpens the base; at high noise that moves the denoised estimate by ``α σ_t ε_θ``,
    about ``α x_t``: noise (measured with the planner's spline model, 4 steps: risk α = 1 with the sharpening
    made the samples 22x rougher than the plain model's).

    ``negated`` is one term or a list, ``alpha`` and ``sharpen`` one value or one per term.
    """

    def __init__(self, base, negated, alpha=0.3, sharpen=True):
        self.base = base
        self.negated = list(negated) if isinstance(negated, (list, tuple)) else [negated]
        alpha = list(alpha) if isinstance(alpha, (list, tuple)) else [alpha] * len(self.negated)
        sharpen = list(sharpen) if isinstance(sharpen, (list, tuple)) else [sharpen] * len(self.negated)
        if not len(alpha) == len(sharpen) == len(self.negated):
            raise ValueError(f"negation has {len(self.negated)} negated terms but {len(alpha)} weights and "
                             f"{len(sharpen)} sharpen flags")
        self.alpha = _check_weights("negation", alpha)
        self.sharpen = [bool(flag) for flag in sharpen]

    def alphas(self, t):
        """The negation weights at step ``t``: ``α_j`` times the term's ``alpha_scale(t)`` where it has one."""
        return [alpha * (term.alpha_scale(t) if hasattr(term, "alpha_scale") else 1.0)
                for alpha, term in zip(self.alpha, self.negated)]

    def base_weight(self, alphas):
        """``1 + Σ α_j`` over the sharpening terms."""
        return 1.0 + sum(alpha for alpha, sharpen in zip(alphas, self.sharpen) if sharpen)

    def __call__(self, x, t):
        alphas = self.alphas(t)
        energy = self.base_weight(alphas) * self.base(x, t)
        for alpha, term in zip(alphas, self.negated):
            if alpha != 0.0:
                energy = energy - alpha * term(x, t)
        return energy

    def eps(self, x, t):
        alphas = self.alphas(t)
        eps = self.base_weight(alphas) * self.base.eps(x, t)
        for alpha, term in zip(alphas, self.negated):
            if alpha != 0.0:
                eps = eps - alpha * term.eps(x, t)
        return eps


class Mixture:
    def __init__(self, *terms, weights=None):
        self.terms = terms
        weights = _check_weights("mixture", weights if weights is not None else [1.0] * len(terms))
        if not any(weights):
            raise ValueError("mixture needs at least one positive weight")
        self.log_weights = [math.log(w) if w > 0 else -math.inf for w in weights]

    def _log_weights(self, x, t):
        return torch.stack([lw - term(x, t) for lw, term in zip(self.log_weights, self.terms)], dim=0)

    def __call__(self, x, t):
        return -torch.logsumexp(self._log_weights(x, t), dim=0)

    def eps(self, x, t):
        """``Σ_i π_i ε_i`` with ``π = softmax_i(log w_i − E_i)`` per sample (needs the terms' energies)."""
        weights = torch.softmax(self._log_weights(x, t), dim=0)
        return sum(w.view((-1,) + (1,) * (x.dim() - 1)) * term.eps(x, t) for w, term in zip(weights, self.terms))

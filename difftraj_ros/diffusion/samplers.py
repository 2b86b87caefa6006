"""Reverse-process schedulers (the diffusers pattern): ``set_timesteps(count)``, then
``step(ε̂, t, x, generator) -> x_prev`` once per visited step. The loop that calls them (inpainting,
composed ε, corrector, stop check) is :func:`difftraj_ros.composition.loop.reverse_process`.

A scheduler walks a decreasing sequence of schedule steps ``t_0 = sampling_start > ... > t_{S−1} = 0``
(``schedule.timesteps``; see ``schedule.py`` for why not ``T − 1``) and ends at clean data: the
step after ``t`` is ``p = prev_timestep(t)``, ``p = −1`` (``ᾱ = 1``) after the last. With
``x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t`` (``predicted_x0``)::

    DDIM      x_p = √ᾱ_p x̂_0 + √(1 − ᾱ_p − s²) ε̂ + s z,   s = η √β̃,  β̃ = (1 − ᾱ_t/ᾱ_p)(1 − ᾱ_p)/(1 − ᾱ_t)
    DDPM      DDIM with η = 1: the paper's ancestral step with all T steps, the respaced
              process of Nichol & Dhariwal with fewer
    DPM++ 2M  (Lu et al. 2022, DPM-Solver++ multistep, order 2) with λ = log(√ᾱ / σ), h = λ_p − λ_t,
              r = (λ_t − λ_{t'}) / h for the step t' before t:
              D = (1 + 1/(2r)) x̂_0(t) − 1/(2r) x̂_0(t'),   x_p = (σ_p/σ_t) x_t + √ᾱ_p (1 − e^{−h}) D;
              first order (= DDIM, η = 0) at the first and the final step (``lower_order_final``)

All noise is drawn from a CPU ``torch.Generator`` and moved to ``x``'s device, so a seed fixes the result.
"""

import math

import torch

from difftraj_ros.diffusion.choices import DEFAULT_DDIM_STEPS, SAMPLERS


def normal(like, generator):
    """``N(0, I)`` of ``like``'s shape and dtype, drawn on the CPU from ``generator``, on ``like``'s device."""
    return torch.randn(like.shape, generator=generator, dtype=like.dtype).to(like.device)


class DDIMScheduler:
    """DDIM with stochasticity ``eta`` (0: deterministic; 1: DDPM) over a ``NoiseSchedule``."""

    order = 1

    def __init__(self, schedule, eta=0.0):
        self.schedule, self.eta = schedule, float(eta)
        self.timesteps = []
        self._next = {}

    def set_timesteps(self, count):
        """Visit ``count`` steps (network evaluations), uniform in log-SNR (``schedule.timesteps``)."""
        self.timesteps = self.schedule.timesteps(count)
        self._next = dict(zip(self.timesteps, self.timesteps[1:] + [-1]))
        self.reset()

    def reset(self):
        """Forget any multistep history (a new batch starts)."""

    def prev_timestep(self, t):
        """The step after ``t`` in the visited sequence (−1: clean data)."""
        return self._next[int(t)]

    def alpha_bar(self, t):
        return float(self.schedule.alpha_bar_at(int(t)))

    def predicted_x0(self, eps, t, x):
        """``x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t``."""
        abar = self.alpha_bar(t)
        return (x - math.sqrt(1.0 - abar) * eps) / math.sqrt(abar)

    def eps_from_x0(self, x0, t, x):
        """The ε that makes ``x0`` the denoised estimate of ``x_t``: ``(x_t − √ᾱ_t x̂_0) / σ_t``."""
        abar = self.alpha_bar(t)
        return (x - math.sqrt(abar) * x0) / math.sqrt(1.0 - abar)

    def step(self, eps, t, x, generator=None):
        """``x_p`` from ``x_t`` and ``ε̂`` (module docstring); ``generator`` for the η > 0 noise."""
        p = self.prev_timestep(t)
        abar_t, abar_p = self.alpha_bar(t), self.alpha_bar(p)
        posterior_var = (1.0 - abar_t / abar_p) * (1.0 - abar_p) / (1.0 - abar_t)
        s = self.eta * math.sqrt(posterior_var)
        x0 = self.predicted_x0(eps, t, x)
        x = math.sqrt(abar_p) * x0 + math.sqrt(max(1.0 - abar_p - s * s, 0.0)) * eps
        return x + s * normal(x, generator) if s > 0 else x   # β̃ = 0 at the last step


class DPMSolverScheduler(DDIMScheduler):
    """DPM-Solver++ (2M), deterministic; first order at the first and the final step."""

    order = 2

    def reset(self):
        self._last = None   # (λ, x̂_0) of the previous step

    def log_snr_half(self, t):
        """``λ_t = log(√ᾱ_t / σ_t)``."""
        abar = self.alpha_bar(t)
        return 0.5 * math.log(abar / (1.0 - abar))

    def step(self, eps, t, x, generator=None):
        p = self.prev_timestep(t)
        x0 = self.predicted_x0(eps, t, x)
        lam_t = self.log_snr_half(t)
        last, self._last = self._last, (lam_t, x0)
        if p < 0:
            return x0
        abar_t, abar_p = self.alpha_bar(t), self.alpha_bar(p)
        h = self.log_snr_half(p) - lam_t
        d = x0
        if last is not None:
            r = (lam_t - last[0]) / h
            d = (1.0 + 0.5 / r) * x0 - (0.5 / r) * last[1]
        return math.sqrt((1.0 - abar_p) / (1.0 - abar_t)) * x + math.sqrt(abar_p) * (-math.expm1(-h)) * d


def build_scheduler(sampler, schedule):
    """A scheduler by name (``SAMPLERS``) over ``schedule``."""
    if sampler == "ddim":
        return DDIMScheduler(schedule)
    if sampler == "ddpm":
        return DDIMScheduler(schedule, eta=1.0)
    if sampler == "dpmpp2m":
        return DPMSolverScheduler(schedule)
    raise ValueError(f"unknown sampler {sampler!r}; expected one of {SAMPLERS}")


def default_steps(sampler, schedule):
    """Network evaluations when none are asked for: every step for DDPM, ``DEFAULT_DDIM_STEPS`` otherwise."""
    if sampler == "ddpm":
        return schedule.sampling_start + 1
    return min(DEFAULT_DDIM_STEPS, schedule.sampling_start + 1)

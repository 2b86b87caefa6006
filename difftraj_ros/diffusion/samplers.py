"""Reverse-process samplers: DDPM (the paper's ancestral step) and DDIM (few deterministic steps).

Both take any ε-prediction function ``eps_fn(x, t) -> ε̂`` (``x``: ``(B, ...)`` tensor, ``t``: an
int step of the schedule), so a composed score plugs in unchanged. Both walk a decreasing
sequence of schedule steps ``t_0 = sampling_start > t_1 > ... > t_{S−1} = 0`` (see
``schedule.py`` for why not ``T − 1``) and end at clean data (``ᾱ = 1``). Between consecutive
steps ``t → p`` (``p = −1`` after the last)::

    α = ᾱ_t / ᾱ_p,   β = 1 − α

    DDPM   x_p = (x_t − β / σ_t · ε̂) / √α + √β̃ z,     β̃ = β (1 − ᾱ_p) / (1 − ᾱ_t)
    DDIM   x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t
           x_p = √ᾱ_p x̂_0 + √(1 − ᾱ_p − s²) ε̂ + s z,  s = η √β̃

With all ``T`` steps DDPM is exactly the paper's reverse step; with fewer it is the respaced
process of Nichol & Dhariwal. DDIM with ``η = 1`` equals DDPM on the same steps.

Two optional hooks act on the sample at its new step ``p ≥ 0`` after every update: a
``corrector(x, p) -> x`` (MCMC at that noise level, ``mcmc.py``) and then a
``project(x, p) -> x`` (inpainting overwrites constrained entries). ``project`` is also applied
to the initial draw and to the returned ``x_0`` (with ``p = −1``).
"""

import torch

SAMPLERS = ("ddpm", "ddim")
DEFAULT_DDIM_STEPS = 20


def reverse_sample(eps_fn, schedule, shape, sampler="ddim", steps=None, eta=0.0, generator=None,
                   device="cpu", dtype=torch.float32, callback=None, corrector=None, project=None):
    """Draw ``x_T ~ N(0, I)`` of ``shape`` and run the reverse process to ``x_0``.

    ``steps``: number of network evaluations (default: every step from ``sampling_start`` for DDPM,
    ``DEFAULT_DDIM_STEPS`` for DDIM).
    ``generator``: a CPU ``torch.Generator``; all noise is drawn from it, so a seed fixes the result.
    ``callback(t, x)`` is called with the sample at every visited step before the update and
    with ``(-1, x_0)`` at the end. Returns ``x_0`` as a tensor on ``device``.
    """
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; expected one of {SAMPLERS}")
    if steps is None:
        steps = schedule.sampling_start + 1 if sampler == "ddpm" else min(DEFAULT_DDIM_STEPS,
                                                                           schedule.sampling_start + 1)
    sequence = schedule.timesteps(steps)
    if sampler == "ddpm":
        eta = 1.0

    def noise():
        return torch.randn(shape, generator=generator, dtype=dtype).to(device)

    x = noise()
    if project is not None:
        x = project(x, sequence[0])
    for i, t in enumerate(sequence):
        if callback is not None:
            callback(t, x)
        p = sequence[i + 1] if i + 1 < len(sequence) else -1
        abar_t = float(schedule.alpha_bar_at(t))
        abar_p = float(schedule.alpha_bar_at(p))
        beta = 1.0 - abar_t / abar_p
        posterior_var = beta * (1.0 - abar_p) / (1.0 - abar_t)
        s = eta * posterior_var ** 0.5
        with torch.enable_grad():
            eps = eps_fn(x, t).detach()
        if sampler == "ddpm":
            x = (x - beta / (1.0 - abar_t) ** 0.5 * eps) / (1.0 - beta) ** 0.5
        else:
            x0 = (x - (1.0 - abar_t) ** 0.5 * eps) / abar_t ** 0.5
            x = abar_p ** 0.5 * x0 + max(1.0 - abar_p - s * s, 0.0) ** 0.5 * eps
        if s > 0:  # β̃ = 0 at the last step
            x = x + s * noise()
        if corrector is not None and p >= 0:
            x = corrector(x, p)
        if project is not None:
            x = project(x, p)
    if callback is not None:
        callback(-1, x)
    return x

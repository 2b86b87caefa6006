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

Resampling (RePaint, Lugmayr et al. 2022) harmonizes inpainted entries with the rest: on arriving
at every ``jump``-th visited step ``t_i`` (``i = jump, 2 jump, ...``, ``t_i ≥ 0``) the sample is
sent back ``jump`` steps by the forward process and denoised again, ``resample − 1`` times::

    x_{t_{i−jump}} = √(ᾱ_{t_{i−jump}} / ᾱ_{t_i}) x_{t_i} + √(1 − ᾱ_{t_{i−jump}} / ᾱ_{t_i}) z

followed by ``project`` at the noisier step. With an exact score this leaves every marginal
unchanged; ``resample = 1`` is the plain sampler (the same draws for the same generator).
"""

import torch

from difftraj_ros.diffusion.choices import DEFAULT_DDIM_STEPS, SAMPLERS


def resampling_plan(count, resample=1, jump=1):
    """Moves ``(i, j)`` between indices into a sequence of ``count`` steps (index ``count``: clean data).

    ``j = i + 1`` is a reverse step, ``j = i − jump`` a forward re-noising (module docstring).
    The plan starts at 0, ends at ``count`` and holds ``count + (resample − 1) · jump · ⌊(count − 1) / jump⌋``
    reverse steps (network evaluations).
    """
    if resample < 1 or jump < 1:
        raise ValueError(f"resample and jump must be >= 1, got {resample}, {jump}")
    remaining = {i: resample - 1 for i in range(jump, count, jump)}
    plan, i = [], 0
    while i < count:
        plan.append((i, i + 1))
        i += 1
        if remaining.get(i, 0) > 0:
            remaining[i] -= 1
            plan.append((i, i - jump))
            i -= jump
    return plan


def reverse_sample(eps_fn, schedule, shape, sampler="ddim", steps=None, eta=0.0, generator=None,
                   device="cpu", dtype=torch.float32, callback=None, corrector=None, project=None,
                   resample=1, jump=1):
    """Draw ``x_T ~ N(0, I)`` of ``shape`` and run the reverse process to ``x_0``.

    ``steps``: number of network evaluations (default: every step from ``sampling_start`` for DDPM,
    ``DEFAULT_DDIM_STEPS`` for DDIM).
    ``generator``: a CPU ``torch.Generator``; all noise is drawn from it, so a seed fixes the result.
    ``callback(t, x)`` is called with the sample at every visited step before the update and
    with ``(-1, x_0)`` at the end (visited steps repeat with ``resample`` > 1).
    ``resample``, ``jump``: RePaint resampling (module docstring). Returns ``x_0`` as a tensor on ``device``.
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

    levels = sequence + [-1]
    x = noise()
    if project is not None:
        x = project(x, sequence[0])
    for i, j in resampling_plan(len(sequence), resample, jump):
        t, p = levels[i], levels[j]
        abar_t = float(schedule.alpha_bar_at(t))
        abar_p = float(schedule.alpha_bar_at(p))
        if j < i:  # forward re-noising from t to the noisier p
            x = (abar_p / abar_t) ** 0.5 * x + (1.0 - abar_p / abar_t) ** 0.5 * noise()
            if project is not None:
                x = project(x, p)
            continue
        if callback is not None:
            callback(t, x)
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

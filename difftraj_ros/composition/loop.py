"""The one reverse-diffusion loop: known entries, composed ε, scheduler step, corrector, stop check.

    x ~ N(0, I);  x ← known(x)
    (or, from a clean ``init`` y with ``skip`` = s:  x = √ᾱ_{t_s} y + σ_{t_s} z;  x ← known(x);
     the steps below start at step s: SDEdit's partial reverse process, a replan's few steps)
    for each visited step t → p:    stop?  callback(t, x);  ε̂ = eps_fn(x, t)
                                    (denoised: ε̂ ← (x − √ᾱ_t P(known(x̂_0(ε̂)))) / σ_t,  ``projection.py``)
                                    x ← scheduler.step(ε̂, t, x);  x ← corrector(x, p) (p ≥ 0);  x ← known(x)
    callback(−1, x_0);  return x_0

``known`` is a :class:`Known` ``(mask, values)``: the entries ``mask`` of every iterate are set
to ``values`` (scaled units; the clean values at every step, as Diffuser and the paper).
``should_stop()`` is asked before every network evaluation; when it returns True the loop ends and
returns None.

With ``forward_only`` (an ε-network composed with closed-form gradients, no corrector) the loop
runs under ``torch.inference_mode``: no autograd state at all. Otherwise (an energy model's
ε = ∇Ê, an MCMC corrector) it runs under ``torch.no_grad`` and those take their gradients inside.
"""

from dataclasses import dataclass

import torch

from difftraj_ros.diffusion.samplers import normal


@dataclass(frozen=True)
class Known:
    """Entries fixed during sampling: ``mask`` bool and ``values`` (scaled), both ``(K, C)`` or ``(B, K, C)``."""

    mask: torch.Tensor
    values: torch.Tensor

    def __call__(self, x):
        """``x`` with the known entries set to their clean values."""
        return torch.where(self.mask, self.values.to(x.dtype), x)


def reverse_process(eps_fn, scheduler, shape, steps, generator=None, device="cpu", dtype=torch.float32,
                    known=None, corrector=None, callback=None, should_stop=None,
                    forward_only=False, denoised=None, init=None, skip=0):
    """Draw ``x_T ~ N(0, I)`` of ``shape`` and run the reverse process to ``x_0`` (module docstring).

    ``eps_fn(x, t) -> ε̂`` (``x (B, ...)``, ``t`` an int step); ``scheduler`` from
    ``samplers.build_scheduler``, ``steps`` its network evaluations; ``generator`` a CPU
    ``torch.Generator`` for all noise; ``corrector(x, p) -> x`` (``mcmc.py``); ``callback(t, x)``
    with the sample before every reverse step and ``(−1, x_0)`` at the end; ``denoised(x̂_0) -> x̂_0'``
    a projection of the denoised estimate; ``init`` (scaled, broadcastable to ``shape``) with ``skip``
    in ``0..steps−1``: start from ``init`` noised to the level of the schedule's step ``skip`` and run
    only the last ``steps − skip`` network evaluations (``skip = 0`` without ``init``). Returns ``x_0``
    on ``device``, or None when ``should_stop()`` said so.
    """
    scheduler.set_timesteps(steps)
    levels = scheduler.timesteps + [-1]
    if not 0 <= skip < len(scheduler.timesteps) or (skip and init is None):
        raise ValueError(f"skip must be in 0..{len(scheduler.timesteps) - 1} and needs an init, got {skip}")
    with torch.inference_mode() if forward_only else torch.no_grad():
        x = normal(torch.empty(shape, dtype=dtype, device=device), generator)
        if init is not None:
            abar = scheduler.alpha_bar(levels[skip])
            x = abar ** 0.5 * torch.broadcast_to(init.to(device, dtype), shape) + (1.0 - abar) ** 0.5 * x
        if known is not None:
            x = known(x)
        for t, p in zip(levels[skip:], levels[skip + 1:]):
            if should_stop is not None and should_stop():
                return None
            if callback is not None:
                callback(t, x)
            eps = eps_fn(x, t)
            if denoised is not None:   # P sees the known entries' clean values (the apex's height, node 0)
                x0 = scheduler.predicted_x0(eps, t, x)
                eps = scheduler.eps_from_x0(denoised(x0 if known is None else known(x0)), t, x)
            x = scheduler.step(eps, t, x, generator)
            if corrector is not None and p >= 0:
                x = corrector(x, p)
            if known is not None:
                x = known(x)
        if callback is not None:
            callback(-1, x)
    return x

"""Cosine noise schedule of the forward diffusion process (Nichol & Dhariwal 2021).

With ``T`` steps indexed ``t = 0 .. T-1`` (index ``t`` is the paper's step ``t + 1``)::

    f(u)   = cos²((u / T + s) / (1 + s) · π/2),      s = 0.008
    ᾱ_t    = f(t + 1) / f(0)
    β_t    = 1 − ᾱ_t / ᾱ_{t−1}   (ᾱ_{−1} = 1), clipped to ``max_beta`` = 0.999
    σ_t    = √(1 − ᾱ_t)
    x_t    = √ᾱ_t x_0 + σ_t ε,    ε ~ N(0, I)                    (the paper's forward process)

The schedule knows nothing about networks: samplers (``samplers.py``) combine it with any
ε-prediction function.

Sampling starts at ``sampling_start``, the last step with ``ᾱ_t ≥ MIN_SAMPLING_ALPHA_BAR``, not at
``T − 1``: the cosine ᾱ falls to ~0 in the final steps (2.4e-9 at t = 999 of 1000), where the
ε-parameterized estimate ``x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t`` multiplies any ε error by ``1/√ᾱ_t``
(2·10⁴) and a few-step sampler diverges. Starting where ``ᾱ ≥ 1e-4`` replaces ``q(x_t)`` by
``N(0, I)`` with a signal of at most 1 % of the data's, and removes the blow-up.
"""

import math

import torch

from difftraj_ros.diffusion.timesteps import MIN_SAMPLING_ALPHA_BAR, log_snr_timesteps

COSINE_OFFSET = 0.008


class NoiseSchedule:
    """The cosine β schedule; every array is a float64 tensor of shape ``(T,)``."""

    def __init__(self, train_steps=1000, offset=COSINE_OFFSET, max_beta=0.999):
        steps = int(train_steps)
        if steps < 2:
            raise ValueError(f"diffusion steps must be >= 2, got {steps}")
        self.train_steps = steps   # T; sampling uses a subset of these (the samplers' ``steps``)
        u = torch.arange(steps + 1, dtype=torch.float64)
        f = torch.cos((u / steps + offset) / (1 + offset) * math.pi / 2) ** 2
        alpha_bar = f[1:] / f[0]
        alpha_bar_prev = torch.cat([torch.ones(1, dtype=torch.float64), alpha_bar[:-1]])
        self.betas = torch.clamp(1 - alpha_bar / alpha_bar_prev, max=max_beta)
        # Recompute ᾱ from the clipped βs so that ᾱ_t = Π (1 − β) holds exactly.
        self.alpha_bar = torch.cumprod(1 - self.betas, dim=0)
        self.sigmas = torch.sqrt(1 - self.alpha_bar)
        self.sampling_start = int(torch.nonzero(self.alpha_bar >= MIN_SAMPLING_ALPHA_BAR).max())

    def alpha_bar_at(self, t):
        """ᾱ at integer steps ``t`` (tensor of indices; −1 means ᾱ = 1, i.e. clean data)."""
        t = torch.as_tensor(t, dtype=torch.long)
        padded = torch.cat([torch.ones(1, dtype=torch.float64), self.alpha_bar])
        return padded[t + 1]

    def add_noise(self, x0, noise, t):
        """Forward process ``x_t = √ᾱ_t x_0 + σ_t ε`` for a batch; ``t`` has shape ``(B,)``."""
        alpha_bar = self.alpha_bar_at(t).to(x0.dtype).to(x0.device)
        shape = (-1,) + (1,) * (x0.dim() - 1)
        return alpha_bar.sqrt().view(shape) * x0 + (1 - alpha_bar).sqrt().view(shape) * noise

    def timesteps(self, count):
        """``count`` strictly decreasing steps from ``sampling_start`` to 0, uniform in log-SNR
        (:func:`~difftraj_ros.diffusion.timesteps.log_snr_timesteps`)."""
        return log_snr_timesteps(self.alpha_bar.numpy(), self.sampling_start, count)

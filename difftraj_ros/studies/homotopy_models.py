"""The two learned planners of the 2-D homotopy example: a regression DNN and a diffusion model.

Both train on the same optimal trajectories ``(N, K, 6)`` (channels ``x, z, vx, vz, Tx, Tz``,
``homotopy_problem``) and take the start state ``(N, 4)``:

- DNN: a feed-forward network, scaled start → scaled flattened trajectory, MSE. It regresses the
  conditional mean, which near the class boundary averages the two sides into the obstacle.
- Diffusion: a small temporal U-Net (``TemporalUNet1d``, widths (16, 32)) FiLM-conditioned on the
  scaled start and **v-parameterized** (Salimans & Ho 2022): the network predicts
  ``v = √ᾱ_t ε − σ_t x_0``, read back as ``x̂_0 = √ᾱ_t x_t − σ_t v̂`` and ``ε̂ = σ_t x_t + √ᾱ_t v̂``.
  Sampled by DDPM or DDIM (``composition.loop.reverse_process``) with node 0's state and the landing state
  inpainted (overwritten at every step).

Why v and not ε (issue 21). The sampler starts where ``ᾱ = 2.4e-4`` (T = 100, cosine); there an
ε-network's ``x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t`` multiplies its error by ``1/√ᾱ = 64``. The ε-models of
this study kept an ε-loss of 0.12 at the top steps (ideal: 2e-4), i.e. an ``x̂_0`` error of ~20
scaled units, and the condition changed that loss by < 1 %: the steps that choose the homotopy
class saw noise, not the start. Hence the class agreement near chance with inpainting (the free
nodes "ignore the start") and DDIM, which reuses ε̂ deterministically, 2–3× worse than DDPM. With v
the top-step ``ε̂ = σ_t x_t + √ᾱ_t v̂`` is right by construction and the class follows the start.
"""

import numpy as np
import torch
from torch import nn

from difftraj_ros.composition.loop import Known, reverse_process
from difftraj_ros.diffusion.networks import TemporalUNet1d
from difftraj_ros.diffusion.samplers import build_scheduler, default_steps
from difftraj_ros.diffusion.schedule import NoiseSchedule
from difftraj_ros.studies.homotopy_problem import CHANNELS, PROBLEM, STATE


class Standardizer:
    """Per-feature ``(y − μ) / σ`` over all leading axes; ``σ`` floored to avoid constant features."""

    def __init__(self, data, axes):
        self.mean = data.mean(axis=axes, keepdims=True)
        self.std = np.maximum(data.std(axis=axes, keepdims=True), 1e-6)

    def scale(self, y):
        return (y - self.mean) / self.std

    def unscale(self, y):
        return y * self.std + self.mean


def make_dnn(nodes, hidden=256):
    """MLP: scaled start (B, 4) → scaled flattened trajectory (B, nodes·6)."""
    return nn.Sequential(nn.Linear(STATE, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                         nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, nodes * CHANNELS))


def dnn_step(model, optimizer, inputs, targets):
    """One Adam step on the MSE ``mean ‖f(inputs) − targets‖²``; returns the loss before the step."""
    loss = ((model(inputs) - targets) ** 2).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def train_dnn(starts, trajectories, steps, batch=64, lr=1e-3, seed=0):
    """Train the DNN baseline on starts (N, 4) → trajectories (N, K, 6).

    Returns ``predict(starts (M, 4)) -> trajectories (M, K, 6)`` in physical units.
    """
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    x_scaler, y_scaler = Standardizer(starts, 0), Standardizer(trajectories, 0)
    inputs = torch.tensor(x_scaler.scale(starts), dtype=torch.float32)
    targets = torch.tensor(y_scaler.scale(trajectories).reshape(len(starts), -1), dtype=torch.float32)
    model = make_dnn(trajectories.shape[1])
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        idx = torch.randint(len(inputs), (min(batch, len(inputs)),), generator=generator)
        dnn_step(model, optimizer, inputs[idx], targets[idx])

    def predict(new_starts):
        with torch.no_grad():
            out = model(torch.tensor(x_scaler.scale(new_starts), dtype=torch.float32)).numpy()
        return y_scaler.unscale(out.reshape(len(new_starts), *trajectories.shape[1:]))

    return predict


class StartDiffusion(nn.Module):
    """v-parameterized diffusion model of trajectories given the start (module docstring).

    ``scaler``: the trajectories' per-channel ``Standardizer``; ``start_scaler``: the starts'.
    """

    def __init__(self, trajectories, starts, diffusion_steps=100):
        super().__init__()
        self.scaler = Standardizer(trajectories, (0, 1))
        self.start_scaler = Standardizer(starts, 0)
        self.schedule = NoiseSchedule(diffusion_steps)
        self.network = TemporalUNet1d(horizon=trajectories.shape[1], channels=CHANNELS, widths=(16, 32), time_dim=16,
                                      condition_dim=STATE)

    def condition(self, starts):
        """Scaled starts ``(B, 4)`` float32, the network's FiLM input."""
        return torch.tensor(self.start_scaler.scale(np.asarray(starts, float)), dtype=torch.float32)

    def _levels(self, t):
        abar = self.schedule.alpha_bar_at(t).float().view(-1, 1, 1)
        return abar.sqrt(), (1.0 - abar).sqrt()

    def loss(self, x0, t, noise, cond):
        """``mean ‖v − v̂(x_t, t | c)‖²`` for scaled ``x0 (B, K, 6)``, steps ``t (B,)``, ``noise`` like x0."""
        a, s = self._levels(t)
        v = a * noise - s * x0
        return ((self.network(a * x0 + s * noise, t, cond) - v) ** 2).mean()

    def eps(self, x, t, cond):
        """``ε̂ = σ_t x + √ᾱ_t v̂`` at one int step ``t`` for ``x (B, K, 6)``."""
        steps = torch.full((x.shape[0],), int(t), dtype=torch.long)
        a, s = self._levels(steps)
        return s * x + a * self.network(x, steps, cond)


def train_diffusion(trajectories, starts, steps, diffusion_steps=100, batch=64, lr=1e-3, seed=0):
    """Train a ``StartDiffusion`` on trajectories (N, K, 6) and their starts (N, 4): Adam, cosine-annealed
    learning rate, ``steps`` minibatches of ``batch``, uniform diffusion steps. Returns the model (eval mode)."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    model = StartDiffusion(trajectories, starts, diffusion_steps)
    data = torch.tensor(model.scaler.scale(trajectories), dtype=torch.float32)
    cond = model.condition(starts)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    annealer = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(steps, 1))
    model.train()
    for _ in range(steps):
        idx = torch.randint(len(data), (min(batch, len(data)),), generator=generator)
        t = torch.randint(diffusion_steps, (len(idx),), generator=generator)
        noise = torch.randn(data[idx].shape, generator=generator)
        loss = model.loss(data[idx], t, noise, cond[idx])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        annealer.step()
    return model.eval()


def sample_diffusion(model, starts, seed=0, sampler="ddpm", sampling_steps=None):
    """Samples (M, K, 6) in physical units for starts (M, 4).

    ``sampler``: "ddpm" or "ddim"; ``sampling_steps``: network evaluations (default every step for
    DDPM, 20 for DDIM). Node 0's state and the landing state (node K − 1, zero) are overwritten with
    the exact values at every step.
    """
    generator = torch.Generator().manual_seed(seed)
    K = PROBLEM.nodes
    known = np.zeros((len(starts), K, CHANNELS))
    known[:, 0, :STATE] = starts
    known = torch.tensor(model.scaler.scale(known), dtype=torch.float32)
    mask = torch.zeros(1, K, CHANNELS, dtype=torch.bool)
    mask[:, 0, :STATE] = True
    mask[:, -1, :STATE] = True
    cond = model.condition(starts)

    def eps_fn(x, t):
        with torch.no_grad():
            return model.eps(x, t, cond)

    steps = default_steps(sampler, model.schedule) if sampling_steps is None else sampling_steps
    x = reverse_process(eps_fn, build_scheduler(sampler, model.schedule), known.shape, steps, generator,
                        known=Known(mask, known))
    return model.scaler.unscale(x.numpy())

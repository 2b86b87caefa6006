"""Trajectory generator: a loaded model file + sampler → trajectories in physical units.

``TrajectoryPipeline.sample`` returns an ``(N, K, 17)`` float64 array in the layout of
``layout.py`` (non-dimensional physical units, not scaled). ``eps`` is the ε-prediction in the
model's robust-scaled space, the building block a composition combines with other terms.

A conditioned model samples ``p(x | c)`` for ``condition`` ``c`` (``(D,)`` for all samples or
``(N, D)`` one per sample, physical units, ``conditioning.CONDITION_NAMES``); ``use_site=False``
hides the landing site; ``condition=None`` samples the unconditional model. ``guidance`` w is
classifier-free guidance, ``ε = (1 + w) ε(x | c) − w ε(x)`` (two network passes per step).
"""

import numpy as np
import torch

from difftraj_ros.diffusion.checkpoint import load_model
from difftraj_ros.diffusion.conditioning import ConditionScaler, condition_input
from difftraj_ros.diffusion.model import guided_energy
from difftraj_ros.diffusion.samplers import reverse_sample


def default_device():
    return "cuda" if torch.cuda.is_available() else "cpu"


class TrajectoryPipeline:
    def __init__(self, model, scaler, schedule, info=None, device="cpu"):
        self.model, self.scaler, self.schedule = model, scaler, schedule
        self.info = info or {}
        self.device = device
        self.horizon = self.info.get("model", {}).get("horizon", 20)
        self.channels = scaler.channels
        condition = self.info.get("condition")
        self.condition_scaler = ConditionScaler.from_dict(condition) if condition is not None else None

    @property
    def conditioned(self):
        return self.condition_scaler is not None

    @classmethod
    def from_file(cls, path=None, device=None):
        """Load a model file (default: the bundled model) onto ``device`` (default: CUDA if present)."""
        device = device or default_device()
        model, scaler, schedule, info = load_model(path, device)
        return cls(model, scaler, schedule, info, device)

    def condition_input(self, condition, count, use_site=True):
        """Network condition input ``(count, D + 2)`` for a physical ``condition`` ``(D,)`` or
        ``(count, D)``; None stays None (the unconditional model)."""
        if condition is None:
            return None
        if not self.conditioned:
            raise ValueError("this model is unconditioned; it cannot take a problem condition")
        c = np.asarray(condition, dtype=float)
        size = self.condition_scaler.center.size
        if c.shape[-1:] != (size,) or c.ndim > 2 or (c.ndim == 2 and len(c) != count):
            raise ValueError(f"condition must have shape ({size},) or ({count}, {size}), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("condition has non-finite entries")
        scaled = torch.as_tensor(np.broadcast_to(self.condition_scaler.transform(c), (count, size)).copy(),
                                 dtype=torch.float32, device=self.device)
        flags = torch.ones(count, dtype=torch.bool, device=self.device)
        return condition_input(scaled, flags, flags & bool(use_site))

    def eps(self, x, t, cond=None, guidance=0.0):
        """ε-prediction for scaled ``x (B, K, C)`` at int step ``t``; ``cond`` a ``condition_input``."""
        steps = torch.full((x.shape[0],), int(t), dtype=torch.long, device=x.device)
        if cond is None or guidance == 0.0 or not self.model.has_energy:
            eps = self.model.eps(x, steps, cond)
            if cond is not None and guidance != 0.0:
                eps = (1.0 + guidance) * eps - guidance * self.model.eps(x, steps)
            return eps
        with torch.enable_grad():
            x = x.detach().requires_grad_(True)
            (grad,) = torch.autograd.grad(guided_energy(self.model, x, steps, cond, guidance).sum(), x)
        return grad

    def to_scaled(self, trajectories):
        """Physical ``(…, K, C)`` numpy → scaled float32 tensor on the device."""
        return torch.as_tensor(self.scaler.transform(np.asarray(trajectories)), dtype=torch.float32,
                               device=self.device)

    def to_physical(self, x):
        """Scaled tensor → physical float64 numpy."""
        return self.scaler.inverse_transform(x.detach().cpu().double().numpy())

    def sample(self, n, sampler="ddim", steps=None, seed=0, batch_size=1000, eps_fn=None, callback=None,
               progress=None, corrector=None, inpainting=None, condition=None, use_site=True, guidance=0.0,
               batch_setup=None):
        """``n`` trajectories ``(n, K, C)`` in physical units, reproducible for a ``seed``.

        Batches of ``batch_size`` share one generator, so the result depends only on
        ``(n, batch_size, seed, sampler, steps)`` and the condition. ``eps_fn`` replaces the
        model's ε (a composition); ``callback(t, x)`` sees the scaled batch at each step;
        ``progress(k)`` is called with the number of trajectories finished. ``corrector`` is an
        MCMC corrector (``mcmc.py``); ``inpainting`` an ``composition.Inpainting`` whose entries
        the returned trajectories meet exactly. ``condition``, ``use_site``, ``guidance``: see the
        module docstring. ``batch_setup(cond) -> (eps_fn, corrector)`` builds both for each
        batch's condition input (``cond (B, D + 2)`` or None): how a composition is conditioned.
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        generator = torch.Generator().manual_seed(int(seed))
        project = inpainting.projector(self) if inpainting is not None else None
        condition = None if condition is None else np.asarray(condition, dtype=float)
        per_sample = condition is not None and condition.ndim == 2
        if per_sample and len(condition) != n:
            raise ValueError(f"{len(condition)} conditions for {n} samples")
        out = []
        for start in range(0, n, batch_size):
            count = min(batch_size, n - start)
            cond = self.condition_input(condition[start:start + count] if per_sample else condition, count,
                                        use_site)
            batch_eps, batch_corrector = eps_fn, corrector
            if batch_setup is not None:
                batch_eps, batch_corrector = batch_setup(cond)
            if batch_eps is None:
                def batch_eps(x, t, cond=cond):
                    return self.eps(x, t, cond, guidance)
            x = reverse_sample(batch_eps, self.schedule, (count, self.horizon, self.channels), sampler=sampler,
                               steps=steps, generator=generator, device=self.device, callback=callback,
                               corrector=batch_corrector, project=project)
            z = self.to_physical(x)
            out.append(inpainting.apply(z) if inpainting is not None else z)
            if progress is not None:
                progress(count)
        return np.concatenate(out, axis=0)

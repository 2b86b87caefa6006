"""Trajectory generator: a loaded model file + sampler → trajectories in physical units.

``TrajectoryPipeline.sample`` returns an ``(N, K, 17)`` float64 array in the layout of
``layout.py`` (non-dimensional physical units, not scaled). ``eps`` is the ε-prediction in the
model's robust-scaled space, the building block a composition combines with other terms.
"""

import numpy as np
import torch

from difftraj_ros.diffusion.checkpoint import load_model
from difftraj_ros.diffusion.samplers import reverse_sample


def default_device():
    return "cuda" if torch.cuda.is_available() else "cpu"


class TrajectoryPipeline:
    def __init__(self, model, scaler, schedule, info=None, device="cpu"):
        self.model, self.scaler, self.schedule = model, scaler, schedule
        self.info = info or {}
        self.device = device
        self.horizon = self.info.get("model", {}).get("horizon", 20)
        self.channels = scaler.center.size

    @classmethod
    def from_file(cls, path=None, device=None):
        """Load a model file (default: the bundled model) onto ``device`` (default: CUDA if present)."""
        device = device or default_device()
        model, scaler, schedule, info = load_model(path, device)
        return cls(model, scaler, schedule, info, device)

    def eps(self, x, t):
        """ε-prediction for scaled ``x (B, K, C)`` at int step ``t``."""
        steps = torch.full((x.shape[0],), int(t), dtype=torch.long, device=x.device)
        return self.model.eps(x, steps)

    def to_scaled(self, trajectories):
        """Physical ``(…, K, C)`` numpy → scaled float32 tensor on the device."""
        return torch.as_tensor(self.scaler.transform(np.asarray(trajectories)), dtype=torch.float32,
                               device=self.device)

    def to_physical(self, x):
        """Scaled tensor → physical float64 numpy."""
        return self.scaler.inverse_transform(x.detach().cpu().double().numpy())

    def sample(self, n, sampler="ddim", steps=None, seed=0, batch_size=1000, eps_fn=None, callback=None,
               progress=None, corrector=None, inpainting=None):
        """``n`` trajectories ``(n, K, C)`` in physical units, reproducible for a ``seed``.

        Batches of ``batch_size`` share one generator, so the result depends only on
        ``(n, batch_size, seed, sampler, steps)``. ``eps_fn`` replaces the model's ε (a
        composition); ``callback(t, x)`` sees the scaled batch at each step; ``progress(k)`` is
        called with the number of trajectories finished. ``corrector`` is an MCMC corrector
        (``mcmc.py``); ``inpainting`` an ``composition.Inpainting`` whose entries the returned
        trajectories meet exactly.
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        generator = torch.Generator().manual_seed(int(seed))
        eps_fn = eps_fn or self.eps
        project = inpainting.projector(self) if inpainting is not None else None
        out = []
        for start in range(0, n, batch_size):
            count = min(batch_size, n - start)
            x = reverse_sample(eps_fn, self.schedule, (count, self.horizon, self.channels), sampler=sampler,
                               steps=steps, generator=generator, device=self.device, callback=callback,
                               corrector=corrector, project=project)
            z = self.to_physical(x)
            out.append(inpainting.apply(z) if inpainting is not None else z)
            if progress is not None:
                progress(count)
        return np.concatenate(out, axis=0)

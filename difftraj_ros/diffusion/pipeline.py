"""A loaded model file: the network's ε-prediction, its scalers and its schedule.

``eps`` is the ε-prediction in the model's robust-scaled space, the building block a composition
combines with other terms; ``to_scaled`` / ``to_physical`` convert ``(…, K, 17)`` trajectories in
the layout of ``layout.py`` (non-dimensional physical units). Sampling (the reverse loop, inpainting,
composition) is :class:`difftraj_ros.composition.composed.ComposedSampler`.

A conditioned model's condition input comes from ``condition_input``: a physical condition ``c``
(``(D,)`` for all samples or ``(N, D)`` one per sample, ``conditioning.CONDITION_NAMES``);
``use_site=False`` hides the landing site; None is the unconditional model. ``guidance`` w is
classifier-free guidance, ``ε = (1 + w) ε(x | c) − w ε(x)`` (two network passes per step).
An ε-model (``forward_only``) needs one forward pass per ε; an energy model a forward and a backward.
"""

import numpy as np
import torch

from difftraj_ros.diffusion.checkpoint import load_model
from difftraj_ros.diffusion.conditioning import ConditionScaler, condition_input
from difftraj_ros.diffusion.model import guided_energy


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

    @property
    def forward_only(self):
        """True for an ε-network: ``eps`` is one forward pass, no autograd (``torch.inference_mode`` safe)."""
        return not self.model.has_energy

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

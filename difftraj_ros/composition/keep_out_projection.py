"""Keep-out volumes composed zero-shot: the denoised estimate x̂₀ projected out of them at every step.

As :mod:`projection` (the loop steps with the ε the projected estimate implies), with ``P`` moving every
node inside a volume ``‖H (r − c)‖ < 1 + margin`` *sideways* onto the volume's horizontal section at the
node's height, the section inflated by ``margin``: with ``ρ = (r − c) / (a, b, c)`` (the node in the
volume's axes), ``ρ_xy ← ρ_xy √((1 + margin)² − ρ_z²) / ‖ρ_xy‖``, the height unchanged. A sample keeps the
side it passes the volume on (the sign of its lateral offset), so the class the model proposes survives;
a node on the axis (``ρ_xy = 0``) is moved along x. Volumes are projected one after the other (exact for
disjoint volumes). The model is not retrained: any trajectory model composes with it.
"""

import torch

from difftraj_ros.core import layout as L

NORM_FLOOR = 1e-9


def project_out_of_volumes(z, centers, semi_axes, margin=0.0):
    """``z (B, K, C)`` physical, with every node moved out of the volumes ``centers (n, 3)``, ``semi_axes
    (n, 3)`` (module docstring)."""
    z = z.clone()
    r = z[..., L.R]
    bound = 1.0 + margin
    for center, axes in zip(torch.as_tensor(centers, dtype=z.dtype, device=z.device),
                            torch.as_tensor(semi_axes, dtype=z.dtype, device=z.device)):
        rho = (r - center) / axes
        inside = torch.linalg.vector_norm(rho, dim=-1) < bound
        lateral = torch.linalg.vector_norm(rho[..., :2], dim=-1, keepdim=True)
        on_axis = lateral < NORM_FLOOR
        direction = torch.where(on_axis, torch.tensor([1.0, 0.0], dtype=z.dtype, device=z.device),
                                rho[..., :2] / lateral.clamp(min=NORM_FLOOR))
        reach = torch.sqrt((bound * bound - rho[..., 2:] ** 2).clamp(min=0.0))
        moved = torch.cat([direction * reach, rho[..., 2:]], dim=-1) * axes + center
        r = torch.where(inside[..., None], moved, r)
    z[..., L.R] = r
    return z


class KeepOutProjection:
    """``P(x̂₀)`` on the pipeline's scaled batch: ``inner`` first (e.g. a
    :class:`~difftraj_ros.composition.projection.DenoisedProjection`, None: none), then the nodes out of
    ``volumes`` (objects with ``center`` and ``semi_axes``, e.g. :class:`~difftraj_ros.vehicle.problem.KeepOut`)
    inflated by ``margin``, in physical units."""

    def __init__(self, pipeline, volumes, margin=0.05, inner=None):
        self.centers = [tuple(v.center) for v in volumes]
        self.semi_axes = [tuple(v.semi_axes) for v in volumes]
        self.margin, self.inner = margin, inner
        self.center = torch.as_tensor(pipeline.scaler.center, dtype=torch.float32, device=pipeline.device)
        self.scale = torch.as_tensor(pipeline.scaler.scale, dtype=torch.float32, device=pipeline.device)

    def __call__(self, x0):
        if self.inner is not None:
            x0 = self.inner(x0)
        if not self.centers:
            return x0
        z = x0 * self.scale.to(x0.dtype) + self.center.to(x0.dtype)
        z = project_out_of_volumes(z, self.centers, self.semi_axes, self.margin)
        return (z - self.center.to(x0.dtype)) / self.scale.to(x0.dtype)

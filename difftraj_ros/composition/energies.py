"""Analytic constraint and cost energies on physical trajectories, differentiable in torch.

Every function takes ``z`` of shape ``(B, K, 17)`` in physical (non-dimensional) units, layout
of ``layout.py``, and returns ``(B,)``. They are written in the paper's energy units; the
composition (``composition.py``) turns them into log-density energies of the diffusion steps.

- glideslope (the paper's Eq. glideslope, relative to the sample's own landing point r_K)::

      violation_k = softplus(tan γ ‖(r_k − r_K)_xy‖ − (r_k − r_K)_z)
      E_constraint = −λ Σ_k violation_k²          (negative, for negation composition)

- landing-site risk (the paper's obstacle energy, risk map R, threshold τ, node weights w_k)::

      E_obstacle = λ Σ_{k ∈ key nodes} w_k max(0, τ − R(x_k, y_k))

  composed by negation, so low-risk key points lower the composed energy.

The two negated terms also come with closed-form gradients ``∇_z E`` of shape ``(B, K, 17)``
(``glideslope_energy_grad``, ``risk_energy_grad``), so a score-form composition needs no autograd
at all (``terms.TrajectoryEnergy.eps``); tests check them against autograd.
"""

import math
import weakref

import torch
from torch.nn import functional as F

from difftraj_ros.core import layout as L

NORM_EPS = 1e-9


def _smooth_norm(v):
    """‖v‖ over the last axis with a differentiable zero."""
    return torch.sqrt((v * v).sum(dim=-1) + NORM_EPS)


def glideslope_violation(z, glideslope_deg):
    """Per-node smooth violation ``(B, K)`` of the glideslope cone with apex at ``r_K``."""
    if not 0.0 <= glideslope_deg < 90.0:
        raise ValueError(f"glideslope angle must be in [0, 90) degrees, got {glideslope_deg}")
    relative = z[:, :, L.R] - z[:, -1:, L.R]
    lateral = _smooth_norm(relative[:, :, :2])
    return F.softplus(math.tan(math.radians(glideslope_deg)) * lateral - relative[:, :, 2])


def glideslope_violated(z, glideslope_deg):
    """Hard check per segment ``(B, K − 1)``: node k (not the landing node) lies outside the cone;
    a non-finite node counts as outside."""
    relative = z[:, :-1, L.R] - z[:, -1:, L.R]
    lateral = torch.linalg.vector_norm(relative[:, :, :2], dim=-1)
    return ~(math.tan(math.radians(glideslope_deg)) * lateral <= relative[:, :, 2])


def glideslope_energy(z, glideslope_deg, penalty=1.0):
    """``E_constraint = −λ Σ_k violation_k²``, ``(B,)``."""
    return -penalty * (glideslope_violation(z, glideslope_deg) ** 2).sum(dim=1)


def glideslope_energy_grad(z, glideslope_deg, penalty=1.0):
    """``∇_z E_constraint``, ``(B, K, C)``: with ``a_k = tan γ ‖d_k,xy‖ − d_k,z``, ``d_k = r_k − r_K``,
    ``∂E/∂a_k = −2λ softplus(a_k) sigmoid(a_k)``; node K collects ``−Σ_k ∂E/∂d_k``."""
    if not 0.0 <= glideslope_deg < 90.0:
        raise ValueError(f"glideslope angle must be in [0, 90) degrees, got {glideslope_deg}")
    tan = math.tan(math.radians(glideslope_deg))
    relative = z[:, :, L.R] - z[:, -1:, L.R]
    lateral = _smooth_norm(relative[:, :, :2])
    a = tan * lateral - relative[:, :, 2]
    d_a = -2.0 * penalty * F.softplus(a) * torch.sigmoid(a)
    d_rel = torch.cat([(d_a * tan / lateral)[..., None] * relative[:, :, :2], -d_a[..., None]], dim=-1)
    grad = torch.zeros_like(z)
    grad[:, :, L.R] = d_rel
    grad[:, -1, L.R] -= d_rel.sum(dim=1)
    return grad


def risk_energy(z, risk_map, nodes, weights, threshold, penalty=1.0):
    """``E_obstacle = λ Σ_k w_k max(0, τ − R(x_k, y_k))`` over ``nodes``, ``(B,)``.

    ``risk_map``: a :class:`~difftraj_ros.core.risk_map.RiskMap`, looked up with :func:`risk_lookup`.
    """
    weights = torch.as_tensor(weights, dtype=z.dtype, device=z.device)
    risk = risk_lookup(risk_map, z[:, list(nodes), L.R_XY])
    return penalty * (weights * torch.relu(threshold - risk)).sum(dim=1)


def risk_energy_grad(z, risk_map, nodes, weights, threshold, penalty=1.0):
    """``∇_z E_obstacle``, ``(B, K, C)``: ``−λ w_k [R < τ] ∇R(x_k, y_k)`` at the key nodes' ``r_xy``."""
    weights = torch.as_tensor(weights, dtype=z.dtype, device=z.device)
    index = torch.as_tensor([k % z.shape[1] for k in nodes], device=z.device)
    risk, d_risk = risk_lookup_grad(risk_map, z[:, index, L.R_XY])
    d_xy = (-penalty * weights * (risk < threshold).to(z.dtype))[..., None] * d_risk
    grad = torch.zeros_like(z)
    grad[:, :, L.R_XY] = grad[:, :, L.R_XY].index_add(1, index, d_xy)
    return grad


# The guidance loop looks a map up at every diffusion step: one tensor copy per map, dtype and device.
_RISK_TENSORS = weakref.WeakKeyDictionary()


def risk_tensor(risk_map, dtype=torch.float64, device="cpu"):
    """``risk_map.risk`` as an ``(H, W)`` torch tensor of ``dtype`` on ``device`` (cached)."""
    tensors = _RISK_TENSORS.setdefault(risk_map, {})
    key = (dtype, torch.device(device))
    if key not in tensors:
        tensors[key] = torch.tensor(risk_map.risk, dtype=dtype, device=device)
    return tensors[key]


def _bilinear(risk_map, xy):
    """Cell corners, fractions and the in-range masks of ``xy (..., 2)`` on the map grid."""
    r = risk_tensor(risk_map, xy.dtype, xy.device)
    height, width = r.shape
    origin = risk_map.origin
    u_raw = (xy[..., 0] - float(origin[0])) / risk_map.resolution - 0.5
    v_raw = (xy[..., 1] - float(origin[1])) / risk_map.resolution - 0.5
    u, v = u_raw.clamp(0, width - 1), v_raw.clamp(0, height - 1)
    # NaN survives the clamp above and casts to an arbitrary index; clamping the index keeps
    # the gather in bounds, and the NaN fraction then carries into the result.
    j0 = u.detach().floor().long().clamp(0, width - 1)
    i0 = v.detach().floor().long().clamp(0, height - 1)
    j1, i1 = (j0 + 1).clamp(max=width - 1), (i0 + 1).clamp(max=height - 1)
    corners = r[i0, j0], r[i0, j1], r[i1, j0], r[i1, j1]
    in_u = (u_raw >= 0) & (u_raw <= width - 1)
    in_v = (v_raw >= 0) & (v_raw <= height - 1)
    x_min, x_max, y_min, y_max = risk_map.extent
    x, y = xy[..., 0], xy[..., 1]
    outside = (x < x_min) | (x > x_max) | (y < y_min) | (y > y_max)   # False for NaN: NaN carries through
    return corners, u - j0.to(u.dtype), v - i0.to(v.dtype), in_u, in_v, outside


def risk_lookup_grad(risk_map, xy):
    """``(R(x, y), ∇R (..., 2))`` of :func:`risk_lookup` in closed form (zero off the map)."""
    (r00, r01, r10, r11), fu, fv, in_u, in_v, outside = _bilinear(risk_map, xy)
    risk = (1 - fv) * ((1 - fu) * r00 + fu * r01) + fv * ((1 - fu) * r10 + fu * r11)
    d_u = ((1 - fv) * (r01 - r00) + fv * (r11 - r10)) * in_u.to(xy.dtype) / risk_map.resolution
    d_v = ((1 - fu) * (r10 - r00) + fu * (r11 - r01)) * in_v.to(xy.dtype) / risk_map.resolution
    grad = torch.where(outside[..., None], torch.zeros_like(xy), torch.stack([d_u, d_v], dim=-1))
    return torch.where(outside, torch.full_like(risk, risk_map.unknown_risk), risk), grad


def risk_lookup(risk_map, xy):
    """Differentiable bilinear ``R(x, y)`` at ``xy (..., 2)`` (floating tensor) → ``(...)``.

    Same values as :meth:`RiskMap.lookup <difftraj_ros.core.risk_map.RiskMap.lookup>`, in ``xy``'s
    dtype and on its device. Points outside the map get its ``unknown_risk`` (zero gradient there);
    NaN gives NaN, without a device sync.
    """
    if not torch.is_floating_point(xy):
        raise TypeError(f"expected a floating-point tensor, got {xy.dtype}")
    if xy.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {tuple(xy.shape)}")
    (r00, r01, r10, r11), fu, fv, _, _, outside = _bilinear(risk_map, xy)
    inside = (1 - fv) * ((1 - fu) * r00 + fu * r01) + fv * ((1 - fu) * r10 + fu * r11)
    return torch.where(outside, torch.full_like(inside, risk_map.unknown_risk), inside)

"""Constraints by construction: closed-form projection of the denoised estimate x̂₀.

At every reverse step the loop (``loop.reverse_process``) forms ``x̂_0 = (x_t − σ_t ε̂) / √ᾱ_t``,
projects it, and steps with the ε that the projected estimate implies,
``ε' = (x_t − √ᾱ_t P(x̂_0)) / σ_t`` (Projected Diffusion Models, Christopher et al. 2024, on x̂₀ rather
than x_t). ``P`` acts on physical trajectories ``z (B, K, 17)``:

- glideslope, per node ``k < K − 1`` with the apex at the sample's own landing node:
  ``d = r_k − r_K``, cone ``‖d_xy‖ ≤ c d_z`` with ``c = cot(γ + tightening)``; outside it, with
  ``a = ‖d_xy‖`` and ``β = (c a + d_z) / (1 + c²)``: ``d ← 0`` if ``β ≤ 0``, else
  ``d_xy ← d_xy c β / a``, ``d_z ← β`` (the nearest point of the cone, Euclidean in ``d``).
  Nodes inside the cone make every straight segment inside (the cone is convex).
- thrust bounds, per node: ``T ← T · clip(‖T‖, T_min, T_max) / ‖T‖``.
- the landing site (optional, before the cone): into the landing box (a clamp of the last node's
  ``r_xy``), then into the disc of sites whose cone holds the start (node 0, which the inpainting
  fixes): ``‖site − r_0,xy‖ ≤ h r_0,z / tan γ`` (``h``: the planner's cone margin), by moving the
  site radially towards ``r_0,xy``. One pass (box, then disc) is not the exact projection onto
  their intersection, but it ends in both when the start lies over the box (the segment from a
  box point to the start stays in the box).

Entries the inpainting fixes are reset after the step as before, so a projected node 0 that the
inpainting holds stays at its state.
"""

import math

import numpy as np
import torch

from difftraj_ros.core import layout as L

NORM_FLOOR = 1e-12


def project_glideslope(z, glideslope_deg, tightening_deg=0.0):
    """``z (B, K, C)`` with nodes ``0..K−2`` moved onto the glideslope cone of node ``K − 1``."""
    angle = glideslope_deg + tightening_deg
    if not 0.0 <= angle < 90.0:
        raise ValueError(f"glideslope angle plus tightening must be in [0, 90) degrees, got {angle}")
    c = 1.0 / math.tan(math.radians(angle)) if angle > 0 else math.inf
    apex = z[:, -1:, L.R]
    d = z[:, :-1, L.R] - apex
    a = torch.linalg.vector_norm(d[..., :2], dim=-1)
    if math.isinf(c):   # a 0° cone is the half-space d_z ≥ 0
        projected = torch.cat([d[..., :2], d[..., 2:].clamp(min=0.0)], dim=-1)
    else:
        beta = ((c * a + d[..., 2]) / (1.0 + c * c)).clamp(min=0.0)
        lateral = d[..., :2] * (c * beta / a.clamp(min=NORM_FLOOR))[..., None]
        projected = torch.cat([lateral, beta[..., None]], dim=-1)
        inside = a <= c * d[..., 2]
        projected = torch.where(inside[..., None], d, projected)
    z = z.clone()
    z[:, :-1, L.R] = apex + projected
    return z


def project_site(z, glideslope_deg, box=None, height_factor=1.0):
    """``z (B, K, C)`` with the landing node's ``r_xy`` clamped into ``box`` ``(x_min, x_max, y_min, y_max)``
    (None: no box), then moved into the disc whose glideslope cone holds node 0 (module docstring)."""
    z = z.clone()
    site = z[:, -1, L.R_XY]
    if box is not None:
        x_min, x_max, y_min, y_max = box
        site = torch.stack([site[:, 0].clamp(x_min, x_max), site[:, 1].clamp(y_min, y_max)], dim=-1)
    start = z[:, 0, L.R]
    radius = (height_factor * (start[:, 2] - z[:, -1, L.R_Z])).clamp(min=0.0) / math.tan(math.radians(glideslope_deg))
    offset = site - start[:, :2]
    distance = torch.linalg.vector_norm(offset, dim=-1)
    shrink = (radius / distance.clamp(min=NORM_FLOOR)).clamp(max=1.0)
    z[:, -1, L.R_XY] = start[:, :2] + offset * shrink[:, None]
    return z


def project_thrust(z, T_min, T_max):
    """``z (B, K, C)`` with every thrust vector's norm clipped to ``[T_min, T_max]``."""
    thrust = z[..., L.T]
    norm = torch.linalg.vector_norm(thrust, dim=-1, keepdim=True)
    z = z.clone()
    z[..., L.T] = thrust * (norm.clamp(T_min, T_max) / norm.clamp(min=NORM_FLOOR))
    return z


class DenoisedProjection:
    """``P(x̂_0)`` on the pipeline's scaled batch: glideslope (``glideslope_deg``, None: off), thrust
    bounds (``thrust_bounds`` ``(T_min, T_max)``, None: off) and, with ``site``, the landing site
    (``landing_box`` and the cone margin ``height_factor``, ``project_site``), in physical units."""

    def __init__(self, pipeline, glideslope_deg=None, thrust_bounds=None, tightening_deg=0.0, site=False,
                 landing_box=None, height_factor=1.0):
        self.glideslope_deg, self.thrust_bounds, self.tightening_deg = glideslope_deg, thrust_bounds, tightening_deg
        self.site, self.landing_box, self.height_factor = site, landing_box, height_factor
        if site and glideslope_deg is None:
            raise ValueError("projecting the landing site needs a glideslope angle")
        self.center = torch.as_tensor(pipeline.scaler.center, dtype=torch.float32, device=pipeline.device)
        self.scale = torch.as_tensor(pipeline.scaler.scale, dtype=torch.float32, device=pipeline.device)

    def __call__(self, x0):
        z = x0 * self.scale.to(x0.dtype) + self.center.to(x0.dtype)
        if self.site:
            z = project_site(z, self.glideslope_deg, self.landing_box, self.height_factor)
        if self.glideslope_deg is not None:
            z = project_glideslope(z, self.glideslope_deg, self.tightening_deg)
        if self.thrust_bounds is not None:
            z = project_thrust(z, *self.thrust_bounds)
        return (z - self.center.to(x0.dtype)) / self.scale.to(x0.dtype)


class SafeSiteSteering:
    """Steers each denoised estimate's landing site towards safe ground: a site on a cell that ``safe (H, W)``
    marks unsafe (risky, outside the landing box, under no reachable cone: the planner decides) moves towards
    the nearest centre of a safe cell whose neighbours are safe too (any safe cell where none is) by at most
    ``step`` (m) per reverse step; sites on safe cells stay.

    It is the risk map's constraint imposed like the glideslope's, on x̂₀ with a bounded move, where a
    gradient of the risk energy has no direction on a plateau and overshoots with few steps (measured with the
    planner's spline model, 4 steps, random obstacle fields: the risk negation at α = 1 left 34 % of the
    samples on risky ground and made them 15x rougher). The grid is ``origin (2,)`` (lower-left corner, m) and
    ``resolution`` (m); the nearest safe cell of every cell is found once (``distance_transform_edt``), so a
    call costs one lookup per sample. ``safe`` must mark at least one cell."""

    def __init__(self, pipeline, safe, origin, resolution, step):
        from scipy.ndimage import binary_erosion, distance_transform_edt
        safe = np.asarray(safe, dtype=bool)
        if not safe.any():
            raise ValueError("no safe cell to steer towards")
        self.origin, self.resolution = np.asarray(origin, float), float(resolution)
        self.step, self.shape, self.safe = float(step), safe.shape, safe
        inner = binary_erosion(safe)   # cell centres a cell inside the safe ground: the bilinear risk there is safe too
        rows, cols = distance_transform_edt(~(inner if inner.any() else safe), return_distances=False,
                                            return_indices=True)
        self.nearest = np.stack([self.origin[0] + (cols + 0.5) * self.resolution,
                                 self.origin[1] + (rows + 0.5) * self.resolution], axis=-1)   # (H, W, 2) m
        self.center = torch.as_tensor(pipeline.scaler.center[L.R_XY], dtype=torch.float32, device=pipeline.device)
        self.scale = torch.as_tensor(pipeline.scaler.scale[L.R_XY], dtype=torch.float32, device=pipeline.device)

    def __call__(self, x0):
        scale, center = self.scale.to(x0.dtype), self.center.to(x0.dtype)
        site = (x0[:, -1, L.R_XY] * scale + center).detach().cpu().numpy().astype(float)
        cell = np.floor((site - self.origin) / self.resolution).astype(int)
        col = np.clip(cell[:, 0], 0, self.shape[1] - 1)
        row = np.clip(cell[:, 1], 0, self.shape[0] - 1)
        on_map = (cell[:, 0] == col) & (cell[:, 1] == row)
        unsafe = ~(on_map & self.safe[row, col])
        if not unsafe.any():
            return x0
        move = self.nearest[row, col] - site
        distance = np.linalg.norm(move, axis=1, keepdims=True)
        moved = site + move * np.minimum(1.0, self.step / np.maximum(distance, NORM_FLOOR))
        site = np.where(unsafe[:, None], moved, site)
        out = x0.clone()
        out[:, -1, L.R_XY] = (torch.as_tensor(site, dtype=x0.dtype, device=x0.device) - center) / scale
        return out

"""Keep-out volumes in the SCvx sub-problem: where they are imposed and their linearization.

Each :class:`~difftraj_ros.vehicle.problem.KeepOut` ``g(r) = ‖H (r − c)‖ ≥ 1`` is imposed at
``2K − 1`` points of the trajectory: the K nodes and the K − 1 interval midpoints of the cubic Hermite
curve through the node positions and velocities, ``p = (r_k + r_{k+1}) / 2 + Δt (v_k − v_{k+1}) / 8``
with ``Δt = σ̄ / (K − 1)`` taken from the reference (so the points are linear in the state; at a
stationary point σ = σ̄). Node-only constraints let a plan cut a volume between two nodes; the midpoints
halve the unchecked arc. About the reference each constraint is linearized (Szmuk & Açıkmeşe; Malyuta
et al. 2022) with a virtual buffer ``b ≥ 0`` penalized in the cost:

    g(p̄) + ∇g(p̄)ᵀ (p − p̄) + b ≥ 1.

``g`` is convex, so its tangent never exceeds it: a point meeting the linearized constraint with
``b = 0`` lies outside the volume. The solver imposes the volumes inflated by ``keep_out_margin``
(:class:`~difftraj_ros.scvx.solver.ScvxSettings`), which leaves room for the arcs between the points.
"""

from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L


def point_weights(K):
    """``(W_r (2K−1, K), W_v (2K−1, K))``: the constrained points are ``W_r r + Δt W_v v`` for node
    positions ``r (K, 3)``, velocities ``v (K, 3)`` and the interval ``Δt``; the nodes first, then the
    midpoints."""
    W_r, W_v = np.zeros((2 * K - 1, K)), np.zeros((2 * K - 1, K))
    W_r[np.arange(K), np.arange(K)] = 1.0
    k = np.arange(K - 1)
    W_r[K + k, k] = W_r[K + k, k + 1] = 0.5
    W_v[K + k, k], W_v[K + k, k + 1] = 0.125, -0.125
    return W_r, W_v


def constrained_points(X, sigma):
    """The ``(2K − 1, 3)`` points of ``X (K, 14)`` with final time ``sigma`` where the volumes are imposed."""
    K = X.shape[0]
    W_r, W_v = point_weights(K)
    return W_r @ X[:, L.R] + sigma / (K - 1) * (W_v @ X[:, L.V])


def intrusion(keep_outs, X, sigma):
    """``(len(keep_outs), 2K − 1)``: ``max(0, 1 − g(p))`` at the constrained points (0 outside)."""
    points = constrained_points(X, sigma)
    return np.array([np.maximum(1.0 - volume.level(points), 0.0) for volume in keep_outs]).reshape(-1, len(points))


@dataclass
class Linearization:
    """The keep-out constraints about a reference, per volume ``i`` and point ``j``:
    ``G_r[i, j] · (W_r r)_j + G_v[i, j] · (W_v v)_j + b_ij ≥ h[i, j]``; ``G_r, G_v (n, 2K−1, 3)``,
    ``h (n, 2K−1)``."""

    G_r: np.ndarray
    G_v: np.ndarray
    h: np.ndarray


def linearize(keep_outs, X_ref, sigma_ref):
    """The :class:`Linearization` of every volume about ``X_ref (K, 14)`` and ``sigma_ref``."""
    points = constrained_points(X_ref, sigma_ref)
    dt = sigma_ref / (X_ref.shape[0] - 1)
    n, P = len(keep_outs), len(points)
    G_r, h = np.zeros((n, P, 3)), np.zeros((n, P))
    for i, volume in enumerate(keep_outs):
        G_r[i] = volume.gradient(points)
        h[i] = 1.0 - volume.level(points) + np.sum(G_r[i] * points, axis=1)
    return Linearization(G_r=G_r, G_v=dt * G_r, h=h)

"""Continuous 6-DoF rigid-body lander dynamics (the paper's Eq. dynamics) and analytic Jacobians.

State ``x = [r(3), v(3), q(4), ω(3), m]`` and control ``u = T_B(3)`` (layout of :mod:`layout`):

    ṙ = v
    v̇ = C_I<-B(q) T_B / m + g
    q̇ = ½ Ω(ω) q               (= ½ q ⊗ (0, ω))
    ω̇ = J⁻¹ (r_T × T_B − ω × J ω)
    ṁ = −α_m ‖T_B‖

All functions broadcast over leading axes: ``x (..., 14)``, ``u (..., 3)``.
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.quaternion import omega_matrix, to_dcm


def _skew(a):
    """Cross-product matrix ``S(a)`` with ``S(a) b = a × b``, ``(..., 3) -> (..., 3, 3)``."""
    S = np.zeros(a.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -a[..., 2], a[..., 1]
    S[..., 1, 0], S[..., 1, 2] = a[..., 2], -a[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -a[..., 1], a[..., 0]
    return S


def _rotation_and_jacobian(q, u):
    """``C(q) u`` and ``∂(C(q) u)/∂q`` for the quadratic form of :func:`quaternion.to_dcm`.

    Written out component by component: this runs at every integration substep.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    u1, u2, u3 = u[..., 0], u[..., 1], u[..., 2]
    Cu = np.empty(u.shape)
    Cu[..., 0] = (1 - 2 * (y * y + z * z)) * u1 + 2 * (x * y - w * z) * u2 + 2 * (x * z + w * y) * u3
    Cu[..., 1] = 2 * (x * y + w * z) * u1 + (1 - 2 * (x * x + z * z)) * u2 + 2 * (y * z - w * x) * u3
    Cu[..., 2] = 2 * (x * z - w * y) * u1 + 2 * (y * z + w * x) * u2 + (1 - 2 * (x * x + y * y)) * u3
    D = np.empty(u.shape[:-1] + (3, 4))
    D[..., 0, 0] = -z * u2 + y * u3
    D[..., 0, 1] = y * u2 + z * u3
    D[..., 0, 2] = -2 * y * u1 + x * u2 + w * u3
    D[..., 0, 3] = -2 * z * u1 - w * u2 + x * u3
    D[..., 1, 0] = z * u1 - x * u3
    D[..., 1, 1] = y * u1 - 2 * x * u2 - w * u3
    D[..., 1, 2] = x * u1 + z * u3
    D[..., 1, 3] = w * u1 - 2 * z * u2 + y * u3
    D[..., 2, 0] = -y * u1 + x * u2
    D[..., 2, 1] = z * u1 + w * u2 - 2 * x * u3
    D[..., 2, 2] = -w * u1 + z * u2 - 2 * y * u3
    D[..., 2, 3] = x * u1 + y * u2
    return Cu, 2.0 * D


def _quaternion_rate_jacobian(q):
    """Ξ(q) with ``q ⊗ (0, ω) = Ξ(q) ω``, ``(..., 4, 3)``."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([-x, -y, -z], -1),
        np.stack([w, -z, y], -1),
        np.stack([z, w, -x], -1),
        np.stack([-y, x, w], -1),
    ], axis=-2)


class LanderDynamics:
    """The vehicle model of a :class:`~difftraj_ros.vehicle.problem.Problem` (J, r_T, α_m, g)."""

    def __init__(self, problem):
        self.J = np.array(problem.J)
        self.r_T = np.array(problem.r_T)
        self.alpha_m = problem.alpha_m
        self.g = np.array(problem.g)
        self._torque_jacobian = _skew(self.r_T) / self.J[:, None]  # J⁻¹ S(r_T)

    def f(self, x, u):
        """ẋ = f(x, u), shape ``(..., 14)``."""
        return self.f_and_jacobians(x, u, jacobians=False)

    def jacobians(self, x, u):
        """``(A, B) = (∂f/∂x, ∂f/∂u)`` with shapes ``(..., 14, 14)`` and ``(..., 14, 3)``."""
        return self.f_and_jacobians(x, u)[1:]

    def f_and_jacobians(self, x, u, jacobians=True):
        """``f``, and with ``jacobians`` also ``A`` and ``B``, sharing the common terms."""
        x, u = np.asarray(x, float), np.asarray(u, float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x, u = np.broadcast_to(x, batch + (L.STATE_DIM,)), np.broadcast_to(u, batch + (3,))
        q, w, m = x[..., L.Q], x[..., L.W], x[..., L.M]
        Cu, dCu_dq = _rotation_and_jacobian(q, u)
        Omega = omega_matrix(w)
        Jw = self.J * w
        norm_u = np.sqrt(np.einsum("...i,...i->...", u, u))
        f = np.empty(batch + (L.STATE_DIM,))
        f[..., L.R] = x[..., L.V]
        f[..., L.V] = Cu / m[..., None] + self.g
        f[..., L.Q] = 0.5 * np.einsum("...ij,...j->...i", Omega, q)
        f[..., L.W] = (np.cross(self.r_T, u) - np.cross(w, Jw)) / self.J
        f[..., L.M] = -self.alpha_m * norm_u
        if not jacobians:
            return f
        A = np.zeros(batch + (L.STATE_DIM, L.STATE_DIM))
        B = np.zeros(batch + (L.STATE_DIM, L.CONTROL_DIM))
        A[..., 0, 3] = A[..., 1, 4] = A[..., 2, 5] = 1.0
        A[..., L.V, L.Q] = dCu_dq / m[..., None, None]
        A[..., L.V, L.M] = -Cu / (m * m)[..., None]
        A[..., L.Q, L.Q] = 0.5 * Omega
        A[..., L.Q, L.W] = 0.5 * _quaternion_rate_jacobian(q)
        A[..., L.W, L.W] = -(_skew(w) * self.J - _skew(Jw)) / self.J[:, None]  # ∂(ω × Jω)/∂ω
        B[..., L.V, :] = to_dcm(q) / m[..., None, None]
        B[..., L.W, :] = self._torque_jacobian
        B[..., L.M, :] = -self.alpha_m * u / np.maximum(norm_u, 1e-12)[..., None]
        return f, A, B

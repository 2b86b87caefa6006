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


def _skew(a):
    """Cross-product matrix ``S(a)`` with ``S(a) b = a × b``, ``(..., 3) -> (..., 3, 3)``."""
    S = np.zeros(a.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -a[..., 2], a[..., 1]
    S[..., 1, 0], S[..., 1, 2] = a[..., 2], -a[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -a[..., 1], a[..., 0]
    return S


def _rotation_jacobian(q, u, out):
    """Write ``∂(C(q) u)/∂q`` for the quadratic form of :func:`quaternion.to_dcm` into ``out (..., 3, 4)``.

    Written out component by component: this runs at every integration substep.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    u1, u2, u3 = u[..., 0], u[..., 1], u[..., 2]
    out[..., 0, 0] = -z * u2 + y * u3
    out[..., 0, 1] = y * u2 + z * u3
    out[..., 0, 2] = -2 * y * u1 + x * u2 + w * u3
    out[..., 0, 3] = -2 * z * u1 - w * u2 + x * u3
    out[..., 1, 0] = z * u1 - x * u3
    out[..., 1, 1] = y * u1 - 2 * x * u2 - w * u3
    out[..., 1, 2] = x * u1 + z * u3
    out[..., 1, 3] = w * u1 - 2 * z * u2 + y * u3
    out[..., 2, 0] = -y * u1 + x * u2
    out[..., 2, 1] = z * u1 + w * u2 - 2 * x * u3
    out[..., 2, 2] = -w * u1 + z * u2 - 2 * y * u3
    out[..., 2, 3] = x * u1 + y * u2
    out *= 2.0


def _dcm(q, out):
    """Write ``C_I<-B(q)`` (:func:`quaternion.to_dcm`) into ``out (..., 3, 3)``."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


def _half_omega(w, out):
    """Write ``½ Ω(ω)`` (``q ⊗ (0, ω) = Ω(ω) q``, :func:`quaternion.omega_matrix`) into ``out (..., 4, 4)``."""
    wx, wy, wz = 0.5 * w[..., 0], 0.5 * w[..., 1], 0.5 * w[..., 2]
    out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = -wx, -wy, -wz
    out[..., 1, 0], out[..., 1, 2], out[..., 1, 3] = wx, wz, -wy
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 3] = wy, -wz, wx
    out[..., 3, 0], out[..., 3, 1], out[..., 3, 2] = wz, wy, -wx


def _half_xi(q, out):
    """Write ``½ Ξ(q)`` (``q ⊗ (0, ω) = Ξ(q) ω``) into ``out (..., 4, 3)``."""
    w, x, y, z = 0.5 * q[..., 0], 0.5 * q[..., 1], 0.5 * q[..., 2], 0.5 * q[..., 3]
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = -x, -y, -z
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = w, -z, y
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = z, w, -x
    out[..., 3, 0], out[..., 3, 1], out[..., 3, 2] = -y, x, w


def _cross(a, b):
    """``a × b`` over the last axis of length 3 (broadcasting), without numpy.cross's overhead."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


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
        """``f``, and with ``jacobians`` also ``A`` and ``B``, sharing the common terms.

        The attitude blocks are written straight into ``A`` and ``B`` (``A_qq = ½ Ω(ω)``,
        ``B_v = C(q) / m``) and ``f`` read back from them: one allocation per output.
        """
        x, u = np.asarray(x, float), np.asarray(u, float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x, u = np.broadcast_to(x, batch + (L.STATE_DIM,)), np.broadcast_to(u, batch + (3,))
        q, w, m = x[..., L.Q], x[..., L.W], x[..., L.M]
        A = np.zeros(batch + (L.STATE_DIM, L.STATE_DIM))
        B = np.zeros(batch + (L.STATE_DIM, L.CONTROL_DIM))
        C, half_omega = B[..., L.V, :], A[..., L.Q, L.Q]
        _dcm(q, C)
        _half_omega(w, half_omega)
        Cu = np.einsum("...ij,...j->...i", C, u)
        Jw = self.J * w
        norm_u = np.sqrt(np.einsum("...i,...i->...", u, u))
        f = np.empty(batch + (L.STATE_DIM,))
        f[..., L.R] = x[..., L.V]
        f[..., L.V] = Cu / m[..., None] + self.g
        f[..., L.Q] = np.einsum("...ij,...j->...i", half_omega, q)
        f[..., L.W] = (_cross(self.r_T, u) - _cross(w, Jw)) / self.J
        f[..., L.M] = -self.alpha_m * norm_u
        if not jacobians:
            return f
        A[..., 0, 3] = A[..., 1, 4] = A[..., 2, 5] = 1.0
        _rotation_jacobian(q, u, A[..., L.V, L.Q])
        A[..., L.V, L.Q] /= m[..., None, None]
        A[..., L.V, L.M] = -Cu / (m * m)[..., None]
        _half_xi(q, A[..., L.Q, L.W])
        A[..., L.W, L.W] = -(_skew(w) * self.J - _skew(Jw)) / self.J[:, None]  # ∂(ω × Jω)/∂ω
        B[..., L.V, :] /= m[..., None, None]
        B[..., L.W, :] = self._torque_jacobian
        B[..., L.M, :] = -self.alpha_m * u / np.maximum(norm_u, 1e-12)[..., None]
        return f, A, B

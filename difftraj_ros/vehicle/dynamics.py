"""Continuous 6-DoF rigid-body lander dynamics (the paper's Eq. dynamics) and analytic Jacobians.

State ``x = [r(3), v(3), q(4), ω(3), m]`` and control ``u = T_B(3)`` (layout of :mod:`layout`):

    ṙ = v
    v̇ = C_I<-B(q) T_B / m + g
    q̇ = ½ Ω(ω) q               (= ½ q ⊗ (0, ω))
    ω̇ = J⁻¹ (r_T × T_B − ω × J ω)
    ṁ = −α_m ‖T_B‖

All functions broadcast over leading axes: ``x (..., 14)``, ``u (..., 3)``. The component writers
below (``_dcm``, ``_rotation_jacobian``, …) define the terms; :class:`LanderDynamics` evaluates them
through their coefficient tensors (one RK4 stage of the 19-interval discretization: 24 array
operations, ~75 µs, where writing the terms out took ~80 operations, ~250 µs).
"""

import math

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
    """Write ``∂(C(q) u)/∂q`` for the quadratic form of :func:`quaternion.to_dcm` into ``out (..., 3, 4)``."""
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


def _linear_coefficients(function, dim):
    """``T (dim, out)`` with ``function(a) = a @ T`` for a linear ``function`` of a ``(dim,)`` vector
    (its values on the unit vectors; exact, the coefficients are small dyadic numbers)."""
    return np.stack([np.ravel(function(e)) for e in np.eye(dim)])


def _bilinear_coefficients(function, dim_a, dim_b):
    """``T (dim_a · dim_b, out)`` with ``function(a, b) = (a ⊗ b) @ T`` for a bilinear ``function``."""
    return np.stack([np.ravel(function(a, b)) for a in np.eye(dim_a) for b in np.eye(dim_b)])


def _written(writer, shape):
    """The array that ``writer(..., out)`` (one of the ``_dcm``-style writers) produces for one input."""
    def value(*args):
        out = np.zeros(shape)
        writer(*args, out)
        return out
    return value


# The quaternion terms as coefficient tensors of the writers above, so that a batch costs a handful
# of matrix products instead of ~60 elementwise operations (the writers stay the definition).
_DCM_QUADRATIC = _bilinear_coefficients(  # (q ⊗ q) → C(q) − I by polarization of the quadratic form
    lambda a, b: (_written(_dcm, (3, 3))(a + b) - _written(_dcm, (3, 3))(a - b)) / 4.0, 4, 4)
_ROTATION_JACOBIAN = _bilinear_coefficients(_written(_rotation_jacobian, (3, 4)), 4, 3)   # (q ⊗ u) → ∂(Cu)/∂q
_HALF_OMEGA = _linear_coefficients(_written(_half_omega, (4, 4)), 3)                        # ω → ½ Ω(ω)
_HALF_XI = _linear_coefficients(_written(_half_xi, (4, 3)), 4)                              # q → ½ Ξ(q)
_QUATERNION_RATE = _bilinear_coefficients(lambda q, w: _written(_half_xi, (4, 3))(q) @ w, 4, 3)  # (q ⊗ ω) → q̇


_U_AND_Q = np.r_[L.STATE_DIM:L.CHANNELS, L.Q]  # columns of [x, u] that multiply q in the features


class LanderDynamics:
    """The vehicle model of a :class:`~difftraj_ros.vehicle.problem.Problem` (J, r_T, α_m, g).

    Evaluated as products of features of ``(x, u)`` with constant coefficient tensors, a few
    array operations per batch whatever its size: every entry of ``D = [A | B] = ∂f/∂(x, u)`` but
    ``A_vm = −C(q) u / m²`` and ``B_m = −α_m u / ‖u‖`` is linear in ``[(q ⊗ u) / m, (q ⊗ q) / m, 1 / m,
    ω, q]`` (plus the constants ``A_rv = I`` and ``B_ω = J⁻¹ S(r_T)``), and then ``f = (D ⊙ F) [x; u] + g``:
    with ``F`` zero on ``A_vq``, ``A_vm``, ``A_qω`` and ½ on ``A_ωω`` (Euler's theorem for the quadratic
    ``J⁻¹ (ω × Jω)``), ``f_r = v``, ``f_v = C u / m + g``, ``f_q = ½ Ω(ω) q``,
    ``f_ω = J⁻¹ (r_T × u − ω × Jω)`` and ``f_m = −α_m ‖u‖``.
    """

    def __init__(self, problem):
        self.J = np.array(problem.J)
        self.r_T = np.array(problem.r_T)
        self.alpha_m = problem.alpha_m
        self.g = np.array(problem.g)
        J, n, p = self.J, L.STATE_DIM, L.CONTROL_DIM
        blocks = np.zeros((4 * 7 + 1 + 3 + 4, n, n + p))   # one block per feature
        by_q_u = blocks[:28].reshape(4, 7, n, n + p)      # q ⊗ [u, q] / m
        by_q_u[:, :3, L.V, L.Q] = _ROTATION_JACOBIAN.reshape(4, 3, 3, 4)          # → A_vq
        by_q_u[:, 3:, L.V, n:] = _DCM_QUADRATIC.reshape(4, 4, 3, 3)               # → B_v = C / m
        blocks[28, L.V, n:] = np.eye(3)                                           # 1 / m
        blocks[29:32, L.Q, L.Q] = _HALF_OMEGA.reshape(3, 4, 4)                    # ω → A_qq = ½ Ω(ω)
        blocks[29:32, L.W, L.W] = [-(_skew(e) * J - _skew(J * e)) / J[:, None] for e in np.eye(3)]  # −∂(ω × Jω)/∂ω
        blocks[32:, L.Q, L.W] = _HALF_XI.reshape(4, 4, 3)                         # q → A_qω = ½ Ξ(q)
        self._D_linear = blocks.reshape(len(blocks), -1)
        constant = np.zeros((n, n + p))
        constant[L.R, L.V] = np.eye(3)
        constant[L.W, n:] = _skew(self.r_T) / J[:, None]
        self._D_constant = constant.ravel()
        self._f_part = np.ones((n, n + p))
        self._f_part[L.V, :n] = self._f_part[L.Q, L.W] = 0.0
        self._f_part[L.W, L.W] = 0.5
        self._g = np.zeros(n)
        self._g[L.V] = self.g

    def f(self, x, u):
        """ẋ = f(x, u), shape ``(..., 14)``."""
        return self.f_and_jacobian(x, u)[0]

    def jacobians(self, x, u):
        """``(A, B) = (∂f/∂x, ∂f/∂u)`` with shapes ``(..., 14, 14)`` and ``(..., 14, 3)``."""
        return self.f_and_jacobians(x, u)[1:]

    def f_and_jacobians(self, x, u):
        """``(f, A, B)``; ``A`` and ``B`` are views of :meth:`f_and_jacobian`'s ``D = [A | B]``."""
        f, D = self.f_and_jacobian(x, u)
        return f, D[..., :L.STATE_DIM], D[..., L.STATE_DIM:]

    def f_and_jacobian(self, x, u):
        """``f (..., 14)`` and ``D = [A | B] (..., 14, 17)`` for ``x (..., 14)``, ``u (..., 3)`` (broadcast)."""
        x, u = np.asarray(x, float), np.asarray(u, float)
        if x.ndim == 2 and u.shape == (x.shape[0], L.CONTROL_DIM):
            return self.batch(x, u)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        count = math.prod(batch)
        f, D = self.batch(np.broadcast_to(x, batch + (L.STATE_DIM,)).reshape(count, L.STATE_DIM),
                          np.broadcast_to(u, batch + (L.CONTROL_DIM,)).reshape(count, L.CONTROL_DIM))
        return f.reshape(batch + f.shape[1:]), D.reshape(batch + D.shape[1:])

    def batch(self, x, u):
        """:meth:`f_and_jacobian` for ``x (N, 14)`` and ``u (N, 3)``: the hot path of the discretization."""
        n = L.STATE_DIM
        count = x.shape[0]
        q, m = x[:, L.Q], x[:, L.M, None]
        xu = np.concatenate([x, u], axis=1)
        features = np.concatenate([(q[:, :, None] * xu[:, None, _U_AND_Q]).reshape(count, 28),
                                   np.ones((count, 1))], axis=1) / m
        D = np.concatenate([features, x[:, L.W], q], axis=1) @ self._D_linear
        D += self._D_constant
        D = D.reshape(count, n, n + L.CONTROL_DIM)
        norm_u = np.sqrt(np.einsum("ni,ni->n", u, u))[:, None]
        D[:, L.M, n:] = -self.alpha_m * u / np.maximum(norm_u, 1e-12)
        f = (D * self._f_part @ xu[:, :, None])[:, :, 0]
        f += self._g
        D[:, L.V, L.M] = (self.g - f[:, L.V]) / m                            # −C u / m²
        return f, D

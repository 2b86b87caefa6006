"""First-order-hold discretization of the free-final-time dynamics, all intervals at once.

Time is dilated, ``t = σ τ`` with ``τ ∈ [0, 1]`` and ``σ = t_f``, so ``dx/dτ = σ f(x, u)``.
The thrust is a first-order hold between nodes: on interval k,
``u(τ) = λ⁻(τ) u_k + λ⁺(τ) u_{k+1}``. Linearizing the flow map of interval k about the reference
gives the paper's discrete dynamics (Eq. dynamics1):

    x_{k+1} ≈ A_k x_k + B⁻_k u_k + B⁺_k u_{k+1} + Σ_k σ + z_k

Instead of inverting the state-transition matrix, the sensitivities are integrated directly
from the variational equations, starting from zero at τ_k:

    Φ' = σ A Φ,   B⁻' = σ A B⁻ + σ B λ⁻,   B⁺' = σ A B⁺ + σ B λ⁺,   Σ' = σ A Σ + f

with ``A = ∂f/∂x``, ``B = ∂f/∂u``; then ``z_k = x(τ_{k+1}) − Φ x_k − B⁻ u_k − B⁺ u_{k+1} − Σ σ``.
Integration is classical RK4 with a fixed number of substeps, vectorized over intervals.
"""

from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L


@dataclass
class Discretization:
    """Per-interval matrices, first axis ``K − 1``.

    ``A (K-1, 14, 14)``, ``B_minus`` and ``B_plus (K-1, 14, 3)``, ``Sigma (K-1, 14)``,
    ``z (K-1, 14)``; ``x_next (K-1, 14)`` is the nonlinear flow from each node, so
    ``defects = X[1:] − x_next``.
    """

    A: np.ndarray
    B_minus: np.ndarray
    B_plus: np.ndarray
    Sigma: np.ndarray
    z: np.ndarray
    x_next: np.ndarray


def discretize(dynamics, X, U, sigma, substeps=4):
    """FOH discretization about ``X (K, 14)``, ``U (K, 3)``, ``σ = t_f``."""
    K = X.shape[0]
    n, p = L.STATE_DIM, L.CONTROL_DIM
    dtau = 1.0 / (K - 1)
    u0, u1 = U[:-1], U[1:]
    # Augmented state per interval: x and the sensitivity block P = [Φ | B⁻ | B⁺ | Σ].
    x = X[:-1].copy()
    P = np.zeros((K - 1, n, n + 2 * p + 1))
    P[:, :, :n] = np.eye(n)

    def rhs(x, P, s):
        """Derivatives at fraction ``s`` of the interval (λ⁺ = s)."""
        u = (1.0 - s) * u0 + s * u1
        f, A, B = dynamics.f_and_jacobians(x, u)
        dP = sigma * (A @ P)
        dP[:, :, n:n + p] += sigma * (1.0 - s) * B
        dP[:, :, n + p:n + 2 * p] += sigma * s * B
        dP[:, :, -1] += f
        return sigma * f, dP

    h = 1.0 / substeps
    for i in range(substeps):
        s = i * h
        k1x, k1P = rhs(x, P, s)
        k2x, k2P = rhs(x + 0.5 * h * dtau * k1x, P + 0.5 * h * dtau * k1P, s + 0.5 * h)
        k3x, k3P = rhs(x + 0.5 * h * dtau * k2x, P + 0.5 * h * dtau * k2P, s + 0.5 * h)
        k4x, k4P = rhs(x + h * dtau * k3x, P + h * dtau * k3P, s + h)
        x = x + h * dtau / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        P = P + h * dtau / 6.0 * (k1P + 2 * k2P + 2 * k3P + k4P)

    A = P[:, :, :n]
    B_minus = P[:, :, n:n + p]
    B_plus = P[:, :, n + p:n + 2 * p]
    Sigma = P[:, :, -1]
    z = (x - np.einsum("kij,kj->ki", A, X[:-1]) - np.einsum("kij,kj->ki", B_minus, u0)
         - np.einsum("kij,kj->ki", B_plus, u1) - Sigma * sigma)
    return Discretization(A, B_minus, B_plus, Sigma, z, x)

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
    """FOH discretization about ``X (K, 14)``, ``U (K, 3)``, ``σ = t_f``, with ``substeps`` RK4 steps
    per interval.

    The state and the sensitivities are one array ``Y = [P | x] (K−1, 14, 25)``; with the carrier
    ``[P 0; ∂u 0]``, ``∂u = ∂u/∂(x_k, u_k, u_{k+1}, σ) = [0 | λ⁻ I | λ⁺ I | 0]``, one batched product
    ``[A | B] @ carrier = A P + B ∂u`` gives every variational right-hand side at once.
    """
    K = X.shape[0]
    n, p = L.STATE_DIM, L.CONTROL_DIM
    c = n + 2 * p + 1                            # columns of P
    h = 1.0 / (K - 1) / substeps                 # RK4 step in τ
    fractions = np.arange(2 * substeps + 1) / (2 * substeps)       # λ⁺ at every RK4 stage
    u_stage = U[:-1] + fractions[:, None, None] * (U[1:] - U[:-1])   # (stages, K−1, 3) FOH thrust
    Y = np.zeros((K - 1, n, c + 1))
    Y[:, :, :n] = np.eye(n)
    Y[:, :, c] = X[:-1]
    carrier = np.zeros((K - 1, n + p, c + 1))
    lam_minus, lam_plus = carrier[:, n:, n:n + p], carrier[:, n:, n + p:n + 2 * p]

    def rhs(Y, stage):
        """``dY/dτ`` at fraction ``s = fractions[stage]`` of the interval (λ⁺ = s, λ⁻ = 1 − s)."""
        s = fractions[stage]
        f, D = dynamics.batch(Y[:, :, c], u_stage[stage])
        carrier[:, :n, :c] = Y[:, :, :c]
        lam_minus[:] = (1.0 - s) * IDENTITY_3
        lam_plus[:] = s * IDENTITY_3
        dY = D @ carrier                         # [σ A P + σ B ∂u | 0] once scaled
        dY[:, :, c - 1] += f / sigma             # Σ' = σ A Σ + f
        dY[:, :, c] = f                          # x' = σ f
        dY *= sigma
        return dY

    for i in range(substeps):
        k1 = rhs(Y, 2 * i)
        k2 = rhs(Y + 0.5 * h * k1, 2 * i + 1)
        k3 = rhs(Y + 0.5 * h * k2, 2 * i + 1)
        k4 = rhs(Y + h * k3, 2 * i + 2)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= h / 6.0
        Y += k2
    P, x = Y[:, :, :c], Y[:, :, c].copy()
    z = x - np.einsum("kij,kj->ki", P, np.concatenate([X[:-1], U[:-1], U[1:], np.full((K - 1, 1), sigma)], axis=1))
    return Discretization(P[:, :, :n], P[:, :, n:n + p], P[:, :, n + p:n + 2 * p], P[:, :, -1], z, x)


IDENTITY_3 = np.eye(3)

"""Affine (diagonal) scaling of the SCvx variables to O(1) ranges.

The sub-problem is posed in scaled variables ``x̂ = x / s_x``, ``û = u / s_u``, ``σ̂ = σ / s_σ``
and ``ν̂ = ν / s_x`` (Malyuta et al. 2022, §"variable scaling"; Reynolds 2020). The scales are
the magnitudes each quantity reaches on the problem, so that one trust-region weight and one
virtual-control weight mean the same thing on every channel and every Table 2 draw:

- position: the largest coordinate of the start and the landing site (at least 1),
- velocity: the largest initial velocity component (at least 1),
- attitude: 1 (unit quaternion), body rate: ``ω_max`` (rad per unit time),
- mass: ``m_wet``, thrust: ``T_max``, final time: the problem's ``t_f_guess``.

The scales depend on the problem only, never on the initial guess, so a solve restarted from a
solution measures its steps (and its stationarity) in the same metric as the solve that found it.
"""

from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L


@dataclass(frozen=True)
class Scaling:
    """Scales ``x (14,)``, ``u (3,)`` (all ``T_max``) and ``sigma`` (scalar), physical = scale × scaled."""

    x: np.ndarray
    u: np.ndarray
    sigma: float

    @classmethod
    def of(cls, problem):
        """The scaling of :mod:`scaling`'s rules for ``problem``."""
        x = np.ones(L.STATE_DIM)
        box = problem.box
        site = problem.landing_site or (max(abs(box.x_min), abs(box.x_max)), max(abs(box.y_min), abs(box.y_max)))
        x[L.R] = max(1.0, float(np.max(np.abs(problem.r0))), float(np.max(np.abs(site))))
        x[L.V] = max(1.0, float(np.max(np.abs(problem.v0))))
        x[L.W] = problem.w_max
        x[L.M] = problem.m_wet
        return cls(x=x, u=np.full(L.CONTROL_DIM, problem.T_max), sigma=float(problem.t_f_guess))

    def scale(self, X, U, sigma):
        """``(X̂ (K, 14), Û (K, 3), σ̂)`` from physical ``X, U, σ``."""
        return X / self.x, U / self.u, sigma / self.sigma

    def step(self, X, U, sigma, X_ref, U_ref, sigma_ref):
        """Largest scaled change ``max(max_k ‖(δx̂_k, δû_k)‖∞, |δσ̂|)`` between two iterates."""
        node = max(float(np.max(np.abs(X - X_ref) / self.x)), float(np.max(np.abs(U - U_ref) / self.u)))
        return max(node, abs(sigma - sigma_ref) / self.sigma)

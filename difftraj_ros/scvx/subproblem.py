"""The convex sub-problem solved at every SCvx iteration (the paper's Eqs. cost_function – trust_regions),
what both backends share: its structure key, its statement and its result.

About the reference ``(x̄, ū, σ̄)`` with the FOH discretization of :mod:`discretization`, in the
scaled variables of :mod:`scaling` (hats), the sub-problem is

    minimize    φ(x, σ) + w_ν ‖ν̂‖₁ + w_Δ (Σ_k ‖(x̂_k − x̄̂_k, û_k − ū̂_k)‖₂² + (σ̂ − σ̄̂)²)
    subject to  x_{k+1} = A_k x_k + B⁻_k u_k + B⁺_k u_{k+1} + Σ_k σ + z_k + s_x ⊙ ν̂_k,
                boundary conditions, m_k ≥ m_dry, ‖u_k‖ ≤ T_max, cos γ_max ‖u_k‖ ≤ u_k,z,
                d_k · u_k ≥ T_min, ‖q_k,xy‖ ≤ sin(θ_max / 2), ‖ω_k‖ ≤ ω_max,
                σ_low ≤ σ ≤ σ_high, the landing box (free site), the glideslope (nodes 0 … K−2)

with ``[σ_low, σ_high] = [t_f,min, t_f,max] ∩ [(1 − c) σ̄, (1 + c) σ̄]`` (``c = t_f_step``, 0.4: a hard
trust region on t_f alone, which damps the early t_f overshoots and is inactive at a stationary
point) and ``φ = σ`` (minimum time) or, for minimum fuel, ``∫‖T‖dt = (m_wet − m_K)/α_m`` by the trapezoidal
rule over the nodes, ``φ = σ Σ_k w_k ‖u_k‖ / (K−1)`` (:func:`fuel_cost`), modelled convexly as
``Σ_k c_k ‖u_k‖ + g (σ − σ̄)`` with ``c_k = σ̄ w_k / (K−1)``, ``g = Σ_k w_k ‖ū_k‖ / (K−1)``
(:func:`fuel_model`): exact at the reference and convex in the thrust. (Linearizing ``−m_K`` instead
makes lateral thrust look free to the model, ``d_k · u_k < ‖u_k‖``, and the iterates chatter.) The trust region
is the penalized one of PTR (Reynolds 2020): the quadratic proximal term in *scaled* variables,
no hard radius. The only non-convex constraint, ``T_min ≤ ‖u_k‖``, is linearized as
``d_k · u_k ≥ T_min`` with the unit direction ``d_k = ū_k / ‖ū_k‖``; by Cauchy–Schwarz any
``u_k`` meeting it meets the original bound.

Keep-out volumes (:mod:`keep_outs`) add, per volume and constrained point, the linearized
``g(p̄) + ∇g(p̄)ᵀ (p − p̄) + b ≥ 1`` with a buffer ``b ≥ 0`` and ``w_b Σ b`` in the cost
(``keep_out_weight``); ``linear_cost`` then includes that term.

Backends: :mod:`clarabel_backend` (the matrices assembled directly, Clarabel's own API: the
default) and :mod:`cvxpy_backend` (the same problem stated in cvxpy, DPP-compiled once). Both import
this module; they are chosen by :func:`~difftraj_ros.scvx.solver.make_subproblem`, which this module
does not import, so ``scvx/`` is a DAG.
"""

from dataclasses import dataclass

import numpy as np

# Clarabel's gap and feasibility tolerances in both backends: 1e-7 instead of its 1e-8 takes ~8 % less
# time per sub-problem, with the same iteration counts and optima on the 66-draw benchmark (README).
CLARABEL_TOLERANCES = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}


def clarabel_tolerances(tolerance=None):
    """Clarabel's gap and feasibility tolerances: :data:`CLARABEL_TOLERANCES`, or all three at
    ``tolerance`` (an inexact sub-problem far from the SCvx optimum, :class:`~solver.ScvxSettings`)."""
    return dict(CLARABEL_TOLERANCES) if tolerance is None else dict.fromkeys(CLARABEL_TOLERANCES, float(tolerance))


@dataclass(frozen=True)
class Structure:
    """What changes the shape of the SOCP (everything else is a number loaded per problem)."""

    K: int
    objective: str
    free_site: bool
    free_attitude: bool
    glideslope: bool
    keep_outs: int = 0

    @classmethod
    def of(cls, problem):
        return cls(problem.K, problem.objective, problem.landing_site is None, problem.q0 is None,
                   problem.glideslope_deg is not None, len(problem.keep_outs))


@dataclass
class SubproblemResult:
    """A sub-problem's solution in physical units: ``X (K, 14)``, ``U (K, 3)``, ``σ``, ``ν (K−1, 14)``;
    ``linear_cost`` is the convex model ``φ + w_ν ‖ν̂‖₁ + w_b Σ b`` (no proximal term). Only ``status`` on failure."""

    status: str
    X: np.ndarray = None
    U: np.ndarray = None
    sigma: float = None
    nu: np.ndarray = None
    linear_cost: float = None
    ipm_iterations: int = None


def trapezoid_weights(K):
    """``w (K,)``: 1 inside, ½ at both ends (the trapezoidal rule on K uniform nodes, times K − 1)."""
    w = np.ones(K)
    w[[0, -1]] = 0.5
    return w


def fuel_cost(U, sigma):
    """``∫‖T‖dt ≈ σ Σ_k w_k ‖u_k‖ / (K−1)`` for ``U (K, 3)`` and ``σ = t_f``."""
    K = U.shape[0]
    return float(sigma * trapezoid_weights(K) @ np.linalg.norm(U, axis=1) / (K - 1))


def fuel_model(U_ref, sigma_ref):
    """``(c (K,), g, offset)`` of the convex model ``Σ_k c_k ‖u_k‖ + g σ + offset`` of :func:`fuel_cost`
    about ``(ū, σ̄)``: equal to it at the reference, with the same derivative in σ."""
    K = U_ref.shape[0]
    w = trapezoid_weights(K) / (K - 1)
    g = float(w @ np.linalg.norm(U_ref, axis=1))
    return sigma_ref * w, g, -g * sigma_ref


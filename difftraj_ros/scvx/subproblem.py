"""The convex SOCP solved at every SCvx iteration (the paper's Eqs. cost_function – trust_regions).

Built once per problem *structure* (K, objective, free landing site, free initial attitude,
glideslope on/off) with cvxpy Parameters for every number that changes between problems or
iterations, so the problem is DPP: cvxpy compiles it once and Clarabel re-solves it with new
parameter values. The only non-convex constraint, ``T_min ≤ ‖u_k‖``, is linearized as
``d_k · u_k ≥ T_min`` with the unit direction ``d_k = ū_k / ‖ū_k‖`` passed in as its own
Parameter (computing it inside the expression would break DPP). By Cauchy–Schwarz, any ``u_k``
meeting the linearized bound meets the original one.

Trust region: a hard radius, ``‖(x_k − x̄_k, u_k − ū_k)‖₂ ≤ η`` per node and
``|σ − σ̄| ≤ c_σ η``, which the SCvx ratio test adapts, plus the paper's soft penalty
``w_Δ (Σ_k ‖(δx_k, δu_k)‖² + δσ²)`` that keeps steps short where the cost is flat.
"""

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from difftraj_ros.core import layout as L


@dataclass(frozen=True)
class Structure:
    """What changes the shape of the SOCP (everything else is a Parameter value)."""

    K: int
    objective: str
    free_site: bool
    free_attitude: bool
    glideslope: bool

    @classmethod
    def of(cls, problem):
        return cls(problem.K, problem.objective, problem.landing_site is None, problem.q0 is None,
                   problem.glideslope_deg is not None)


@dataclass
class SubproblemResult:
    status: str
    X: np.ndarray = None
    U: np.ndarray = None
    sigma: float = None
    nu: np.ndarray = None
    linear_cost: float = None


class Subproblem:
    """The parameterized SOCP for one :class:`Structure`."""

    def __init__(self, structure, virtual_control_weight, t_f_bounds, sigma_radius_scale):
        self.structure = s = structure
        K, n, p = s.K, L.STATE_DIM, L.CONTROL_DIM
        self.w_nu = virtual_control_weight
        X, U = cp.Variable((K, n)), cp.Variable((K, p))
        sigma, nu = cp.Variable(), cp.Variable((K - 1, n))
        P = self.params = {
            # [A_k | B⁻_k | B⁺_k] stacked over k: one Parameter, one value assignment per iteration.
            "dynamics": cp.Parameter(((K - 1) * n, n + 2 * p)),
            "Sigma": cp.Parameter((K - 1, n)),
            "z": cp.Parameter((K - 1, n)),
            "X_ref": cp.Parameter((K, n)),
            "U_ref": cp.Parameter((K, p)),
            "sigma_ref": cp.Parameter(),
            "thrust_dir": cp.Parameter((K, p)),
            "eta": cp.Parameter(nonneg=True),
            "w_delta": cp.Parameter(nonneg=True),
            "x0": cp.Parameter(n),
            "x_final": cp.Parameter(n - 1),  # r, v, q, ω at the last node (mass free)
            "m_dry": cp.Parameter(),
            "T_min": cp.Parameter(),
            "T_max": cp.Parameter(nonneg=True),
            "cos_gimbal": cp.Parameter(nonneg=True),
            "tilt_bound": cp.Parameter(nonneg=True),
            "w_max": cp.Parameter(nonneg=True),
        }
        initial = [i for i in range(n) if not (s.free_attitude and i in range(6, 10))]
        constraints = [X[0, initial] == P["x0"][initial], U[K - 1, 0:2] == 0]
        if s.free_site:
            P["box_low"], P["box_high"] = cp.Parameter(2), cp.Parameter(2)
            constraints += [X[K - 1, 2:13] == P["x_final"][2:],
                            X[K - 1, 0:2] >= P["box_low"], X[K - 1, 0:2] <= P["box_high"]]
        else:
            constraints.append(X[K - 1, :13] == P["x_final"])
        constraints += [
            X[k + 1] == P["dynamics"][k * n:(k + 1) * n, :] @ cp.hstack([X[k], U[k], U[k + 1]])
            + P["Sigma"][k] * sigma + P["z"][k] + nu[k]
            for k in range(K - 1)
        ]
        # Auxiliary step variables keep the penalty DPP (a Parameter times a parameter-free term).
        step, step_sigma = cp.Variable((K, n + p)), cp.Variable()
        constraints += [step == cp.hstack([X - P["X_ref"], U - P["U_ref"]]), step_sigma == sigma - P["sigma_ref"]]
        thrust_norm = cp.norm(U, 2, axis=1)
        constraints += [
            X[:, L.M] >= P["m_dry"],
            thrust_norm <= P["T_max"],
            P["cos_gimbal"] * thrust_norm <= U[:, 2],
            cp.sum(cp.multiply(P["thrust_dir"], U), axis=1) >= P["T_min"],
            cp.norm(X[:, 7:9], 2, axis=1) <= P["tilt_bound"],
            cp.norm(X[:, L.W], 2, axis=1) <= P["w_max"],
            cp.norm(step, 2, axis=1) <= P["eta"],
            cp.abs(step_sigma) <= sigma_radius_scale * P["eta"],
            sigma >= t_f_bounds[0], sigma <= t_f_bounds[1],
        ]
        if s.glideslope:
            P["tan_glideslope"] = cp.Parameter(nonneg=True)
            landing = X[K - 1, 0:2]
            constraints.append(
                P["tan_glideslope"] * cp.norm(X[:, 0:2] - cp.vstack([landing] * K), 2, axis=1) <= X[:, 2])
        # Minimum fuel as ∫‖T‖dt = (m_wet − m_K)/α_m, on the scale of t_f; the constant goes in offset.
        P["fuel_weight"] = cp.Parameter(nonneg=True)
        objective = sigma if s.objective == "time" else -P["fuel_weight"] * X[K - 1, L.M]
        self.objective_offset = 0.0
        self.model_cost = objective + self.w_nu * cp.sum(cp.abs(nu))
        proximal = P["w_delta"] * (cp.sum_squares(step) + cp.square(step_sigma))
        self.problem = cp.Problem(cp.Minimize(self.model_cost + proximal), constraints)
        assert self.problem.is_dcp(dpp=True), "subproblem must be DPP"
        self.X, self.U, self.sigma, self.nu = X, U, sigma, nu

    def set_problem(self, problem):
        """Load a problem's boundary conditions and bounds into the Parameters."""
        P = self.params
        P["x0"].value = problem.x0
        P["x_final"].value = problem.final_state(problem.landing_site or (0.0, 0.0))  # free site: x, y unused
        P["m_dry"].value = problem.m_dry
        P["T_min"].value = problem.T_min
        P["T_max"].value = problem.T_max
        P["cos_gimbal"].value = max(problem.cos_gimbal_max, 0.0)
        P["tilt_bound"].value = problem.tilt_bound
        P["w_max"].value = problem.w_max
        if self.structure.objective == "fuel":
            P["fuel_weight"].value = 1.0 / problem.alpha_m
            self.objective_offset = problem.m_wet / problem.alpha_m
        if self.structure.free_site:
            x_min, x_max, y_min, y_max = problem.landing_box
            P["box_low"].value, P["box_high"].value = np.array([x_min, y_min]), np.array([x_max, y_max])
        if self.structure.glideslope:
            P["tan_glideslope"].value = problem.tan_glideslope

    def set_reference(self, X_ref, U_ref, sigma_ref, disc, eta, w_delta):
        """Load the linearization about the reference and the trust-region radius."""
        P = self.params
        P["dynamics"].value = np.concatenate([disc.A, disc.B_minus, disc.B_plus], axis=2).reshape(P["dynamics"].shape)
        P["Sigma"].value, P["z"].value = disc.Sigma, disc.z
        P["X_ref"].value, P["U_ref"].value, P["sigma_ref"].value = X_ref, U_ref, sigma_ref
        norms = np.linalg.norm(U_ref, axis=1, keepdims=True)
        fallback = np.array([0.0, 0.0, 1.0])
        P["thrust_dir"].value = np.where(norms > 1e-9, U_ref / np.maximum(norms, 1e-9), fallback)
        P["eta"].value = eta
        P["w_delta"].value = w_delta

    def solve(self, **solver_options):
        try:
            with warnings.catch_warnings():  # "optimal_inaccurate" is reported through the status
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **solver_options)
        except cp.error.SolverError as exc:
            return SubproblemResult(status=f"solver_error: {exc}")
        status = self.problem.status
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return SubproblemResult(status=status)
        return SubproblemResult(status=status, X=self.X.value.copy(), U=self.U.value.copy(),
                                sigma=float(self.sigma.value), nu=self.nu.value.copy(),
                                linear_cost=float(self.model_cost.value) + self.objective_offset)

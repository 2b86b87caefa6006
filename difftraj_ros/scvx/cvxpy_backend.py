"""The SCvx sub-problem (:mod:`subproblem`) stated in cvxpy and solved by Clarabel through it.

Built once per problem *structure* with cvxpy Parameters for every number that changes between
problems or iterations, so the problem is DPP: cvxpy compiles it once (~0.4 s) and re-solves it
with new parameter values. The unit thrust directions of the linearized ``T_min`` bound are their
own Parameter (computing them inside the expression would break DPP); the scales enter as
Parameters multiplying variables (``s ⊙ x̂`` is DPP, ``s ⊙ (x − x̄)`` is not). The keep-out rows
(:mod:`keep_outs`) take their gradients as Parameters, the one for the velocities already multiplied by
``Δt`` (a product of two Parameters would break DPP).
"""

import warnings

import cvxpy as cp
import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import keep_outs as KO
from difftraj_ros.scvx.subproblem import SubproblemResult, clarabel_tolerances, fuel_model


def _parameters(K, n, p):
    """The Parameters of the SOCP over ``K`` nodes, ``n`` states and ``p`` controls, by name."""
    return {
        # [A_k | B⁻_k | B⁺_k] stacked over k: one Parameter, one value assignment per iteration.
        "dynamics": cp.Parameter(((K - 1) * n, n + 2 * p)),
        "Sigma": cp.Parameter((K - 1, n)),
        "z": cp.Parameter((K - 1, n)),
        "X_ref": cp.Parameter((K, n)),       # scaled
        "U_ref": cp.Parameter((K, p)),       # scaled
        "sigma_ref": cp.Parameter(),         # scaled
        "thrust_dir": cp.Parameter((K, p)),
        "w_delta": cp.Parameter(nonneg=True),
        "sigma_low": cp.Parameter(), "sigma_high": cp.Parameter(),
        "scale_x": cp.Parameter(n, pos=True),
        "inverse_scale_x": cp.Parameter(n, pos=True),
        "inverse_scale_u": cp.Parameter(p, pos=True),
        "inverse_scale_sigma": cp.Parameter(pos=True),
        "x0": cp.Parameter(n),
        "x_final": cp.Parameter(n - 1),  # r, v, q, ω at the last node (mass free)
        "m_dry": cp.Parameter(),
        "T_min": cp.Parameter(),
        "T_max": cp.Parameter(nonneg=True),
        "cos_gimbal": cp.Parameter(nonneg=True),
        "tilt_bound": cp.Parameter(nonneg=True),
        "w_max": cp.Parameter(nonneg=True),
    }


class CvxpySubproblem:
    """The parameterized SOCP for one :class:`~subproblem.Structure`."""

    def __init__(self, structure, virtual_control_weight):
        self.structure = s = structure
        K, n, p = s.K, L.STATE_DIM, L.CONTROL_DIM
        self.w_nu = virtual_control_weight
        X, U, sigma = cp.Variable((K, n)), cp.Variable((K, p)), cp.Variable()
        nu_h = cp.Variable((K - 1, n))                           # scaled virtual control
        P = self.params = _parameters(K, n, p)
        rows = lambda v, count: np.ones((count, 1)) @ cp.reshape(v, (1, v.shape[0]), order="C")  # noqa: E731
        nu = cp.multiply(rows(P["scale_x"], K - 1), nu_h)
        initial = [i for i in range(n) if not (s.free_attitude and i in range(L.Q.start, L.Q.stop))]
        constraints = [X[0, initial] == P["x0"][initial], U[K - 1, L.T_XY.start - n:L.T_XY.stop - n] == 0]
        if s.free_site:
            P["box_low"], P["box_high"] = cp.Parameter(2), cp.Parameter(2)
            constraints += [X[K - 1, L.TOUCHDOWN] == P["x_final"][L.TOUCHDOWN],
                            X[K - 1, L.R_XY] >= P["box_low"], X[K - 1, L.R_XY] <= P["box_high"]]
        else:
            constraints.append(X[K - 1, :L.M] == P["x_final"])
        constraints += [
            X[k + 1] == P["dynamics"][k * n:(k + 1) * n, :] @ cp.hstack([X[k], U[k], U[k + 1]])
            + P["Sigma"][k] * sigma + P["z"][k] + nu[k]
            for k in range(K - 1)
        ]
        thrust_norm = cp.norm(U, 2, axis=1)
        constraints += [
            X[:, L.M] >= P["m_dry"],
            thrust_norm <= P["T_max"],
            P["cos_gimbal"] * thrust_norm <= U[:, 2],
            cp.sum(cp.multiply(P["thrust_dir"], U), axis=1) >= P["T_min"],
            cp.norm(X[:, L.Q_XY], 2, axis=1) <= P["tilt_bound"],
            cp.norm(X[:, L.W], 2, axis=1) <= P["w_max"],
            sigma >= P["sigma_low"], sigma <= P["sigma_high"],
        ]
        if s.glideslope:
            P["tan_glideslope"] = cp.Parameter(nonneg=True)
            landing = X[K - 1, L.R_XY]
            constraints.append(P["tan_glideslope"] * cp.norm(X[:K - 1, L.R_XY] - cp.vstack([landing] * (K - 1)), 2,
                                                             axis=1) <= X[:K - 1, L.R_Z])
        buffer_cost = self._keep_out_constraints(X, constraints)
        if s.objective == "time":
            objective = sigma
        else:  # the convex fuel model Σ cₖ ‖uₖ‖ + g σ (+ offset) of subproblem.fuel_model
            P["fuel_node_weight"], P["fuel_sigma_weight"] = cp.Parameter(K, nonneg=True), cp.Parameter(nonneg=True)
            objective = P["fuel_node_weight"] @ thrust_norm + P["fuel_sigma_weight"] * sigma
        self.objective_offset = 0.0
        self.model_cost = objective + self.w_nu * cp.sum(cp.abs(nu_h)) + buffer_cost
        # The scaled step as auxiliary variables keeps the penalty DPP (a Parameter times a parameter-free term).
        step_x, step_u, step_sigma = cp.Variable((K, n)), cp.Variable((K, p)), cp.Variable()
        constraints += [step_x == cp.multiply(rows(P["inverse_scale_x"], K), X) - P["X_ref"],
                        step_u == cp.multiply(rows(P["inverse_scale_u"], K), U) - P["U_ref"],
                        step_sigma == P["inverse_scale_sigma"] * sigma - P["sigma_ref"]]
        proximal = P["w_delta"] * (cp.sum_squares(step_x) + cp.sum_squares(step_u) + cp.square(step_sigma))
        self.problem = cp.Problem(cp.Minimize(self.model_cost + proximal), constraints)
        assert self.problem.is_dcp(dpp=True), "subproblem must be DPP"
        self.X, self.U, self.sigma, self.nu = X, U, sigma, nu

    def _keep_out_constraints(self, X, constraints):
        """Append the linearized keep-outs of ``structure.keep_outs`` volumes to ``constraints``; returns
        the buffers' cost ``w_b Σ b`` (0 without volumes)."""
        n, K = self.structure.keep_outs, self.structure.K
        if n == 0:
            return 0.0
        P, points = self.params, 2 * K - 1
        W_r, W_v = KO.point_weights(K)
        P["keep_out_weight"] = cp.Parameter(nonneg=True)
        buffers = cp.Variable((n, points), nonneg=True)
        p_r, p_v = W_r @ X[:, L.R], W_v @ X[:, L.V]
        for i in range(n):
            P[f"keep_out_G_r{i}"], P[f"keep_out_G_v{i}"] = cp.Parameter((points, 3)), cp.Parameter((points, 3))
            P[f"keep_out_h{i}"] = cp.Parameter(points)
            constraints.append(cp.sum(cp.multiply(P[f"keep_out_G_r{i}"], p_r) + cp.multiply(P[f"keep_out_G_v{i}"], p_v),
                                      axis=1) + buffers[i] >= P[f"keep_out_h{i}"])
        return P["keep_out_weight"] * cp.sum(buffers)

    def set_problem(self, problem, scaling, keep_outs=(), keep_out_weight=0.0):
        """Load a problem's boundary conditions, bounds and scaling into the Parameters; ``keep_outs``:
        the volumes as imposed (``structure.keep_outs`` of them), their buffers weighted ``keep_out_weight``."""
        P = self.params
        self.scaling, self.keep_outs = scaling, tuple(keep_outs)
        if len(self.keep_outs) != self.structure.keep_outs:
            raise ValueError(f"expected {self.structure.keep_outs} keep-out volumes, got {len(self.keep_outs)}")
        if self.keep_outs:
            P["keep_out_weight"].value = float(keep_out_weight)
        P["scale_x"].value, P["inverse_scale_x"].value = scaling.x, 1.0 / scaling.x
        P["inverse_scale_u"].value, P["inverse_scale_sigma"].value = 1.0 / scaling.u, 1.0 / scaling.sigma
        P["x0"].value = problem.x0
        P["x_final"].value = problem.final_state(problem.landing_site or (0.0, 0.0))  # free site: x, y unused
        P["m_dry"].value = problem.m_dry
        P["T_min"].value = problem.T_min
        P["T_max"].value = problem.T_max
        P["cos_gimbal"].value = max(problem.cos_gimbal_max, 0.0)
        P["tilt_bound"].value = problem.tilt_bound
        P["w_max"].value = problem.w_max
        if self.structure.free_site:
            box = problem.box
            P["box_low"].value, P["box_high"].value = np.array([box.x_min, box.y_min]), np.array([box.x_max, box.y_max])
        if self.structure.glideslope:
            P["tan_glideslope"].value = problem.tan_glideslope

    def set_reference(self, X_ref, U_ref, sigma_ref, disc, w_delta, sigma_bounds):
        """Load the linearization about the reference, the proximal weight ``w_Δ`` and this
        iteration's ``(low, high)`` bounds on σ."""
        P = self.params
        P["dynamics"].value = np.concatenate([disc.A, disc.B_minus, disc.B_plus], axis=2).reshape(P["dynamics"].shape)
        P["Sigma"].value, P["z"].value = disc.Sigma, disc.z
        P["X_ref"].value, P["U_ref"].value, P["sigma_ref"].value = self.scaling.scale(X_ref, U_ref, sigma_ref)
        norms = np.linalg.norm(U_ref, axis=1, keepdims=True)
        P["thrust_dir"].value = np.where(norms > 1e-9, U_ref / np.maximum(norms, 1e-9), np.array([0.0, 0.0, 1.0]))
        P["w_delta"].value = w_delta
        P["sigma_low"].value, P["sigma_high"].value = sigma_bounds
        if self.keep_outs:
            lin = KO.linearize(self.keep_outs, X_ref, sigma_ref)
            for i in range(len(self.keep_outs)):
                P[f"keep_out_G_r{i}"].value, P[f"keep_out_G_v{i}"].value = lin.G_r[i], lin.G_v[i]
                P[f"keep_out_h{i}"].value = lin.h[i]
        if self.structure.objective == "fuel":
            node_weight, sigma_weight, self.objective_offset = fuel_model(U_ref, sigma_ref)
            P["fuel_node_weight"].value, P["fuel_sigma_weight"].value = node_weight, sigma_weight

    def solve(self, tolerance=None):
        """``tolerance``: Clarabel's gap and feasibility tolerances, default the tight ones."""
        try:
            with warnings.catch_warnings():  # "optimal_inaccurate" is reported through the status
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **clarabel_tolerances(tolerance))
        except cp.error.SolverError as exc:
            return SubproblemResult(status=f"solver_error: {exc}")
        status = self.problem.status
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return SubproblemResult(status=status)
        return SubproblemResult(status=status, X=self.X.value.copy(), U=self.U.value.copy(),
                                sigma=float(self.sigma.value), nu=self.nu.value.copy(),
                                linear_cost=float(self.model_cost.value) + self.objective_offset,
                                ipm_iterations=self.problem.solver_stats.num_iters)

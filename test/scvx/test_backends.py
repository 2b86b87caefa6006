"""The two sub-problem backends (difftraj_ros.scvx.clarabel_backend, cvxpy_backend) solve the same SOCP."""

import dataclasses

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import solver as scvx
from difftraj_ros.scvx.discretization import discretize
from difftraj_ros.scvx.scaling import Scaling
from difftraj_ros.scvx.solver import make_subproblem
from difftraj_ros.scvx.subproblem import Structure
from difftraj_ros.vehicle.dynamics import LanderDynamics
from difftraj_ros.vehicle.problem import KeepOut, Problem

# A firmer proximal term than the default makes the minimizer well determined: with w_Δ = 0.02 an
# objective within the solvers' tolerance (1e-7) leaves flat directions free by ~sqrt(1e-7 / w_Δ).
PARITY_TRUST_PENALTY = 1.0

VARIANTS = {
    "time": {},
    "fuel": {"objective": "fuel"},
    "free_site": {"landing_site": None, "landing_box": (-1.0, 0.5, -1.0, 0.5)},
    "glideslope": {"glideslope_deg": 20.0},
    "free_attitude": {"q0": None},
    # a tower the straight line from (2, 2, 4) to the origin crosses
    "keep_out": {"keep_outs": (KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0)),)},
}


def _one_subproblem(backend, problem, settings, X, U, sigma, disc):
    sub = make_subproblem(backend, Structure.of(problem), settings.virtual_control_weight)
    sub.set_problem(problem, Scaling.of(problem), problem.keep_outs, settings.keep_out_weight)
    sub.set_reference(X, U, sigma, disc, PARITY_TRUST_PENALTY, ((1 - settings.t_f_step) * sigma, 2 * sigma))
    return sub.solve()


@pytest.mark.parametrize("variant", VARIANTS)
def test_backends_solve_the_same_subproblem(variant):
    """From the same reference (the straight-line guess, far from feasible, so every cone and the
    virtual control are exercised) both backends return the same minimizer and model cost."""
    problem = Problem(**VARIANTS[variant])
    settings = scvx.ScvxSettings()
    guess, sigma = scvx.straight_line_guess(problem)
    X, U = guess[:, L.STATE], guess[:, L.CONTROL]
    disc = discretize(LanderDynamics(problem), X, U, sigma, settings.rk4_substeps)
    a = _one_subproblem("clarabel", problem, settings, X, U, sigma, disc)
    b = _one_subproblem("cvxpy", problem, settings, X, U, sigma, disc)
    assert a.status == "optimal" and b.status == "optimal", (a.status, b.status)
    scale = Scaling.of(problem)
    np.testing.assert_allclose(a.X / scale.x, b.X / scale.x, rtol=0, atol=1e-3)   # ~3 sqrt(1e-7 / w_Δ)
    np.testing.assert_allclose(a.U / scale.u, b.U / scale.u, rtol=0, atol=1e-3)
    assert a.sigma == pytest.approx(b.sigma, abs=1e-5)
    assert a.linear_cost == pytest.approx(b.linear_cost, rel=1e-5)


def test_backends_give_the_same_solution(default_solution):
    """A whole solve with every sub-problem tight follows the same iterates with both backends to the
    same optimum (to within the stationarity tolerance in the scaled variables, where the optimum is
    flat). With the inexact early sub-problems of the defaults the iterates may part slightly
    (the two statements' loose solutions differ) but reach the same optimum."""
    problem, default = default_solution
    tight = scvx.ScvxSettings(inexact_tolerance=0.0)
    sol = scvx.solve(problem, settings=tight)
    other = scvx.solve(problem, settings=dataclasses.replace(tight, backend="cvxpy"))
    assert other.converged and other.iterations == sol.iterations, (other.reason, other.iterations, sol.iterations)
    assert other.t_f == pytest.approx(sol.t_f, abs=1e-5)
    scale = Scaling.of(problem)
    assert np.max(np.abs(other.trajectory - sol.trajectory) / np.append(scale.x, scale.u)) <= tight.tol_step
    other_default = scvx.solve(problem, settings=scvx.ScvxSettings(backend="cvxpy"))
    assert other_default.converged and other_default.t_f == pytest.approx(default.t_f, rel=1e-3)
    assert sol.t_f == pytest.approx(default.t_f, rel=1e-3)


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_an_inexact_subproblem_takes_fewer_ipm_iterations_and_the_next_is_tight_again(backend):
    """``solve(tolerance)`` loosens Clarabel's tolerances for that solve only (the Clarabel backend
    updates its persistent solver's settings both ways)."""
    problem = Problem()
    settings = scvx.ScvxSettings()
    guess, sigma = scvx.straight_line_guess(problem)
    X, U = guess[:, L.STATE], guess[:, L.CONTROL]
    disc = discretize(LanderDynamics(problem), X, U, sigma, settings.rk4_substeps)
    sub = make_subproblem(backend, Structure.of(problem), settings.virtual_control_weight)
    sub.set_problem(problem, Scaling.of(problem), problem.keep_outs, settings.keep_out_weight)
    sub.set_reference(X, U, sigma, disc, PARITY_TRUST_PENALTY, ((1 - settings.t_f_step) * sigma, 2 * sigma))
    tight, loose, again = sub.solve(), sub.solve(1e-3), sub.solve()
    assert tight.status == loose.status == again.status == "optimal"
    assert loose.ipm_iterations < tight.ipm_iterations == again.ipm_iterations
    assert loose.sigma == pytest.approx(tight.sigma, rel=1e-2)

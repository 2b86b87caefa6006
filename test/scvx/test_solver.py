"""The SCvx solver (difftraj_ros.scvx.solver): convergence, objectives, structure variants, warm start, API."""

import json
from pathlib import Path

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, load_yaml
from difftraj_ros.scvx import reference
from difftraj_ros.scvx import solver as scvx
from difftraj_ros.scvx.scaling import Scaling
from difftraj_ros.scvx.subproblem import Structure
from difftraj_ros.scvx.time_estimate import initial_t_f
from difftraj_ros.vehicle import feasibility as F
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

CONFIG = Path(__file__).resolve().parents[2] / "config"
HISTORY_KEYS = {"cost", "model_cost", "t_f", "virtual_control", "defect", "step", "predicted_decrease",
                "ipm_iterations"}


def test_sampled_problems_are_well_posed(sampled_solutions):
    assert len(sampled_solutions) == 6
    assert all(problem.thrust_to_weight >= 1.5 for problem, _ in sampled_solutions.values())
    # the filter is not vacuous: the same stream also holds weaker vehicles, which were skipped
    skipped = set(range(max(sampled_solutions))) - set(sampled_solutions)
    assert skipped
    assert all(ProblemDistribution().sample(problem_rng(7, i)).thrust_to_weight < 1.5 for i in skipped)


def test_sampled_problem_converges(sampled_index, sampled_solutions):
    problem, sol = sampled_solutions[sampled_index]
    settings = scvx.ScvxSettings()
    assert sol.converged, f"{sol.reason} after {sol.iterations} iterations; t_f = {sol.t_f}"
    assert sol.reason == "converged"
    assert 1 <= sol.iterations <= settings.max_iterations
    assert settings.t_f_min <= sol.t_f <= settings.t_f_max
    assert sol.trajectory.shape == (problem.K, L.CHANNELS)
    last = sol.history[-1]
    assert last["defect"] <= settings.tol_defect
    # stationary: the proximal gradient w_Δ·step is as small as tol_step allows at the nominal w_Δ
    assert last["step"] * last["trust_penalty"] <= settings.tol_step * settings.trust_penalty * (1 + 1e-12)


def test_default_problem_solves(default_solution):
    problem, sol = default_solution
    assert sol.converged, sol.reason
    assert sol.reason == "converged"
    assert 0 < sol.fuel < problem.m_wet - problem.m_dry
    np.testing.assert_allclose(sol.trajectory[0, :L.STATE_DIM], problem.x0, atol=1e-8)
    np.testing.assert_allclose(sol.trajectory[-1, L.R], [*problem.landing_site, 0.0], atol=1e-8)


def test_fuel_objective_uses_no_more_fuel_than_minimum_time(default_solution, variant_solutions):
    """The min-time trajectory is feasible for the min-fuel problem, so min-fuel refinement started
    from it must not burn more (SCvx is a local method: compare from the same starting point)."""
    problem, time_sol = default_solution
    fuel_problem, fuel_sol = variant_solutions["fuel"]
    assert fuel_sol.converged, fuel_sol.reason
    refined = scvx.solve(fuel_problem, initial_guess=time_sol.trajectory, t_f_guess=time_sol.t_f)
    assert refined.converged, refined.reason
    assert refined.fuel <= time_sol.fuel + 1e-4, (
        f"min-fuel refinement burns {refined.fuel:.6f} > min-time solution's {time_sol.fuel:.6f}")


@pytest.mark.parametrize("variant", ["free_site", "tight_box"])
def test_free_landing_site_ends_inside_box(variant, variant_solutions):
    problem, sol = variant_solutions[variant]
    assert sol.converged, sol.reason
    x_min, x_max, y_min, y_max = problem.landing_box
    x, y, z = sol.trajectory[-1, L.R]
    assert x_min - 1e-6 <= x <= x_max + 1e-6 and y_min - 1e-6 <= y <= y_max + 1e-6, (x, y)
    assert abs(z) <= 1e-6  # dynamic feasibility of these solutions: test_feasibility.py


def test_tight_box_moves_the_landing_point(variant_solutions):
    """The tight box excludes where the free-site solution lands, so its constraint is exercised."""
    free_end = variant_solutions["free_site"][1].trajectory[-1, 0:2]
    box_problem, box_sol = variant_solutions["tight_box"]
    x_min, x_max, y_min, y_max = box_problem.landing_box
    assert not (x_min <= free_end[0] <= x_max and y_min <= free_end[1] <= y_max), free_end
    assert box_sol.converged


def test_glideslope_is_respected(variant_solutions):
    problem, sol = variant_solutions["glideslope"]
    assert sol.converged, sol.reason
    assert F.constraint_violations(problem, sol.trajectory)["glideslope"] <= 1e-6


def test_free_initial_attitude(variant_solutions):
    problem, sol = variant_solutions["free_attitude"]
    assert problem.q0 is None
    assert sol.converged, sol.reason
    assert F.constraint_violations(problem, sol.trajectory)["initial_state"] <= 1e-6
    assert abs(np.linalg.norm(sol.trajectory[0, L.Q]) - 1.0) <= 1e-3


def test_infeasible_problem_is_reported_not_converged():
    problem = Problem(T_max=0.5, T_min=0.3, m_wet=3.0)   # thrust-to-weight 0.17: cannot stop the descent
    assert problem.thrust_to_weight < 1
    sol = scvx.solve(problem)
    assert sol.converged is False
    assert isinstance(sol.reason, str) and sol.reason and sol.reason != "converged"
    assert sol.trajectory.shape == (problem.K, L.CHANNELS)


def test_a_stalled_solve_ends_early_as_infeasible():
    # thrust-to-weight 0.83: the defects cycle around 0.3-0.7 and never fall (docs/scvx.md)
    problem = Problem(T_max=2.5)
    sol = scvx.solve(problem)
    assert not sol.converged and sol.reason.startswith("infeasible: defect stalled"), sol.reason
    assert 2 * scvx.ScvxSettings().stall_window <= sol.iterations < scvx.ScvxSettings().max_iterations
    short = scvx.solve(problem, settings=scvx.ScvxSettings(stall_window=3))   # a warm refinement's window
    assert short.reason.startswith("infeasible: defect stalled") and 6 <= short.iterations < sol.iterations


@pytest.mark.parametrize("defects, stalled", [
    ([1.0] * 19, None),                                      # too few iterations to judge
    ([1.0] * 10 + [0.95] * 10, 0.95),                        # less than a 10 % decrease: stalled
    ([1.0] * 10 + [0.85] * 10, None),                        # a 15 % decrease: still progressing
    ([1.0] * 10 + [1e-5] * 10, None),                        # a big decrease
    ([1e-4] * 20, None),                                     # below STALL_DEFECT x tol_defect: never a stall
])
def test_the_stall_test(defects, stalled):
    assert scvx._stalled(defects, scvx.STALL_DEFECT * scvx.ScvxSettings().tol_defect, 10) == stalled


def _stationarity_check(problem, cold):
    """Converged means stationary: the sub-problem solved about the solution gives it back, so a
    solve started there stops at once and moves nothing. (The restart first projects the guess,
    renormalizing the quaternions; along the optimum's flat directions that may cost one more
    iteration, never a change of the objective.)"""
    assert cold.converged, cold.reason
    settings = scvx.ScvxSettings()
    again = scvx.solve(problem, initial_guess=cold.trajectory, t_f_guess=cold.t_f)
    assert again.converged and again.iterations <= 2, (again.reason, again.iterations)
    assert abs(reference.objective(problem, again) / reference.objective(problem, cold) - 1) <= 1e-4
    scale = Scaling.of(problem)
    moved = np.abs(again.trajectory - cold.trajectory) / np.append(scale.x, scale.u)
    assert moved.max() <= 2 * settings.tol_step, moved.max()


def test_default_solution_is_stationary(default_solution):
    _stationarity_check(*default_solution)


def test_sampled_solution_is_stationary(sampled_index, sampled_solutions):
    _stationarity_check(*sampled_solutions[sampled_index])


def test_default_solve_reaches_the_reference_optimum(default_solution):
    """The default solve lands within 0.5 % of the long, tight, restarted reference solve."""
    problem, sol = default_solution
    best = reference.reference_solve(problem, restarts=1)
    assert best.converged, best.reason
    assert reference.feasible(problem, sol)
    assert sol.t_f <= best.t_f * 1.005, (sol.t_f, best.t_f)


@pytest.mark.parametrize("make_bad", [
    lambda Z: Z[:-1],                          # K - 1 nodes
    lambda Z: Z[:, :L.STATE_DIM],              # no thrust channels
    lambda Z: Z.T,
    lambda Z: np.where(np.arange(Z.size).reshape(Z.shape) == 40, np.nan, Z),
    lambda Z: np.where(np.arange(Z.size).reshape(Z.shape) == 7, np.inf, Z),
], ids=["short", "no-thrust", "transposed", "nan", "inf"])
def test_bad_initial_guess_raises(make_bad):
    problem = Problem()
    guess, _ = scvx.straight_line_guess(problem)
    with pytest.raises(ValueError):
        scvx.solve(problem, initial_guess=make_bad(guess))


def test_history_records_each_iteration(default_solution):
    _, sol = default_solution
    assert len(sol.history) == sol.iterations
    for entry in sol.history:
        assert HISTORY_KEYS <= entry.keys(), entry.keys()
        assert all(np.isfinite(entry[key]) for key in HISTORY_KEYS), entry
        assert entry["step"] >= 0 and entry["virtual_control"] >= 0 and entry["defect"] >= 0
    last = sol.history[-1]
    assert last["defect"] <= scvx.ScvxSettings().tol_defect
    assert last["virtual_control"] <= 1e-4
    assert sol.history[0]["defect"] > last["defect"]  # the straight-line guess is not dynamically feasible
    json.dumps(sol.to_dict())  # serializable as-is


def test_only_early_subproblems_are_inexact(default_solution, sampled_solutions):
    """A sub-problem is solved at ``inexact_tolerance`` exactly when the last step was above
    ``inexact_above × tol_step`` (the first one always): the last, which stops the solve, is tight."""
    settings = scvx.ScvxSettings()
    threshold = settings.inexact_above * settings.tol_step
    for _, sol in [default_solution, *sampled_solutions.values()]:
        if not sol.converged:
            continue
        inexact = [entry["inexact"] for entry in sol.history]
        assert inexact[0] and not inexact[-1], inexact
        assert inexact[1:] == [entry["step"] > threshold for entry in sol.history[:-1]]
        assert all(entry["ipm_iterations"] > 0 for entry in sol.history)


def test_a_failed_inexact_subproblem_is_solved_again_tight(monkeypatch):
    """An inexact sub-problem that Clarabel does not solve is retried at the tight tolerances (here every
    inexact one fails): the solve goes on as if it had been tight from the start."""
    from difftraj_ros.scvx.clarabel_backend import ClarabelSubproblem
    from difftraj_ros.scvx.subproblem import SubproblemResult

    solve = ClarabelSubproblem.solve
    monkeypatch.setattr(ClarabelSubproblem, "solve", lambda self, tolerance=None: (
        SubproblemResult(status="maxiterations") if tolerance is not None else solve(self)))
    problem = Problem()
    sol = scvx.solve(problem)
    tight = scvx.solve(problem, settings=scvx.ScvxSettings(inexact_tolerance=0.0))
    assert sol.converged and not any(entry["inexact"] for entry in sol.history)
    assert sol.iterations == tight.iterations and sol.t_f == tight.t_f


def test_timings_are_consistent(default_solution, sampled_solutions):
    for _, sol in [default_solution, *sampled_solutions.values()]:
        assert sol.time_discretize_s > 0 and sol.time_solve_s > 0
        assert sol.time_discretize_s + sol.time_solve_s <= sol.solve_time_s


def test_estimate_t_f_of_solution(default_solution, sampled_solutions):
    for problem, sol in [default_solution, *sampled_solutions.values()]:
        assert scvx.estimate_t_f(sol.trajectory) == pytest.approx(sol.t_f, rel=0.05), problem


def test_estimate_t_f_is_exact_for_constant_acceleration():
    K, t_f = 11, 4.0
    t = np.linspace(0.0, t_f, K)[:, None]
    Z = np.zeros((K, L.CHANNELS))
    a, v0 = np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.5, -2.0])
    Z[:, L.R], Z[:, L.V] = v0 * t + 0.5 * a * t ** 2, v0 + a * t
    assert scvx.estimate_t_f(Z) == pytest.approx(t_f, rel=1e-12)


def test_straight_line_guess_meets_boundary_conditions():
    problem = Problem()
    Z, t_f = scvx.straight_line_guess(problem)
    assert Z.shape == (problem.K, L.CHANNELS) and t_f == initial_t_f(problem)
    np.testing.assert_allclose(Z[0, :L.STATE_DIM], problem.x0)
    np.testing.assert_allclose(Z[-1, L.R], [*problem.landing_site, 0.0])
    np.testing.assert_allclose(Z[-1, L.V], problem.v_f)
    np.testing.assert_allclose(np.linalg.norm(Z[:, L.Q], axis=1), 1.0)
    norms = np.linalg.norm(Z[:, L.T], axis=1)
    assert np.all(norms >= problem.T_min - 1e-12) and np.all(norms <= problem.T_max + 1e-12)


def test_project_guess_imposes_boundary_conditions_and_thrust_bounds(rng):
    problem = Problem(landing_site=(1.0, -0.5))
    Z = rng.standard_normal((problem.K, L.CHANNELS)) * 3.0
    original = Z.copy()
    P = scvx.project_guess(problem, Z)
    np.testing.assert_allclose(P[0, :L.STATE_DIM], problem.x0)
    np.testing.assert_allclose(P[-1, L.R], [1.0, -0.5, 0.0])
    np.testing.assert_allclose(P[-1, L.V], problem.v_f)
    np.testing.assert_allclose(P[-1, L.Q], problem.q_f)
    np.testing.assert_allclose(P[-1, 14:16], 0.0)
    np.testing.assert_allclose(np.linalg.norm(P[:, L.Q], axis=1), 1.0)
    norms = np.linalg.norm(P[:, L.T], axis=1)
    assert np.all(norms >= problem.T_min - 1e-12) and np.all(norms <= problem.T_max + 1e-12)
    np.testing.assert_array_equal(P[1:-1, L.R], Z[1:-1, L.R])  # interior positions untouched
    np.testing.assert_array_equal(Z, original)  # input not modified in place
    np.testing.assert_array_equal(scvx.project_guess(problem, Z), P)


def test_fuel_solve_reaches_its_reference_optimum(variant_solutions):
    """Minimum fuel, too, stops at (within 0.5 % of) the reference optimum, and stationary."""
    problem, sol = variant_solutions["fuel"]
    assert sol.converged, sol.reason
    best = reference.reference_solve(problem, restarts=1)
    assert best.converged, best.reason
    assert sol.fuel <= best.fuel * 1.005, (sol.fuel, best.fuel)
    _stationarity_check(problem, sol)


def test_settings_file_holds_the_defaults():
    assert load_yaml(scvx.ScvxSettings, CONFIG / "scvx.yaml") == scvx.ScvxSettings()


@pytest.mark.parametrize("changes, name", [
    ({"backend": "ecos"}, "backend"),
    ({"trust_penalty": 0.0}, "trust_penalty"),
    ({"trust_penalty_fuel": -1.0}, "trust_penalty_fuel"),
    ({"max_iterations": 2.5}, "max_iterations"),
    ({"tol_step": float("nan")}, "tol_step"),
    ({"t_f_min": 5.0, "t_f_max": 4.0}, "t_f_min"),
    ({"rk4_substeps": 0}, "rk4_substeps"),
    ({"t_f_step": 1.0}, "t_f_step"),
    ({"inexact_tolerance": 1.0}, "inexact_tolerance"),
    ({"inexact_tolerance": -1e-3}, "inexact_tolerance"),
    ({"inexact_above": 0.5}, "inexact_above"),
])
def test_bad_settings_are_refused_by_name(changes, name):
    with pytest.raises(ConfigError, match=name):
        scvx.ScvxSettings(**changes)


def test_projected_guess_thrust_lies_in_the_gimbal_cone_and_the_bounds():
    problem = Problem()
    guess = np.zeros((problem.K, L.CHANNELS))
    guess[:, L.Q] = (1.0, 0.0, 0.0, 0.0)
    guess[:, L.T] = np.random.default_rng(0).normal(size=(problem.K, 3)) * 3.0   # many point down or sideways
    thrust = scvx.project_guess(problem, guess)[:, L.T]
    norms = np.linalg.norm(thrust, axis=1)
    assert np.all(thrust[:, 2] >= problem.cos_gimbal_max * norms - 1e-12)
    assert np.all((norms >= problem.T_min - 1e-12) & (norms <= problem.T_max + 1e-12))


def test_the_subproblem_cache_keeps_one_problem_per_structure_whatever_the_weights():
    """The virtual-control weight is a number of the cached sub-problem, not its key (issue 34: 1,000
    distinct weights once took 3.5 GiB): the sub-problem in use always has the weight in force."""
    problem, free = Problem(), Problem().replace(landing_site=None)
    for weight in np.geomspace(10.0, 1e6, 40):
        settings = scvx.ScvxSettings(virtual_control_weight=float(weight), max_iterations=1)
        for structure in (problem, free):
            assert scvx._subproblem(structure, settings).w_nu == float(weight)
    cache = scvx._SUBPROBLEMS.lru
    assert len(cache) <= scvx.SUBPROBLEM_CACHE
    assert [key[0] for key in cache if key[1] == "clarabel"][-2:] == [Structure.of(problem), Structure.of(free)]
    for K in range(5, 5 + 2 * scvx.SUBPROBLEM_CACHE):   # more structures than the cache holds: the oldest go
        scvx._subproblem(problem.replace(K=K), scvx.ScvxSettings())
    assert len(cache) == scvx.SUBPROBLEM_CACHE

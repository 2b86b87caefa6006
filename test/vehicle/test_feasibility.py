"""The key property: converged SCvx trajectories are dynamically feasible and satisfy every constraint.

Checked independently of the solver: :mod:`difftraj_ros.vehicle.feasibility` propagates the nonlinear
model with fixed-step fifth-order Dormand–Prince under the trajectory's first-order-hold thrust, and
measures every path and boundary constraint at the nodes. That propagation is itself checked against
SciPy's adaptive DOP853 at rtol = atol = 1e-12.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from difftraj_ros.core import layout as L
from difftraj_ros.vehicle import feasibility as F
from difftraj_ros.vehicle.problem import KeepOut, Problem

FINAL_ERROR_TOL = 1e-3
CONSTRAINT_TOL = 1e-6
QUATERNION_NORM_TOL = 1e-3
# The fixed-step propagation against a tight adaptive one: 1e-6, a thousandth of the 1e-3 verdict threshold
# (measured: at most 4.9e-7 on the sampled problems below, 6.3e-8 on 301 planner-style and perturbed trajectories).
AGREEMENT_TOL = 1e-6


def tight_reference(problem, trajectory, t_f, until=None):
    """The state ``(14,)`` at ``until`` (default ``t_f``): SciPy's adaptive DOP853 at rtol = atol = 1e-12 on the
    check's own right-hand side, node interval by node interval under the FOH thrust."""
    f = F.single_state_dynamics(problem)
    times, thrust = np.linspace(0.0, t_f, problem.K), trajectory[:, L.T]
    until = t_f if until is None else until
    x = trajectory[0, :L.STATE_DIM].astype(float)
    for k in range(problem.K - 1):
        t0, dt = times[k], times[k + 1] - times[k]
        if t0 >= until:
            break
        u = lambda t: thrust[k] + (t - t0) / dt * (thrust[k + 1] - thrust[k])  # noqa: E731
        result = solve_ivp(lambda t, y: f(y.tolist(), u(t).tolist()), (t0, min(times[k + 1], until)), x,
                           method="DOP853", rtol=1e-12, atol=1e-12)
        assert result.success, result.message
        x = result.y[:, -1]
    return x


def assert_feasible(problem, sol):
    """(a) propagation lands within 1e-3, (b) constraints hold to 1e-6, (c) |q| ~ 1, mass non-increasing."""
    assert sol.converged, f"not converged: {sol.reason} after {sol.iterations} iterations"
    Z = sol.trajectory
    assert Z.shape == (problem.K, L.CHANNELS) and np.all(np.isfinite(Z))
    error = F.final_error(problem, Z, sol.t_f)
    assert error <= FINAL_ERROR_TOL, f"propagated final state misses by {error:.3e} (t_f = {sol.t_f:.6f})"
    violations = F.constraint_violations(problem, Z)
    bad = {name: value for name, value in violations.items() if not value <= CONSTRAINT_TOL}
    assert not bad, f"constraint violations above {CONSTRAINT_TOL}: {bad}"
    q_norm = np.linalg.norm(Z[:, L.Q], axis=1)
    assert np.abs(q_norm - 1.0).max() <= QUATERNION_NORM_TOL, q_norm
    assert np.all(np.diff(Z[:, L.M]) <= 1e-9), np.diff(Z[:, L.M])


def test_sampled_problem_solution_is_feasible(sampled_index, sampled_solutions):
    problem, sol = sampled_solutions[sampled_index]
    assert_feasible(problem, sol)


def test_sampled_problem_propagation_tracks_every_node(sampled_index, sampled_solutions):
    """Not just the last node: the propagated positions and velocities follow the whole trajectory,
    and the fuel burnt, m_0 − m_K, equals α_m ∫‖T‖ dt of the propagated model."""
    problem, sol = sampled_solutions[sampled_index]
    assert sol.converged, sol.reason
    propagated = F.propagate(problem, sol.trajectory, sol.t_f)
    Z = sol.trajectory
    miss = max(np.abs(propagated[:, L.R] - Z[:, L.R]).max(), np.abs(propagated[:, L.V] - Z[:, L.V]).max())
    assert miss <= FINAL_ERROR_TOL, miss
    assert sol.fuel > 0
    assert sol.fuel == pytest.approx(propagated[0, L.M] - propagated[-1, L.M], rel=1e-3, abs=1e-6)


def test_default_problem_solution_is_feasible(default_solution):
    assert_feasible(*default_solution)


@pytest.mark.parametrize("variant", ["fuel", "free_site", "tight_box", "glideslope", "free_attitude"])
def test_variant_solution_is_feasible(variant, variant_solutions):
    problem, sol = variant_solutions[variant]
    assert_feasible(problem, sol)


# --- the checker itself can fail ---------------------------------------------------------------

def test_propagate_starts_at_node_zero_and_returns_all_nodes(default_solution):
    problem, sol = default_solution
    propagated = F.propagate(problem, sol.trajectory, sol.t_f)
    assert propagated.shape == (problem.K, L.STATE_DIM)
    np.testing.assert_array_equal(propagated[0], sol.trajectory[0, :L.STATE_DIM])


def test_final_error_detects_wrong_thrust_and_wrong_time(default_solution):
    problem, sol = default_solution
    weak = sol.trajectory.copy()
    weak[:, L.T] *= 0.97
    assert F.final_error(problem, weak, sol.t_f) > 10 * FINAL_ERROR_TOL
    assert F.final_error(problem, sol.trajectory, 1.03 * sol.t_f) > 10 * FINAL_ERROR_TOL


def test_the_propagation_agrees_with_a_tight_adaptive_solve(sampled_index, sampled_solutions):
    problem, sol = sampled_solutions[sampled_index]
    end = F.propagate(problem, sol.trajectory, sol.t_f)[-1]
    assert np.abs(end - tight_reference(problem, sol.trajectory, sol.t_f)).max() <= AGREEMENT_TOL


def test_the_state_inside_an_interval_agrees_with_a_tight_adaptive_solve(default_solution):
    problem, sol = default_solution
    for share in (0.0, 0.33, 0.5, 1.0):
        state = F.state_at(problem, sol.trajectory, sol.t_f, share * sol.t_f)
        reference = tight_reference(problem, sol.trajectory, sol.t_f, until=share * sol.t_f)
        assert np.abs(state - reference).max() <= AGREEMENT_TOL, share
    np.testing.assert_array_equal(F.state_at(problem, sol.trajectory, sol.t_f, sol.t_f),
                                  F.propagate(problem, sol.trajectory, sol.t_f)[-1])


def test_a_plan_off_by_a_thousandth_is_rejected_as_the_tight_solve_rejects_it(default_solution):
    """Near the threshold: thrust 0.1 % low misses by more than 1e-3; the verdict and the miss are the reference's."""
    problem, sol = default_solution
    weak = sol.trajectory.copy()
    weak[:, L.T] *= 0.999
    error = F.final_error(problem, weak, sol.t_f)
    reference = np.abs(tight_reference(problem, weak, sol.t_f)[:6] - problem.final_state()[:6]).max()
    assert error > FINAL_ERROR_TOL and reference > FINAL_ERROR_TOL
    assert error == pytest.approx(reference, abs=AGREEMENT_TOL)


def test_a_state_that_stops_being_finite_is_a_propagation_failure(default_solution):
    problem, sol = default_solution
    spent = sol.trajectory.copy()
    spent[0, L.M] = 0.0
    with pytest.raises(RuntimeError, match="interval 0"):
        F.propagate(problem, spent, sol.t_f)


def test_the_checks_own_dynamics_equal_the_solvers_model(rng):
    from difftraj_ros.vehicle.dynamics import LanderDynamics
    problem = Problem()
    f, model = F.single_state_dynamics(problem), LanderDynamics(problem)
    for _ in range(5):
        x, u = rng.normal(size=14), rng.normal(size=3)
        x[L.M] = 2.5
        np.testing.assert_allclose(f(x, u), model.f(x, u), rtol=1e-12, atol=1e-12)


def test_constraint_violations_detect_injected_violations(default_solution):
    problem, sol = default_solution
    Z = sol.trajectory

    def violated(name, edit):
        bad = Z.copy()
        edit(bad)
        return F.constraint_violations(problem, bad)[name]

    def set_thrust(Z_, k, vector):
        Z_[k, L.T] = vector

    assert violated("thrust_max", lambda Z_: set_thrust(Z_, 5, [0, 0, problem.T_max + 0.1])) == pytest.approx(0.1)
    assert violated("thrust_min", lambda Z_: set_thrust(Z_, 5, [0, 0, problem.T_min - 0.1])) == pytest.approx(0.1)
    tilted = problem.T_max * 0.9 * np.array([np.sin(np.radians(30)), 0, np.cos(np.radians(30))])
    assert violated("gimbal", lambda Z_: set_thrust(Z_, 5, tilted)) > 1e-2          # 30° > 20° gimbal
    assert violated("mass", lambda Z_: Z_.__setitem__((7, L.M), problem.m_dry - 0.05)) == pytest.approx(0.05)
    assert violated("angular_rate", lambda Z_: Z_.__setitem__((7, L.W), [2 * problem.w_max, 0, 0])) > 0.5
    assert violated("landing_site", lambda Z_: Z_.__setitem__((-1, 0), 0.2)) == pytest.approx(0.2)
    assert violated("final_velocity", lambda Z_: Z_.__setitem__((-1, 5), 0.0)) == pytest.approx(0.1)
    assert violated("initial_state", lambda Z_: Z_.__setitem__((0, L.M), problem.m_wet + 0.3)) == pytest.approx(0.3)
    tilt_q = np.array([np.cos(np.radians(50)), np.sin(np.radians(50)), 0, 0])        # 100° tilt > 90°
    assert violated("tilt", lambda Z_: Z_.__setitem__((7, L.Q), tilt_q)) > 1e-2


def test_glideslope_and_landing_box_entries_appear_when_relevant(default_solution):
    problem, sol = default_solution
    assert "glideslope" not in F.constraint_violations(problem, sol.trajectory)
    steep = problem.replace(glideslope_deg=80.0)
    assert F.constraint_violations(steep, sol.trajectory)["glideslope"] > 0.1  # 2.8·tan 80° ≫ 4
    boxed = problem.replace(landing_site=None, landing_box=(1.0, 2.0, 1.0, 2.0))
    checks = F.constraint_violations(boxed, sol.trajectory)
    assert "landing_site" not in checks and checks["landing_box"] == pytest.approx(1.0)


def between_nodes_rock(problem, solution, interval=8):
    """A sphere around the flight's position halfway through ``interval``, small enough that every node lies
    outside it: ``(problem with it, its center)``."""
    t_mid = (interval + 0.5) * solution.t_f / (problem.K - 1)
    middle = F.state_at(problem, solution.trajectory, solution.t_f, t_mid)[L.R]
    nodes = solution.trajectory[:, L.R]
    radius = 0.6 * float(np.linalg.norm(nodes - middle, axis=1).min())
    return problem.replace(keep_outs=(KeepOut(tuple(middle), (radius,) * 3),)), t_mid


def test_the_dense_check_catches_a_cut_between_nodes(default_solution):
    """A plan whose nodes all lie outside a volume but whose propagated flight passes through it between two
    nodes: the node check passes it, the dense check finds the intrusion in that interval."""
    problem, sol = default_solution
    rocky, t_mid = between_nodes_rock(problem, sol)
    assert F.constraint_violations(rocky, sol.trajectory)["keep_out"] == 0.0
    depth, time, index = F.keep_out_intrusion(rocky, sol.trajectory, sol.t_f)
    assert depth > 0.9 and index == 0   # through the middle of the sphere
    assert abs(time - t_mid) <= sol.t_f / (problem.K - 1) / F.DENSE_STEPS_PER_INTERVAL


def test_the_dense_check_passes_a_flight_outside_and_the_node_check_sees_a_node_inside(default_solution):
    problem, sol = default_solution
    assert F.keep_out_intrusion(problem, sol.trajectory, sol.t_f) == (0.0, None, None)   # no volumes
    node = tuple(sol.trajectory[10, L.R])
    around_node = problem.replace(keep_outs=(KeepOut(node, (0.05, 0.05, 0.05)),))
    assert F.constraint_violations(around_node, sol.trajectory)["keep_out"] == pytest.approx(1.0)
    far = problem.replace(keep_outs=(KeepOut((-3.0, 3.0, 0.0), (0.5, 0.5, 0.5)),))
    assert F.keep_out_intrusion(far, sol.trajectory, sol.t_f)[0] == 0.0


def test_the_dense_flight_passes_through_the_propagated_nodes(default_solution):
    problem, sol = default_solution
    times, states = F.propagate_dense(problem, sol.trajectory, sol.t_f, steps=F.STEPS_PER_INTERVAL)
    assert times.shape == ((problem.K - 1) * F.STEPS_PER_INTERVAL + 1,) and times[-1] == pytest.approx(sol.t_f)
    np.testing.assert_allclose(states[::F.STEPS_PER_INTERVAL], F.propagate(problem, sol.trajectory, sol.t_f),
                               atol=1e-12)

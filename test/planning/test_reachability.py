"""The 3-DoF reachability test (difftraj_ros.planning.reachability) against the 6-DoF solver and physics."""

import numpy as np

from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.reachability import T_F_GRID, Reachability, grid_near
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem


def test_sites_the_6dof_solver_reaches_are_reachable():
    """A converged, propagated 6-DoF solution is a feasible 3-DoF trajectory (the test relaxes the 6-DoF problem)."""
    config = PlannerConfig()
    for site in [(0.0, 0.0), (1.5, 2.5), (-1.0, 0.5)]:
        problem = config.problem_for(Problem().x0, site)
        solution = solve(problem, settings=config.scvx)
        assert solution.converged and final_error(problem, solution.trajectory, solution.t_f) <= 1e-3
        assert Reachability(problem).reachable(site)


def test_sites_outside_the_glideslope_cone_of_the_start_are_unreachable():
    problem = PlannerConfig().problem_for(Problem().x0, (0.0, 0.0))   # r0 = (2, 2, 4), 30 deg glideslope
    far = np.array([-3.9, -3.9])    # 8.3 m away: the start is below that site's cone (4 < 8.3 tan 30°)
    assert not Reachability(problem).reachable(far)


def test_a_vehicle_that_cannot_hover_reaches_nothing():
    weak = Problem(T_max=2.5, glideslope_deg=30.0)   # T/W = 2.5 / 3 < 1: it cannot stop at touchdown speed
    assert weak.thrust_to_weight < 1.0
    assert not Reachability(weak).reachable((0.0, 0.0))


def test_a_thrust_margin_makes_the_test_stricter():
    problem = PlannerConfig().problem_for(Problem().x0, (0.0, 0.0))
    sites = [(x, y) for x in (-3.0, -1.0, 1.0, 3.0) for y in (-3.0, 0.0, 3.0)]
    full = [Reachability(problem).reachable(s) for s in sites]
    tight = [Reachability(problem, thrust_margin=0.6).reachable(s) for s in sites]
    assert all(f or not t for f, t in zip(full, tight)) and sum(tight) < sum(full)


def test_the_grid_near_an_optimum_scales_its_time():
    assert grid_near(None) == T_F_GRID
    assert grid_near(3.0)[0] > 3.0 and list(grid_near(3.0)) == sorted(grid_near(3.0))

"""The acceptance checks of one solve (difftraj_ros.planning.attempt): a keep-out cut between nodes is refused."""

import numpy as np

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.planning.attempt import keep_out_cut, solve_and_check
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.vehicle.problem import KeepOut, Problem

TOWER = KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0))   # crossed by the straight line from (2, 2, 4) to the origin
SAFE_MAP = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)


def test_a_flight_through_a_volume_between_nodes_is_refused_and_says_so(default_solution):
    problem, solution = default_solution
    middle = (solution.trajectory[8, :3] + solution.trajectory[9, :3]) / 2   # between nodes 8 and 9
    radius = 0.45 * float(np.linalg.norm(solution.trajectory[9, :3] - solution.trajectory[8, :3]))
    rocky = problem.replace(keep_outs=(KeepOut(tuple(middle), (radius,) * 3),))
    reason = keep_out_cut(rocky, solution, PlannerConfig().constraint_tolerance)
    assert reason is not None and "keep-out 0 between nodes 8 and 9" in reason, reason
    assert keep_out_cut(problem, solution, PlannerConfig().constraint_tolerance) is None


def test_a_descent_around_a_tower_is_accepted():
    attempt = solve_and_check(Problem(keep_outs=(TOWER,)), SAFE_MAP, PlannerConfig(), lambda: False)
    assert attempt.accepted, attempt.rejection

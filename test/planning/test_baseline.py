"""The no-model baseline (difftraj_ros.planning.baseline): free-site solve, then the nearest admissible cells."""

import numpy as np

from difftraj_ros.core.risk_map import Ellipse, RiskMap
from difftraj_ros.planning.baseline import baseline_plan
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.planning.sites import admissible_cells
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem


def test_the_baseline_lands_at_the_free_site_optimum_or_the_admissible_cell_nearest_to_it():
    config = PlannerConfig()
    state = Problem().x0
    free = baseline_plan(state, RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1), config)
    assert free.status == PlanStatus.OK and free.stage == "divert" and free.refinements == 1
    site = free.landing_site
    blocked = RiskMap.from_obstacles([Ellipse(0.6, 0.6, float(site[0]), float(site[1]), 0.0)])
    plan = baseline_plan(state, blocked, config)
    assert plan.status == PlanStatus.OK_COLD_START and plan.stage == "cold start", plan.message
    cells, ok = admissible_cells(blocked, config.problem_for(state, (0.0, 0.0)), config.risk_threshold)
    nearest = cells[np.unravel_index(np.argmin(np.where(ok, np.hypot(*(cells - site).transpose(2, 0, 1)), np.inf)),
                                     ok.shape)]
    assert np.allclose(plan.landing_site, nearest, atol=1e-6)
    assert blocked.lookup(plan.landing_site) <= config.risk_threshold
    assert plan.t_f > free.t_f   # a divert off the optimum costs time
    problem = config.problem_for(state, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= config.propagation_tolerance


def test_the_baseline_fails_with_the_reason_when_nothing_is_admissible():
    plan = baseline_plan(Problem().x0, RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1), PlannerConfig())
    assert plan.status == PlanStatus.FAILED and "divert: landing risk" in plan.message and plan.trajectory is None

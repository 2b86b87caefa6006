"""Planner.plan with keep-out volumes (difftraj_ros.planning.planner, keep_out_request): the plan flies round
a tower on its way, never lands in a volume, and a state inside one is refused."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner, PlanStatus
from difftraj_ros.vehicle.feasibility import keep_out_intrusion
from difftraj_ros.vehicle.problem import KeepOut, Problem

SAFE_MAP = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
SMALL = dict(candidates=16, max_refinements=3, deadline_s=120.0, site_selection="composition", risk_threshold=0.2)


@pytest.fixture(scope="module")
def planner(planner_pipeline):
    planner = Planner(planner_pipeline, PlannerConfig(**SMALL))
    planner.warm_up()
    return planner


@pytest.fixture(scope="module")
def free_plan(planner):
    plan = planner.plan(Problem().x0, SAFE_MAP)
    assert plan.status.accepted, plan.message
    return plan


def flown_outside(plan, keep_outs):
    """Whether the plan's densely propagated flight stays outside ``keep_outs``."""
    problem = Problem(r0=tuple(plan.trajectory[0, L.R]), v0=tuple(plan.trajectory[0, L.V]),
                      q0=tuple(plan.trajectory[0, L.Q]), w0=tuple(plan.trajectory[0, L.W]),
                      m_wet=float(plan.trajectory[0, L.M]), keep_outs=keep_outs, landing_site=None)
    return keep_out_intrusion(problem.replace(**PlannerConfig(**SMALL).vehicle), plan.trajectory, plan.t_f)[0] == 0.0


def test_the_plan_flies_round_a_tower_on_its_way(planner, free_plan):
    """A tall tower beside the middle of the plan without it (the plan crosses it): the plan with it is
    accepted and its propagated flight stays outside."""
    middle = free_plan.trajectory[len(free_plan.trajectory) // 2, L.R]
    tower = KeepOut((float(middle[0]) + 0.1, float(middle[1]), 0.0), (0.3, 0.3, 2 * float(middle[2]) + 1.0))
    assert not flown_outside(free_plan, (tower,))
    plan = planner.plan(Problem().x0, SAFE_MAP, keep_outs=[tower])
    assert plan.status.accepted, plan.message
    assert flown_outside(plan, (tower,))


def test_no_plan_lands_on_a_rock_over_the_free_sites_landing(planner, free_plan):
    site = free_plan.landing_site
    rock = KeepOut((float(site[0]), float(site[1]), 0.0), (0.5, 0.5, 0.5))
    plan = planner.plan(Problem().x0, SAFE_MAP, keep_outs=(rock,))
    assert plan.status.accepted, plan.message
    assert rock.level((*plan.landing_site, 0.0)) > 1.0 and flown_outside(plan, (rock,))


def test_a_state_inside_a_volume_is_refused_naming_it(planner):
    state = Problem().x0
    plan = planner.plan(state, SAFE_MAP, keep_outs=[KeepOut(tuple(state[L.R]), (0.5, 0.5, 0.5))])
    assert plan.status == PlanStatus.INVALID_INPUT and "inside keep-out 0" in plan.message

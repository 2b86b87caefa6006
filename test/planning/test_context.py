"""One plan's context (difftraj_ros.planning.context): problems, counted solves, the deadline and the plan."""

import time

import numpy as np
import pytest

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.planning.cold_start import cold_start
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.context import PlanContext, Reporter, Stop
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.vehicle.problem import Problem

SAFE = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)


def context_for(risk_map=SAFE, deadline_s=60.0, should_stop=None, **changes):
    config = PlannerConfig(**changes)
    state = Problem().x0
    start = time.perf_counter()
    return PlanContext(state, risk_map, config.problem_for(state, (0.0, 0.0)), config, 0,
                       Stop(start + deadline_s, should_stop), Reporter(start, None), deadline_s)


def test_problems_fix_the_site_at_a_point_and_free_it_in_a_box():
    context = context_for()
    assert context.in_region((0.5, 0.5, -1.0, -1.0)).landing_site == (0.5, -1.0)
    boxed = context.in_region((0.0, 1.0, -1.0, 0.0))
    assert boxed.landing_site is None and tuple(boxed.landing_box) == (0.0, 1.0, -1.0, 0.0)


def test_solves_are_counted_and_timed_into_the_plan():
    context = context_for()
    attempt = context.solve(context.at((0.0, 0.0)))
    assert attempt.accepted, attempt.rejection
    plan = context.result(PlanStatus.OK, "", attempt, stage="divert")
    assert plan.refinements == 1 and plan.iterations_total == attempt.solution.iterations == plan.scvx_iterations
    assert plan.time_refining == pytest.approx(context.last_duration) and plan.time_refining > 0
    assert plan.stage == "divert" and np.allclose(plan.landing_site, (0.0, 0.0), atol=1e-6)
    assert context.result(PlanStatus.FAILED, "x").stage == ""   # no solve, no stage


@pytest.mark.parametrize("cold, status", [(True, None), (False, PlanStatus.TIMEOUT)])
def test_out_of_time_ends_the_chain_and_leaves_the_cold_start_its_reserve(cold, status):
    context = context_for(deadline_s=1e-3, cold_start=cold)
    time.sleep(2e-3)
    assert not context.fits()
    plan = context.out_of_time()
    assert context.exhausted and "no refinement accepted in time" in context.rejections[0]
    assert (plan is None) if status is None else plan.status == status


def test_a_stop_says_whether_it_was_a_cancel_or_the_deadline():
    assert context_for(should_stop=lambda: True).stopped("sampling").message == "canceled while sampling"
    expired = context_for(deadline_s=1e-6)
    time.sleep(1e-3)
    plan = expired.stopped("refining")
    assert plan.status == PlanStatus.TIMEOUT and plan.message.startswith("deadline 1e-06 s passed")


def test_the_cold_start_lands_below_the_lander_or_fails_with_every_reason():
    plan = cold_start(context_for())
    assert plan.status == PlanStatus.OK_COLD_START and plan.stage == "cold start"
    assert np.hypot(*(plan.landing_site - Problem().x0[:2])) <= 0.1   # the cell below the lander
    risky = context_for(RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1))
    risky.rejections.append("divert: landing risk 1 above 0.05")
    failed = cold_start(risky)
    assert failed.status == PlanStatus.FAILED and failed.refinements == 0
    assert failed.message.startswith("divert: landing risk") and "cold start: no mapped cell" in failed.message

"""Replanning from the previous plan: locating the state on it, its remaining part, and whole replans
(SCvx replan stage in divert mode, samples from the noised previous plan in composition mode), every
accepted plan checked by the independent nonlinear propagation."""

import dataclasses

import numpy as np
import pytest
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.loop import reverse_process
from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import Ellipse, RiskMap
from difftraj_ros.core.timeline import remaining
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.samplers import build_scheduler
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.planning.replan import locate
from difftraj_ros.vehicle.feasibility import constraint_violations, final_error, propagate, state_at
from difftraj_ros.vehicle.problem import Problem

SAFE = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
DIVERT = dict(candidates=4, deadline_s=120.0, site_selection="divert")


def assert_feasible(config, state, plan, risk_map):
    assert plan.status.accepted, plan.message
    region = plan.site_region
    problem = config.problem_for(state, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= config.propagation_tolerance   # independent DOP853
    assert max(constraint_violations(problem, plan.trajectory).values()) <= config.constraint_tolerance
    assert np.allclose(plan.trajectory[0, :L.STATE_DIM], state, atol=1e-6)
    assert risk_map.lookup(plan.trajectory[-1, 0:2]) <= config.risk_threshold
    assert region[0] - 1e-9 <= plan.landing_site[0] <= region[1] + 1e-9
    assert region[2] - 1e-9 <= plan.landing_site[1] <= region[3] + 1e-9


def flown(config, state, plan, share):
    """The state after following ``plan`` for ``share`` of its t_f (nonlinear model)."""
    return state_at(config.problem_for(state, (0.0, 0.0)), plan.trajectory, plan.t_f, share * plan.t_f)


@pytest.fixture(scope="module")
def divert_planner(bundled_pipeline):
    planner = Planner(bundled_pipeline, PlannerConfig(**DIVERT))
    planner.warm_up()
    return planner


@pytest.fixture(scope="module")
def first_plan(divert_planner):
    plan = divert_planner.plan(Problem().x0, SAFE)
    assert plan.stage == "divert" and plan.replan == "", plan.message
    return plan


def test_state_at_node_times_is_the_propagation(default_solution):
    problem, solution = default_solution
    nodes = propagate(problem, solution.trajectory, solution.t_f)
    times = np.linspace(0.0, solution.t_f, problem.K)
    for k in (0, 5, 13):
        assert np.allclose(state_at(problem, solution.trajectory, solution.t_f, times[k]), nodes[k], atol=1e-8)


def test_a_state_flown_along_the_plan_is_located_where_it_is_and_the_rest_starts_there(default_solution):
    problem, solution = default_solution
    t = 0.3 * solution.t_f
    state = state_at(problem, solution.trajectory, solution.t_f, t)
    where = locate(solution.trajectory, solution.t_f, state, 0.1)
    assert where.near and abs(where.elapsed - t) <= 0.02 * solution.t_f and where.offset < 0.01
    guess, t_left = remaining(solution.trajectory, solution.t_f, where.elapsed)
    assert guess.shape == (problem.K, L.CHANNELS) and t_left == pytest.approx(solution.t_f - where.elapsed)
    assert np.abs(guess[0, L.R] - state[L.R]).max() < 0.01
    assert np.allclose(guess[-1], solution.trajectory[-1]) and np.allclose(np.linalg.norm(guess[:, L.Q], axis=1), 1)
    away = state.copy()
    away[L.R_Z] += 0.5
    assert not locate(solution.trajectory, solution.t_f, away, 0.1).near
    landed = state_at(problem, solution.trajectory, solution.t_f, 0.97 * solution.t_f)
    late = locate(solution.trajectory, solution.t_f, landed, 0.1)
    assert not late.near and late.offset <= 0.1 and "nearly flown" in late.describe(0.1)


def test_a_replan_near_the_previous_plan_starts_from_it_and_is_feasible(divert_planner, first_plan):
    config = divert_planner.config
    state = flown(config, Problem().x0, first_plan, 0.2)
    state[L.R] += 0.01
    again = divert_planner.plan(state, SAFE, previous=first_plan)
    fresh = divert_planner.plan(state, SAFE)
    assert again.stage == "replan" and again.replan.startswith("from the previous plan"), again.replan
    assert fresh.stage == "divert" and fresh.replan == ""
    assert_feasible(config, state, again, SAFE)
    assert again.iterations_total < fresh.iterations_total
    assert again.t_f == pytest.approx(fresh.t_f, rel=5e-3)   # the same divert optimum, from the old plan's rest


def test_a_state_far_from_the_previous_plan_is_planned_fresh(divert_planner, first_plan):
    state = flown(divert_planner.config, Problem().x0, first_plan, 0.2)
    state[L.V] += np.array([0.0, 0.0, -0.3])
    plan = divert_planner.plan(state, SAFE, previous=first_plan)
    assert plan.replan.startswith("fresh: state") and plan.stage == "divert", plan.replan
    assert_feasible(divert_planner.config, state, plan, SAFE)
    off = Planner(divert_planner.pipeline, dataclasses.replace(divert_planner.config, replan_tolerance=0.0))
    assert "off" in off.plan(state, SAFE, previous=first_plan).replan
    site = first_plan.landing_site   # the map changed: an obstacle on the previous plan's site
    near = flown(divert_planner.config, Problem().x0, first_plan, 0.2)
    blocked = RiskMap.from_obstacles([Ellipse(0.7, 0.5, float(site[0]), float(site[1]), 0.3)])
    plan = divert_planner.plan(near, blocked, previous=first_plan)
    assert "no longer admissible" in plan.replan and plan.stage != "replan"
    assert_feasible(divert_planner.config, near, plan, blocked)


def test_a_replan_keeps_the_previous_targets_region(divert_planner, first_plan):
    site = first_plan.landing_site
    blocked = RiskMap.from_obstacles([Ellipse(0.7, 0.5, float(site[0]), float(site[1]), 0.3)])
    config = divert_planner.config
    target = divert_planner.plan(Problem().x0, blocked)
    assert target.stage == "target", target.message
    state = flown(config, Problem().x0, target, 0.25)
    again = divert_planner.plan(state, blocked, previous=target)
    assert again.stage == "replan" and again.site_region == target.site_region and again.refinements == 1
    assert_feasible(config, state, again, blocked)


def test_composition_replans_sample_from_the_noised_previous_plan(planner_pipeline, obstacle_map):
    config = PlannerConfig(candidates=16, max_refinements=3, deadline_s=120.0, site_selection="composition",
                           risk_threshold=0.2, replan_steps=4)
    planner = Planner(planner_pipeline, config)
    first = planner.plan(Problem().x0, obstacle_map)
    assert first.stage == "candidate", first.message
    state = flown(config, Problem().x0, first, 0.05)   # later states leave the model's training range (rates)
    assert not planner.out_of_range(state)
    steps = []
    again = planner.plan(state, obstacle_map, previous=first,
                         progress=lambda p: steps.append(p.steps) if p.stage == "sampling" else None)
    assert again.replan.startswith("from the previous plan") and set(steps) == {4}
    assert_feasible(config, state, again, obstacle_map)


def test_the_reverse_process_from_an_init_runs_the_remaining_steps_and_stays_near_it(bundled_pipeline):
    clean = ComposedSampler(bundled_pipeline).sample(1, steps=10, seed=0)[0]
    init = bundled_pipeline.to_scaled(clean)
    calls = []

    def eps(x, t):
        calls.append(t)
        return bundled_pipeline.eps(x, t)

    scheduler = build_scheduler("ddim", bundled_pipeline.schedule)
    x = reverse_process(eps, scheduler, (4, 20, 17), 10, torch.Generator().manual_seed(1), init=init, skip=8)
    assert calls == scheduler.timesteps[8:]
    assert float((x - init).abs().max()) < 0.5   # two low-noise steps move a clean sample little (scaled units)
    with pytest.raises(ValueError, match="skip"):
        reverse_process(eps, scheduler, (1, 20, 17), 10, skip=3)


def test_replan_settings_are_validated():
    with pytest.raises(ConfigError, match="replan_steps"):
        PlannerConfig(replan_steps=0)
    with pytest.raises(ConfigError, match="replan_tolerance"):
        PlannerConfig(replan_tolerance=-0.1)
    divert = PlannerConfig(site_selection="divert")
    assert "samples" not in divert.describe() and "targets" in divert.describe()
    assert "diffusion samples" in PlannerConfig().describe()

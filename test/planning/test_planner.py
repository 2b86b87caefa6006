"""The planning pipeline (difftraj_ros.planning.planner) without ROS: divert, targets, warm starts, and the
paper's composition selection (sample, rank, refine); every plan checked by the nonlinear propagation."""

import dataclasses

import numpy as np
import pytest

import difftraj_ros.planning.context as context_module
from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RESOLUTION_RANGE, Ellipse, RiskMap
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.baseline import baseline_plan
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.planning.planner import Planner, PlanStatus
from difftraj_ros.planning.ranking import candidate_costs, state_quantities
from difftraj_ros.planning.sites import targets
from difftraj_ros.scvx.solver import ScvxSettings, estimate_t_f
from difftraj_ros.vehicle.feasibility import constraint_violations, final_error
from difftraj_ros.vehicle.problem import Problem

SMALL = dict(candidates=16, max_refinements=3, deadline_s=120.0, site_selection="composition",
             risk_threshold=0.2)   # CI machines are slow and shared
DIVERT = dict(candidates=4, steps=10, deadline_s=120.0, site_selection="divert")


@pytest.fixture(scope="module")
def planner(planner_pipeline):
    """The composition selection (the default: the paper's Algorithm 1 and its refinement)."""
    planner = Planner(planner_pipeline, PlannerConfig(**SMALL))
    planner.warm_up()   # as the node does: the first SCvx solve compiles and may round differently
    return planner


@pytest.fixture(scope="module")
def default_plan(planner, obstacle_map):
    return planner.plan(Problem().x0, obstacle_map)


@pytest.fixture(scope="module")
def divert_site():
    """Where the free-site optimum from the default state lands (safe terrain everywhere)."""
    plan = baseline_plan(Problem().x0, RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1), PlannerConfig(**DIVERT))
    assert plan.stage == "divert", plan.message
    return plan.landing_site


@pytest.fixture(scope="module")
def blocked_divert_map(divert_site):
    """An obstacle centered on the free-site optimum: the divert is refused, a target is needed."""
    return RiskMap.from_obstacles([Ellipse(0.7, 0.5, float(divert_site[0]), float(divert_site[1]), 0.3)])


def assert_feasible(config, state, plan, risk_map):
    assert plan.status.accepted, plan.message
    problem = config.problem_for(state, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= config.propagation_tolerance   # independent DOP853
    assert max(constraint_violations(problem, plan.trajectory).values()) <= config.constraint_tolerance
    assert np.allclose(plan.trajectory[0, :L.STATE_DIM], state, atol=1e-6)
    assert risk_map.lookup(plan.trajectory[-1, 0:2]) <= config.risk_threshold


# --- divert selection (the default) ----------------------------------------------------------

def test_safe_free_site_optimum_is_the_plan_and_equals_the_baseline(planner_pipeline, divert_site):
    config = PlannerConfig(**DIVERT)
    safe = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
    plan = Planner(planner_pipeline, config).plan(Problem().x0, safe)
    assert_feasible(config, Problem().x0, plan, safe)
    assert plan.stage == "divert" and plan.refinements == 1 and len(plan.candidates) == 0
    assert np.allclose(plan.landing_site, divert_site, atol=1e-6)


@pytest.mark.parametrize("warm_start", ["divert", "diffusion", "none"])
def test_a_blocked_divert_lands_on_a_target_no_later_than_the_baseline(planner_pipeline, blocked_divert_map,
                                                                      divert_site, warm_start):
    config = PlannerConfig(**DIVERT, selection={"divert": {"warm_start": warm_start}})
    plan = Planner(planner_pipeline, config).plan(Problem().x0, blocked_divert_map)
    assert_feasible(config, Problem().x0, plan, blocked_divert_map)
    assert plan.stage == "target" and plan.refinements >= 2 and "divert: landing risk" not in plan.message
    assert blocked_divert_map.lookup(divert_site) > config.risk_threshold
    baseline = baseline_plan(Problem().x0, blocked_divert_map, config)
    assert baseline.status.accepted, baseline.message
    assert plan.t_f <= baseline.t_f * 1.01    # the target's box holds the baseline's site
    if warm_start == "diffusion":
        assert plan.candidates.shape == (4, 20, L.CHANNELS) and 0 <= plan.selected < 4
        assert np.abs(plan.candidates[:, 0, :L.STATE_DIM] - Problem().x0).max() == 0.0   # exact inpainting
        assert np.allclose(plan.candidates[:, -1, 0:2], plan.candidates[0, -1, 0:2])       # the target's cell
    else:
        assert len(plan.candidates) == 0 and plan.selected == -1


def test_a_stop_request_ends_the_divert(planner_pipeline, obstacle_map):
    seen = []
    plan = Planner(planner_pipeline, PlannerConfig(**DIVERT)).plan(
        Problem().x0, obstacle_map, should_stop=lambda: bool(seen), progress=seen.append)
    assert plan.status == PlanStatus.CANCELED and "diverting" in plan.message
    assert [p.stage for p in seen] == ["divert"] and plan.trajectory is None and plan.refinements == 1


# --- composition selection --------------------------------------------------------------------


def test_plan_is_dynamically_feasible_and_lands_in_low_risk(planner, default_plan, obstacle_map):
    plan = default_plan
    assert plan.status == PlanStatus.OK, plan.message
    problem = planner.config.problem_for(Problem().x0, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= 1e-3       # independent DOP853 propagation
    assert max(constraint_violations(problem, plan.trajectory).values()) <= 1e-4
    assert np.allclose(plan.trajectory[0, :L.STATE_DIM], Problem().x0, atol=1e-6)
    assert obstacle_map.lookup(plan.trajectory[-1, 0:2]) <= planner.config.risk_threshold
    assert plan.landing_risk == pytest.approx(obstacle_map.lookup(plan.landing_site))
    assert plan.fuel > 0 and plan.scvx_iterations >= 1 and plan.refinements >= 1


def test_candidates_start_at_the_state_and_their_mean_is_refined_first(default_plan):
    plan = default_plan
    assert plan.candidates.shape == (17, 20, L.CHANNELS)   # 16 samples and their mean
    assert np.abs(plan.candidates[:, 0, :L.STATE_DIM] - Problem().x0).max() == 0.0   # exact inpainting
    touchdown = Problem().final_state()
    assert np.abs(plan.candidates[:, -1, 2:13] - touchdown[2:13]).max() == 0.0        # site x, y left free
    assert np.ptp(plan.candidates[:, -1, 0]) > 0.1
    np.testing.assert_allclose(plan.candidates[-1, :, :13], plan.candidates[:16, :, :13].mean(axis=0), atol=0.05)
    assert plan.stage == "candidate" and 0 <= plan.selected <= 16
    assert plan.scores[plan.selected] < 1e6 or plan.selected == 16   # a risky mean: refined at the nearest safe cell
    x_min, x_max, y_min, y_max = plan.site_region   # the refined site moved inside the candidate's safe box
    assert x_min - 1e-9 <= plan.landing_site[0] <= x_max + 1e-9 and y_min - 1e-9 <= plan.landing_site[1] <= y_max + 1e-9
    if plan.scores[plan.selected] < 1e6:   # an admissible candidate: its box is centred near its site
        assert np.hypot(*(plan.landing_site - plan.candidates[plan.selected, -1, 0:2])) <= 0.75
    assert plan.time_sampling > 0 and plan.time_refining > 0


def test_same_inputs_give_the_same_plan(planner, default_plan, obstacle_map):
    again = planner.plan(Problem().x0, obstacle_map)
    assert np.array_equal(again.candidates, default_plan.candidates)
    assert again.selected == default_plan.selected
    assert np.allclose(again.trajectory, default_plan.trajectory, atol=1e-6)   # the solver's round-off


@pytest.mark.parametrize("state, reason", [
    (np.full(14, np.nan), "non-finite"),
    (Problem().x0 * np.r_[np.ones(13), 0.5], "dry mass"),
    (np.r_[Problem().x0[:2], -0.1, Problem().x0[3:]], "altitude"),
    (np.r_[Problem().x0[:6], 2.0, 0, 0, 0, Problem().x0[10:]], "quaternion"),
    (np.zeros(3), "14 entries"),
])
def test_bad_states_are_rejected_with_the_reason(planner, obstacle_map, state, reason):
    plan = planner.plan(state, obstacle_map)
    assert plan.status == PlanStatus.INVALID_INPUT
    assert reason in plan.message
    assert plan.trajectory is None


def test_a_state_outside_the_training_range_is_planned_without_the_model(planner_pipeline, blocked_divert_map):
    state = Problem().x0.copy()
    state[2] = 6.0  # r_z beyond Table 2's [1, 4] widened by 25 %
    config = PlannerConfig(**DIVERT, selection={"divert": {"warm_start": "diffusion"}})
    plan = Planner(planner_pipeline, config).plan(state, blocked_divert_map)
    assert_feasible(config, state, plan, blocked_divert_map)
    assert "training range" in plan.message and len(plan.candidates) == 0 and plan.selected == -1


def test_the_training_range_does_not_apply_where_no_model_is_sampled(planner_pipeline, blocked_divert_map):
    state = Problem().x0.copy()
    state[2] = 6.0  # outside the model's range, but the divert planner samples no model
    config = PlannerConfig(**DIVERT, out_of_range="reject")
    plan = Planner(planner_pipeline, config).plan(state, blocked_divert_map)
    assert_feasible(config, state, plan, blocked_divert_map)
    assert "training range" not in plan.message


def test_a_state_outside_the_training_range_is_rejected_or_cold_started(planner_pipeline, obstacle_map):
    state = Problem().x0.copy()
    state[2] = 6.0  # r_z beyond Table 2's [1, 4] widened by 25 %
    rejecting = Planner(planner_pipeline, PlannerConfig(**SMALL, out_of_range="reject"))
    plan = rejecting.plan(state, obstacle_map)
    assert plan.status == PlanStatus.INVALID_INPUT and "training range" in plan.message and "r_z0" in plan.message

    config = PlannerConfig(**SMALL)   # the no-model plan instead: divert, targets, cold start
    plan = Planner(planner_pipeline, config).plan(state, obstacle_map)
    assert_feasible(config, state, plan, obstacle_map)
    assert "training range" in plan.message and len(plan.candidates) == 0 and plan.selected == -1
    assert plan.stage in ("divert", "target", "cold start")


def test_the_cold_start_cell_is_the_nearest_low_risk_cell_inside_the_cone(obstacle_map):
    problem = PlannerConfig().problem_for(Problem().x0, (0.0, 0.0))
    site = targets(obstacle_map, problem, 0.2, problem.r0[:2], 0.0, 1, 0.0)[0].anchor
    assert obstacle_map.lookup(site) <= 0.2
    distance = np.hypot(*(site - problem.r0[:2]))
    assert problem.tan_glideslope * distance <= problem.r0[2]
    xs, ys = obstacle_map.cell_centers()
    x, y = np.meshgrid(xs, ys)
    closer = np.hypot(x - problem.r0[0], y - problem.r0[1]) < distance - 1e-9
    assert np.all(obstacle_map.risk[closer] > 0.2)
    blocked = RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1)
    assert targets(blocked, problem, 0.2, problem.r0[:2], 0.0, 1, 0.0) == []


def test_a_missed_deadline_is_a_timeout(planner_pipeline, obstacle_map):
    plan = Planner(planner_pipeline, PlannerConfig(**SMALL)).plan(Problem().x0, obstacle_map, deadline_s=1e-3)
    assert plan.status == PlanStatus.TIMEOUT and "deadline" in plan.message
    assert plan.trajectory is None


def test_no_admissible_site_fails_with_the_reason(planner):
    everywhere_risky = RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1)
    plan = planner.plan(Problem().x0, everywhere_risky)
    assert plan.status == PlanStatus.FAILED
    assert "admissible landing site" in plan.message and "cold start: no mapped cell" in plan.message


def test_inadmissible_candidates_rank_last(planner, default_plan):
    candidates = default_plan.candidates[:4].copy()
    candidates[1, -1, 0] = 9.0                       # outside the landing box
    risks = np.array([0.0, 0.0, 0.9, 0.1])           # candidate 2 above the threshold
    scores = candidate_costs(candidates, risks, planner.config)
    assert scores[1] >= 1e6 and scores[2] >= 1e6
    assert scores[0] < 1e6 and scores[3] < 1e6
    candidates[3, 0, 2] = 0.1   # start nearly on the ground: the site is outside its glideslope cone
    assert candidate_costs(candidates, risks, planner.config)[3] >= 1e6


def test_translational_defect_is_small_on_a_solution_and_large_on_noise(default_solution):
    _, solution = default_solution
    noisy = solution.trajectory + np.random.default_rng(0).normal(0.0, 0.05, solution.trajectory.shape)
    defect = translational_defect(np.stack([solution.trajectory, noisy]))
    assert defect[0] < 0.05 < defect[1]


def test_state_quantities_read_back_a_table_2_draw():
    problem = Problem(q0=tuple(np.array([0.9914449, 0.0, 0.1305262, 0.0])))   # pitch 15°
    values = state_quantities(problem.x0)
    assert values["pitch0_deg"] == pytest.approx(15.0, abs=1e-4) and values["roll0_deg"] == pytest.approx(0.0)
    assert values["m_wet"] == problem.m_wet and values["r_z0"] == problem.r0[2]


@pytest.mark.parametrize("changes, field", [
    ({"candidates": 0}, "candidates"), ({"sampler": "euler"}, "sampler"), ({"glideslope_deg": 95.0}, "glideslope_deg"),
    ({"risk_threshold": 1.5}, "risk_threshold"), ({"deadline_s": 0.0}, "deadline_s"),
    ({"vehicle": {"mass": 1.0}}, "vehicle"), ({"vehicle": {"m_dry": -1.0}}, "m_dry"),
    ({"out_of_range": "ignore"}, "out_of_range"),
])
def test_config_rejects_bad_values_by_name(changes, field):
    with pytest.raises(ConfigError, match=field):
        PlannerConfig(**changes)


# --- unmapped terrain, deadline, cancel, progress ----------------------------------------------

def test_a_map_that_does_not_cover_the_reachable_area_fails_with_the_reason(planner, obstacle_map):
    far = RiskMap(np.zeros((80, 80)), (1000.0, 1000.0), 0.1)   # all-safe, but 1000 units away
    plan = planner.plan(Problem().x0, far)
    assert plan.status == PlanStatus.FAILED and "does not cover the reachable landing area" in plan.message
    assert len(plan.candidates) == 0 and plan.trajectory is None


def test_candidates_off_the_map_are_inadmissible_even_if_unknown_terrain_is_cheap(planner, default_plan,
                                                                                   obstacle_map):
    half = RiskMap(obstacle_map.risk[:, :40], obstacle_map.origin, obstacle_map.resolution, unknown_risk=0.0)
    sites = default_plan.candidates[:, -1, 0:2]
    mapped = half.contains(sites)
    assert (~mapped).any()   # some candidates of the full map land at x > 0
    scores = candidate_costs(default_plan.candidates, half.lookup(sites), planner.config, mapped=mapped)
    assert np.all(scores[~mapped] >= 1e6)
    plan = planner.plan(Problem().x0, half)
    assert plan.status.accepted, plan.message
    assert half.contains(plan.landing_site) and plan.landing_site[0] <= 0.0


def test_a_stop_request_ends_sampling_and_scvx_within_one_step(planner, obstacle_map):
    seen = []
    plan = planner.plan(Problem().x0, obstacle_map, should_stop=lambda: len(seen) >= 3, progress=seen.append)
    assert plan.status == PlanStatus.CANCELED and "sampling" in plan.message
    assert [p.stage for p in seen] == ["sampling"] * 3

    def stop_when_refining():
        return any(p.stage == "refining" for p in seen)

    seen.clear()
    plan = planner.plan(Problem().x0, obstacle_map, should_stop=stop_when_refining, progress=seen.append)
    assert plan.status == PlanStatus.CANCELED and "refining" in plan.message, plan.message
    assert plan.scvx_iterations == 0 and plan.refinements == 1 and plan.trajectory is None
    stages = [p.stage for p in seen]
    assert "ranking" in stages and stages[-1] == "refining" and seen[-1].best_candidate >= 0
    assert seen[-1].elapsed_s >= seen[0].elapsed_s



@pytest.mark.parametrize("radius, refinements, fallback_targets", [(0.0, 3, 3), (100.0, 1, 1)])
def test_candidates_near_a_failed_site_are_skipped(planner_pipeline, obstacle_map, monkeypatch, radius, refinements,
                                                    fallback_targets):
    """With one SCvx iteration no refinement converges: every candidate (or, none admissible, every cell near
    the samples' mean) is refined while no site is excluded, and only the first when its failure excludes
    every other site. A failed sample refinement abandons the guess, not the site: the no-model fallback after
    it still refines its first target, and its own failure excludes the rest. Fixed sites (a box width of 0)
    make every distinct sample site a region of its own, whatever the model's scatter."""
    monkeypatch.setattr(context_module, "FAILED_SITE_RADIUS", radius)
    config = PlannerConfig(**{**SMALL, "cold_start": False}, selection={"composition": {"site_box_width": 0.0}})
    config = dataclasses.replace(config, scvx=ScvxSettings(max_iterations=1))
    plan = Planner(planner_pipeline, config).plan(Problem().x0, obstacle_map)
    refined = [r for r in plan.message.split("; ") if r.startswith(("candidate", "cell"))]
    assert not plan.status.accepted and len(refined) == refinements, plan.message
    assert sum(r.startswith("target") for r in plan.message.split("; ")) == fallback_targets, plan.message
    assert all("did not converge" in r for r in refined)


def test_projected_candidates_keep_the_thrust_bounds_and_the_landing_box(planner_pipeline, obstacle_map):
    config = PlannerConfig(**{**SMALL, "projection": True, "max_refinements": 1})
    plan = Planner(planner_pipeline, config).plan(Problem().x0, obstacle_map)
    thrust = np.linalg.norm(plan.candidates[:-1, :, L.T], axis=-1)   # the samples (their mean is not projected)
    problem = Problem()
    assert thrust.min() >= problem.T_min - 1e-6 and thrust.max() <= problem.T_max + 1e-6
    assert config.landing_box.contains(plan.candidates[:, -1, 0:2]).all()
    assert np.abs(plan.candidates[:, 0, :L.STATE_DIM] - problem.x0).max() == 0.0   # inpainting still exact


def test_candidates_cost_their_predicted_final_time_under_the_risk_constraint(planner, default_plan):
    candidates = default_plan.candidates[:3].copy()
    costs = candidate_costs(candidates, np.zeros(3), planner.config)
    np.testing.assert_allclose(costs, [estimate_t_f(c) for c in candidates])
    fuel = dataclasses.replace(planner.config, vehicle={"objective": "fuel"})
    np.testing.assert_allclose(candidate_costs(candidates, np.zeros(3), fuel),
                               candidates[:, 0, L.M] - candidates[:, -1, L.M])


def test_the_model_is_sampled_by_composition_and_diffusion_warm_starts_only():
    assert PlannerConfig().site_selection == "composition" and PlannerConfig().uses_model
    assert not PlannerConfig(site_selection="divert").uses_model
    assert PlannerConfig(site_selection="divert", selection={"divert": {"warm_start": "diffusion"}}).uses_model
    assert not PlannerConfig(site_selection="retrieval").uses_model


def test_the_training_range_is_the_models_own_where_its_file_records_it(planner, bundled_pipeline):
    """The planner model learned in-flight states (Bellman tails): a slow descent is in its range, not Table 2's."""
    state = Problem().x0.copy()
    state[L.V] = (-0.1, 0.1, -0.2)
    assert planner.out_of_range(state) == []
    table2 = Planner(bundled_pipeline, planner.config)   # the energy model records no range: Table 2 widened
    assert any(reason.startswith("v_z0") for reason in table2.out_of_range(state))
    state[L.R_Z] = 9.0
    assert any(reason.startswith("r_z0") for reason in planner.out_of_range(state))


@pytest.mark.parametrize("seed", range(8))
def test_any_map_in_the_physical_range_gets_a_typed_plan_never_an_exception(planner, seed):
    """Shapes up to 65,536 cells, resolutions log-uniform over the physical range, origins on and off the
    landing box: every plan returns a status (an exception would be the node's "internal error"), and an
    accepted one lands on admissible, mapped terrain."""
    rng = np.random.default_rng(100 + seed)
    height = int(rng.integers(1, 257))
    width = int(rng.integers(1, 65536 // height + 1))
    resolution = float(10 ** rng.uniform(*np.log10(RESOLUTION_RANGE)))
    origin = rng.uniform(-6.0, 6.0, 2) - rng.uniform(0.0, 1.0, 2) * np.array([width, height]) * resolution
    risk_map = RiskMap((rng.random((height, width)) < 0.3).astype(float), origin, resolution)
    plan = planner.plan(Problem().x0, risk_map, deadline_s=3.0)
    assert isinstance(plan.status, PlanStatus) and plan.message is not None
    if plan.status.accepted:
        assert risk_map.contains(plan.landing_site)
        assert risk_map.lookup(plan.landing_site) <= planner.config.risk_threshold + 1e-9


def test_a_map_whose_one_cell_covers_the_landing_box_is_planned_on(planner):
    plan = planner.plan(Problem().x0, RiskMap(np.zeros((81, 81)), (-4.0, -4.0), 1e9))
    assert plan.status.accepted, plan.message

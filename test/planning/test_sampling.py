"""The planner's sampling (difftraj_ros.planning.sampling): the one sampler factory and the ensemble mean."""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.planning.sampling import ensemble_mean, planner_sampler
from difftraj_ros.vehicle.problem import Problem

CONFIG = dict(candidates=6, max_refinements=1, deadline_s=120.0, risk_threshold=0.2)


def test_the_factory_samples_exactly_the_planners_candidates(planner_pipeline, obstacle_map):
    config = PlannerConfig(**CONFIG)
    plan = Planner(planner_pipeline, config).plan(Problem().x0, obstacle_map, seed=5)
    problem = config.problem_for(Problem().x0, (0.0, 0.0), planner_pipeline.horizon)
    sampler, options = planner_sampler(planner_pipeline, config, problem, site_given=False, risk_map=obstacle_map)
    samples = sampler.sample(config.candidates, sampler=config.sampler, steps=config.steps, seed=5, **options)
    assert np.array_equal(samples, plan.candidates[:config.candidates])   # "as the planner samples", by construction
    assert not options["use_site"] and np.ptp(samples[:, -1, 0]) > 0.0   # the site is the model's to choose


def test_site_given_samples_land_on_the_site_and_start_at_the_state(planner_pipeline):
    config = PlannerConfig(**CONFIG)
    problem = config.problem_for(Problem().x0, (0.5, -0.5), planner_pipeline.horizon)
    sampler, options = planner_sampler(planner_pipeline, config, problem, site_given=True)
    samples = sampler.sample(4, sampler=config.sampler, steps=config.steps, seed=0, **options)
    assert options["use_site"] and np.all(samples[:, -1, L.R_XY] == (0.5, -0.5))
    assert np.all(samples[:, 0, :L.STATE_DIM] == problem.x0)


def test_the_ensemble_mean_keeps_the_exact_entries_and_unit_quaternions():
    samples = np.random.default_rng(0).normal(size=(5, 20, L.CHANNELS))
    samples[:, 0] = samples[0, 0]                                  # an inpainted node, equal in every sample
    mean = ensemble_mean(samples)
    assert np.array_equal(mean[0, :L.Q.start], samples[0, 0, :L.Q.start])
    np.testing.assert_allclose(np.linalg.norm(mean[:, L.Q], axis=1), 1.0)
    np.testing.assert_allclose(mean[1:, L.R], samples[:, 1:, L.R].mean(axis=0))

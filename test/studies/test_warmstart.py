import json

import numpy as np
import torch
from conftest import SAMPLED_INDICES, sampled_problem

from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.studies.warmstart import (
    METHODS,
    RegressionBaseline,
    boundary_inpainting,
    evaluate_warmstart,
    format_warmstart_report,
    problem_features,
    rank_samples,
)
from difftraj_ros.vehicle.problem import Problem


def training_set(sampled_solutions):
    problems = [problem for problem, _ in sampled_solutions.values()]
    features = np.stack([problem_features(p) for p in problems])
    return features, np.stack([solution.trajectory for _, solution in sampled_solutions.values()])


def test_problem_features_hold_the_sampled_parameters():
    problem = sampled_problem(SAMPLED_INDICES[0])
    features = problem_features(problem)
    assert features.shape == (20,)
    np.testing.assert_allclose(features[:3], problem.r0)
    np.testing.assert_allclose(features[-2:], problem.landing_site)
    assert features[17] == np.radians(problem.gimbal_max_deg)


def test_boundary_inpainting_fixes_both_ends_but_not_the_final_mass():
    problem = Problem()
    constraints = boundary_inpainting(problem, 20)
    entries = dict(zip(zip(constraints.nodes, constraints.channels), constraints.values))
    assert all(entries[(0, c)] == v for c, v in enumerate(problem.x0))
    assert all(entries[(19, c)] == v for c, v in enumerate(problem.final_state()))
    assert (19, L.M) not in entries and len(entries) == 14 + 13


def test_ranking_prefers_a_real_solution_over_a_corrupted_one(default_solution):
    pipeline = TrajectoryPipeline.from_file(device="cpu")
    real = default_solution[1].trajectory
    corrupted = real + np.random.default_rng(0).normal(scale=0.5, size=real.shape) * pipeline.scaler.scale
    assert rank_samples(pipeline, np.stack([corrupted, real])).tolist() == [1, 0]


def test_regression_baseline_training_lowers_the_loss(sampled_solutions):
    features, trajectories = training_set(sampled_solutions)
    baseline = RegressionBaseline(features, trajectories, hidden=32, seed=0)
    index = torch.arange(len(features))
    before = float(baseline.loss(index).detach())
    baseline.fit(steps=100, batch_size=len(features))
    assert float(baseline.loss(index).detach()) < 0.5 * before
    assert baseline.predict(sampled_problem(SAMPLED_INDICES[0])).shape == (20, L.CHANNELS)


def test_warmstart_study_reports_every_method(tiny_model_file, sampled_solutions, tmp_path):
    pipeline = TrajectoryPipeline.from_file(tiny_model_file, device="cpu")
    features, trajectories = training_set(sampled_solutions)
    report = evaluate_warmstart(pipeline, features, trajectories, n=1, seed=2, samples=2, out_dir=tmp_path,
                                min_thrust_to_weight=1.5, regression_steps=5, progress=False)
    assert set(report["methods"]) == set(METHODS) and len(report["rows"]) == len(METHODS)
    assert report["methods"]["cold"]["speedup_median"] in (1.0, None)
    json.loads((tmp_path / "report.json").read_text())
    assert (tmp_path / "warmstart.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "best_of_n" in format_warmstart_report(report)

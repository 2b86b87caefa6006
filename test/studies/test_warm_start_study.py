import json

import numpy as np
import torch
from conftest import SAMPLED_INDICES, sampled_problem

from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.studies.warm_start import METHODS, RegressionBaseline, evaluate_warmstart, format_warmstart_report


def training_set(sampled_solutions):
    problems = [problem for problem, _ in sampled_solutions.values()]
    features = np.stack([condition_vector(p) for p in problems])
    return features, np.stack([solution.trajectory for _, solution in sampled_solutions.values()])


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

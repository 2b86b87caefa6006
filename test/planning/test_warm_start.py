"""Diffusion warm starts (difftraj_ros.planning.warm_start) and `difftraj solve --warm-start diffusion`."""

import json

import numpy as np
import pytest
from conftest import SAMPLED_INDICES, sampled_problem

from difftraj_ros.cli import main
from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.data.conditions import training_set
from difftraj_ros.diffusion.conditioning import CONDITION_DIM, condition_vector
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.training import TrainConfig, Trainer
from difftraj_ros.planning.warm_start import diffusion_guess, rank_samples
from difftraj_ros.vehicle.problem import Problem

# 200 steps: enough for the 7 trajectories that a warm start from the tiny model converges.
TINY = {"widths": (8, 16), "time_dim": 16, "diffusion_steps": 50, "batch_size": 8, "steps": 200, "warmup_steps": 5,
        "validation_fraction": 0.0, "validation_every": 10, "checkpoint_every": 30}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory, sampled_solutions, default_solution):
    """A dataset folder (records only) of the sampled problems and the default problem."""
    folder = tmp_path_factory.mktemp("dataset")
    pairs = list(sampled_solutions.values()) + [default_solution]
    with open(folder / "records.jsonl", "w") as f:
        for index, (problem, solution) in enumerate(pairs):
            f.write(json.dumps({"index": index, "seed": 7, "problem": problem.to_dict(),
                                "thrust_to_weight": problem.thrust_to_weight, "converged": True,
                                "reason": "converged", "iterations": solution.iterations, "t_f": solution.t_f,
                                "trajectory": solution.trajectory.tolist(), "solve_time_s": 0.1}) + "\n")
    return folder


@pytest.fixture(scope="module")
def tiny_conditioned_model(tmp_path_factory, tiny_dataset):
    trajectories, conditions = training_set(tiny_dataset)
    out = tmp_path_factory.mktemp("conditioned") / "model.pt"
    Trainer(TrainConfig(**TINY), trajectories, out, conditions=conditions).run(progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_conditioned_pipeline(tiny_conditioned_model):
    return TrajectoryPipeline.from_file(tiny_conditioned_model, device="cpu")


def test_condition_vector_holds_the_sampled_parameters():
    problem = sampled_problem(SAMPLED_INDICES[0])
    features = condition_vector(problem)
    assert features.shape == (CONDITION_DIM,)
    np.testing.assert_allclose(features[:3], problem.r0)
    np.testing.assert_allclose(features[-2:], problem.landing_site)
    assert features[17] == np.radians(problem.gimbal_max_deg)


@pytest.mark.parametrize("criterion", ["defect", "energy"])
def test_ranking_prefers_a_real_solution_over_a_corrupted_one(default_solution, criterion):
    pipeline = TrajectoryPipeline.from_file(device="cpu")
    problem, solution = default_solution
    real = solution.trajectory
    corrupted = real + np.random.default_rng(0).normal(scale=0.5, size=real.shape) * pipeline.scaler.scale
    condition = condition_vector(problem) if pipeline.conditioned else None
    assert rank_samples(pipeline, np.stack([corrupted, real]), criterion, condition).tolist() == [1, 0]


def test_unknown_ranking_is_refused(tiny_conditioned_pipeline):
    with pytest.raises(ConfigError, match="unknown ranking"):
        rank_samples(tiny_conditioned_pipeline, np.zeros((2, 20, L.CHANNELS)), "fuel")


def test_guess_meets_the_boundary_conditions(tiny_conditioned_pipeline):
    problem = Problem()
    guess, seconds = diffusion_guess(tiny_conditioned_pipeline, problem, samples=3, steps=3)
    assert guess.shape == (20, L.CHANNELS) and seconds > 0
    np.testing.assert_allclose(guess[0, :L.STATE_DIM], problem.x0)
    np.testing.assert_allclose(guess[-1, L.R], [*problem.landing_site, 0.0])


def test_training_set_pairs_trajectories_with_their_conditions(tiny_dataset):
    trajectories, conditions = training_set(tiny_dataset)
    assert trajectories.shape[1:] == (20, L.CHANNELS) and conditions.shape == (len(trajectories), CONDITION_DIM)
    with pytest.raises(ConfigError, match="dataset folder"):
        training_set(tiny_dataset / "x.npy")


def test_solve_warm_start_diffusion_converges_and_reports_the_guess_time(tiny_conditioned_model, tmp_path):
    problem_file, out = tmp_path / "problem.json", tmp_path / "solution.json"
    problem_file.write_text(json.dumps(Problem().to_dict()))
    code = main(["solve", str(problem_file), "--warm-start", "diffusion", "--samples", "2", "--model",
                 str(tiny_conditioned_model), "--device", "cpu", "--out", str(out)])
    record = json.loads(out.read_text())
    assert code == 0 and record["converged"]
    assert record["guess_time_s"] > 0 and record["solve_time_s"] > 0

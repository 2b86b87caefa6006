"""Shared fixtures: SCvx solutions computed once per test session.

A solve takes 0.1–0.7 s, so the solutions that several tests inspect are solved here, once, and
shared.
"""

from pathlib import Path

import numpy as np
import pytest

from difftraj_ros.scvx import solver as scvx
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

SAMPLE_SEED = 7
SAMPLE_SCAN = range(40)        # indices scanned for well-posed problems
SAMPLE_COUNT = 6
MIN_THRUST_TO_WEIGHT = 1.5


def sampled_indices():
    """The first SAMPLE_COUNT indices of stream SAMPLE_SEED with thrust-to-weight >= 1.5."""
    distribution = ProblemDistribution()
    indices = [i for i in SAMPLE_SCAN
               if distribution.sample(problem_rng(SAMPLE_SEED, i)).thrust_to_weight >= MIN_THRUST_TO_WEIGHT]
    return indices[:SAMPLE_COUNT]


SAMPLED_INDICES = sampled_indices()


def pytest_generate_tests(metafunc):
    """Any test taking ``sampled_index`` runs once per sampled problem."""
    if "sampled_index" in metafunc.fixturenames:
        metafunc.parametrize("sampled_index", SAMPLED_INDICES, ids=[f"seed{SAMPLE_SEED}-{i}" for i in SAMPLED_INDICES])


def sampled_problem(index):
    return ProblemDistribution().sample(problem_rng(SAMPLE_SEED, index))


@pytest.fixture(scope="session")
def sampled_solutions():
    """``{index: (problem, solution)}`` for the sampled problems, each solved once (cold start)."""
    out = {}
    for index in SAMPLED_INDICES:
        problem = sampled_problem(index)
        out[index] = (problem, scvx.solve(problem))
    return out


@pytest.fixture(scope="session")
def default_solution():
    """``(Problem(), its minimum-time solution)``."""
    problem = Problem()
    return problem, scvx.solve(problem)


@pytest.fixture(scope="session")
def variant_solutions():
    """Solutions of the default problem with one structural change each, solved once.

    Keys: ``fuel`` (objective="fuel"), ``free_site`` (landing_site=None, default box),
    ``tight_box`` (landing_site=None, a box that excludes the unconstrained landing point),
    ``glideslope`` (glideslope_deg=20), ``free_attitude`` (q0=None).
    """
    base = Problem()
    problems = {
        "fuel": base.replace(objective="fuel"),
        "free_site": base.replace(landing_site=None),
        "tight_box": base.replace(landing_site=None, landing_box=(-1.0, 0.5, -1.0, 0.5)),
        "glideslope": base.replace(glideslope_deg=20.0),
        "free_attitude": base.replace(q0=None),
    }
    return {name: (problem, scvx.solve(problem)) for name, problem in problems.items()}


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


TINY_TRAIN_CONFIG = {"widths": (8, 16), "time_dim": 16, "diffusion_steps": 50, "batch_size": 8, "steps": 30,
                     "warmup_steps": 5, "validation_fraction": 0.0, "validation_every": 10, "checkpoint_every": 30}


@pytest.fixture(scope="session")
def solved_trajectories(sampled_solutions, default_solution):
    """``(7, K, 17)``: the sampled solutions and the default problem's."""
    solutions = [solution for _, solution in sampled_solutions.values()] + [default_solution[1]]
    return np.stack([solution.trajectory for solution in solutions])


@pytest.fixture(scope="session")
def tiny_model_file(tmp_path_factory, solved_trajectories):
    """Path of a tiny energy model (8/16-wide U-Net, T = 50) trained 30 steps on ``solved_trajectories``."""
    from difftraj_ros.diffusion.training import TrainConfig, Trainer

    out = tmp_path_factory.mktemp("tiny_model") / "model.pt"
    Trainer(TrainConfig(**TINY_TRAIN_CONFIG), solved_trajectories, out).run(progress=False)
    return out


from planner_harness import harness  # noqa: E402,F401  (the planner node under test)
from ros_support import executor, ros_context  # noqa: E402,F401  (fixtures for the ROS tests)


@pytest.fixture(scope="session")
def bundled_pipeline():
    """The bundled model, loaded once, on the CPU."""
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline

    return TrajectoryPipeline.from_file(device="cpu")


@pytest.fixture(scope="session")
def planner_pipeline():
    """The planner's bundled model (models/planner.pt, forward-only), loaded once, on the CPU."""
    from difftraj_ros.diffusion.checkpoint import BUNDLED_PLANNER
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline

    return TrajectoryPipeline.from_file(BUNDLED_PLANNER, device="cpu")


@pytest.fixture(scope="session")
def obstacle_map():
    """An Algorithm-1 risk map of the random obstacle field of seed 0 (80 × 80 over [−4, 4]²)."""
    from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field

    return RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng(0)))


def pytest_collection_modifyitems(config, items):
    """Mark tests by folder: ``ros`` for test/ros/, ``process`` (and ``slow``) for test/process/."""
    root = Path(__file__).resolve().parent
    for item in items:
        folder = Path(str(item.fspath)).resolve().relative_to(root).parts[0]
        if folder == "ros":
            item.add_marker(pytest.mark.ros)
        elif folder == "process":
            item.add_marker(pytest.mark.process)
            item.add_marker(pytest.mark.slow)

"""The bundled model (difftraj_ros/models/default.pt) and the sampling front end."""

import numpy as np
import pytest

from difftraj_ros.cli import main
from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.checkpoint import BUNDLED_MODEL
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng


@pytest.fixture(scope="module")
def bundled():
    return TrajectoryPipeline.from_file(device="cpu")


def test_bundled_model_is_a_trained_energy_model(bundled):
    assert BUNDLED_MODEL.is_file()
    assert bundled.model.has_energy
    assert bundled.schedule.train_steps == 1000
    assert bundled.info["training"]["n_train"] >= 1000   # 1,134 of the regenerated set (README)
    assert bundled.info["training"]["steps"] == bundled.info["training"]["config"]["steps"]


def test_bundled_samples_are_physical_trajectories(bundled):
    assert bundled.conditioned
    # A Table 2 problem (Problem()'s m_dry = 2.2 lies outside the training range [0.1, 2]).
    problem = ProblemDistribution().sample(problem_rng(7, 0))
    samples = ComposedSampler(bundled).sample(64, steps=20, seed=0, condition=condition_vector(problem))
    assert samples.shape == (64, 20, L.CHANNELS)
    assert np.all(np.isfinite(samples))
    q_norm = np.linalg.norm(samples[:, :, L.Q], axis=-1)
    assert np.median(np.abs(q_norm - 1)) < 0.02
    assert np.all(np.abs(q_norm - 1) < 0.15)
    # Physical units, not scaled ones: the landing node sits on the ground and masses are positive
    # (a few samples of the model trained on 1,134 trajectories land up to ~1 unit high: README).
    assert np.mean(np.abs(samples[:, -1, 2]) < 0.2) >= 0.9
    assert np.all(samples[:, :, L.M] > 0)
    # Conditioned: the samples start nearer the problem's initial position than unconditioned ones.
    prior = ComposedSampler(bundled).sample(64, steps=20, seed=0)
    def start_error(z):
        return np.median(np.linalg.norm(z[:, 0, L.R] - problem.r0, axis=1))
    assert start_error(samples) < 0.5 * start_error(prior)


def test_sampling_is_reproducible_for_a_seed(bundled):
    a = ComposedSampler(bundled).sample(4, steps=5, seed=11)
    b = ComposedSampler(bundled).sample(4, steps=5, seed=11)
    c = ComposedSampler(bundled).sample(4, steps=5, seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    ddpm = ComposedSampler(bundled).sample(2, sampler="ddpm", steps=10, seed=11)
    assert ddpm.shape == (2, 20, L.CHANNELS)


def test_sample_command_writes_the_array(tiny_model_file, tmp_path):
    out = tmp_path / "samples.npy"
    assert main(["sample", "--model", str(tiny_model_file), "--n", "3", "--steps", "4", "--out", str(out)]) == 0
    assert np.load(out).shape == (3, 20, L.CHANNELS)
    assert main(["sample", "--model", str(tmp_path / "missing.pt"), "--n", "3", "--out", str(out)]) == 2

"""The numpy student equals the torch student: network output, DDIM samples, and the shipped ``.npz``;
``solve --warm-start diffusion`` uses it without importing torch and converges."""

import numpy as np
import pytest
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.diffusion.checkpoint import BUNDLED_STUDENT
from difftraj_ros.diffusion.numpy_student import BUNDLED_NUMPY_STUDENT, NumpyStudent, export
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.planning.inpainting import problem_inpainting
from difftraj_ros.planning.warm_start import numpy_guess, problem_condition
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem


@pytest.fixture(scope="module")
def student():
    return TrajectoryPipeline.from_file(BUNDLED_STUDENT, device="cpu")


@pytest.fixture(scope="module")
def numpy_student():
    return NumpyStudent.from_file()


@pytest.mark.parametrize("t", [0, 30, 300, 900])
@pytest.mark.parametrize("conditioned", [True, False], ids=["conditioned", "unconditional"])
def test_the_numpy_network_equals_torch(student, numpy_student, t, conditioned):
    x = torch.randn(5, 20, 17, generator=torch.Generator().manual_seed(t))
    cond = student.condition_input(problem_condition(student, Problem()), 5) if conditioned else None
    with torch.inference_mode():
        expected = student.eps(x, t, cond).numpy()
    got = numpy_student.eps(x.numpy(), t, None if cond is None else cond.numpy())
    assert got.dtype == np.float32 and np.abs(got - expected).max() <= 1e-5


@pytest.mark.parametrize("steps", [2, 5, 10])
def test_numpy_samples_equal_the_torch_sampler_from_the_same_noise(student, numpy_student, steps):
    problem = Problem()
    known = problem_inpainting(problem, 20, site=True)
    composed = ComposedSampler(student, inpainting=known)
    expected = composed.sample(4, steps=steps, seed=3, condition=problem_condition(student, problem))
    noise = torch.randn((4, 20, 17), generator=torch.Generator().manual_seed(3)).numpy()   # the loop's x_T
    got = numpy_student.sample(4, steps, known=(known.nodes, known.channels, known.values),
                               condition=problem_condition(student, problem), noise=noise)
    scaled = student.scaler.transform
    # float32 rounding of ε (≤ 1e-6) is amplified by 1/√ᾱ (100 at the first step) in x̂_0: 1e-4 scaled units
    assert np.abs(scaled(got) - scaled(expected)).max() <= 1e-4 and known.max_error(got) == 0.0


def test_the_shipped_npz_is_the_bundled_student(tmp_path):
    fresh = export(BUNDLED_STUDENT, tmp_path / "student.npz")
    with np.load(fresh) as new, np.load(BUNDLED_NUMPY_STUDENT) as shipped:
        assert sorted(new.files) == sorted(shipped.files)
        assert all(np.array_equal(new[key], shipped[key]) for key in new.files)
    with pytest.raises(ValueError, match="forward-only"):
        export(BUNDLED_STUDENT.with_name("default.pt"), tmp_path / "teacher.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot load"):
        NumpyStudent.from_file(tmp_path / "broken.npz")


def test_a_numpy_guess_warm_starts_scvx_to_the_cold_optimum(numpy_student):
    problem = Problem()
    guess, seconds = numpy_guess(numpy_student, problem, samples=8, steps=5)
    warm, cold = solve(problem, initial_guess=guess), solve(problem)
    assert warm.converged and seconds > 0.0 and warm.iterations < cold.iterations
    assert warm.t_f == pytest.approx(cold.t_f, rel=5e-3)
    assert final_error(problem, warm.trajectory, warm.t_f) < 1e-3

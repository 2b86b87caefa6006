"""Problem conditioning (difftraj_ros.diffusion.conditioning): FiLM U-Net, masks, guidance, model files."""

import numpy as np
import pytest
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.terms import ModelEnergy, Negation
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.checkpoint import FORMAT, ModelFileError, load_model
from difftraj_ros.diffusion.conditioning import (
    CONDITION_DIM,
    FLAGS,
    ConditionScaler,
    condition_input,
    condition_vector,
    drop_masks,
)
from difftraj_ros.diffusion.model import build_model, log_density_energy
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule
from difftraj_ros.diffusion.training import TrainConfig, Trainer
from difftraj_ros.vehicle.problem import Problem

TINY = {"widths": (8, 16), "time_dim": 16, "diffusion_steps": 50, "batch_size": 8, "steps": 20, "warmup_steps": 5,
        "validation_fraction": 0.0, "validation_every": 10, "checkpoint_every": 20}


def conditions_of(count):
    """``count`` distinct conditions around the default problem."""
    base = condition_vector(Problem())
    return base + np.linspace(0.0, 0.5, count)[:, None] * np.ones(CONDITION_DIM)


@pytest.fixture(scope="module")
def conditioned_file(tmp_path_factory, solved_trajectories):
    out = tmp_path_factory.mktemp("conditioned") / "model.pt"
    Trainer(TrainConfig(**TINY), solved_trajectories, out, conditions=conditions_of(len(solved_trajectories))).run(
        progress=False)
    return out


@pytest.fixture(scope="module")
def pipeline(conditioned_file):
    return TrajectoryPipeline.from_file(conditioned_file, device="cpu")


@pytest.fixture
def film_model():
    torch.manual_seed(0)
    model = build_model("unet1d", "energy", widths=(8, 16), time_dim=16, condition_dim=CONDITION_DIM + FLAGS).double()
    for p in model.parameters():   # random (not zero-initialized) FiLM layers, so the condition matters
        p.data.normal_(0.0, 0.3)
    return model


def inputs(conditions, use_condition=True, use_site=True):
    count = len(conditions)
    return condition_input(torch.as_tensor(conditions, dtype=torch.float64), torch.full((count,), use_condition),
                           torch.full((count,), use_site))


def test_condition_vector_reads_a_problem():
    problem = Problem()
    c = condition_vector(problem)
    assert c.shape == (CONDITION_DIM,)
    np.testing.assert_allclose(c[:3], problem.r0)
    assert c[13] == problem.m_wet and c[17] == pytest.approx(np.radians(problem.gimbal_max_deg))
    np.testing.assert_allclose(c[-2:], problem.landing_site)
    free = condition_vector(problem.replace(landing_site=None, q0=None))
    np.testing.assert_allclose(free[6:10], [1, 0, 0, 0])
    np.testing.assert_allclose(free[-2:], [0, 0])


def test_two_conditions_give_different_outputs_and_dropout_is_the_unconditional_model(film_model):
    x, t = torch.randn(2, 20, 17, dtype=torch.float64), torch.tensor([10, 10])
    a, b = np.random.default_rng(0).normal(size=(2, CONDITION_DIM))
    same_x = x[:1].expand(2, -1, -1)
    out = film_model.network(same_x, t, inputs(np.stack([a, b])))
    assert not torch.allclose(out[0], out[1])
    # A dropped condition is the all-zero input, whatever the condition was: the unconditional model.
    dropped = film_model.network(same_x, t, inputs(np.stack([a, b]), use_condition=False))
    torch.testing.assert_close(dropped[0], dropped[1])
    torch.testing.assert_close(dropped, film_model.network(same_x, t))


def test_a_hidden_site_does_not_reach_the_network(film_model):
    x, t = torch.randn(1, 20, 17, dtype=torch.float64).expand(2, -1, -1), torch.tensor([3, 3])
    c = np.random.default_rng(1).normal(size=(2, CONDITION_DIM))
    c[1, :18] = c[0, :18]   # same state and vehicle, different sites
    hidden = film_model.network(x, t, inputs(c, use_site=False))
    torch.testing.assert_close(hidden[0], hidden[1])
    shown = film_model.network(x, t, inputs(c))
    assert not torch.allclose(shown[0], shown[1])


def test_drop_masks_follow_their_rates():
    generator = torch.Generator().manual_seed(0)
    use_condition, use_site = drop_masks(20000, 0.1, 0.25, generator)
    assert abs(float((~use_condition).float().mean()) - 0.1) < 0.01
    assert abs(float((~use_site).float().mean()) - 0.25) < 0.01


def test_guidance_is_the_negation_composition(film_model):
    """CFG with weight w: E = (1 + w) E(x|c) − w E(x) equals the Negation of the unconditional term."""
    schedule = NoiseSchedule(50)
    pipeline = TrajectoryPipeline(film_model, RobustScaler(np.zeros(17), np.ones(17)), schedule,
                                  {"condition": ConditionScaler(np.zeros(CONDITION_DIM),
                                                                np.ones(CONDITION_DIM)).to_dict()})
    x = torch.randn(3, 20, 17, dtype=torch.float64)
    cond = inputs(np.random.default_rng(2).normal(size=(3, CONDITION_DIM)))
    w, t = 1.5, 20
    guided = ModelEnergy(pipeline, cond, guidance=w)
    negation = Negation(ModelEnergy(pipeline, cond), ModelEnergy(pipeline), alpha=w)
    torch.testing.assert_close(guided(x, t), negation(x, t))
    expected = ((1 + w) * log_density_energy(film_model, x, t, schedule, cond)
                - w * log_density_energy(film_model, x, t, schedule))
    torch.testing.assert_close(guided(x, t), expected)
    # ... and its ε is (1 + w) ε(x|c) − w ε(x), as the pipeline's guided ε.
    eps_c, eps_u = pipeline.eps(x, t, cond), pipeline.eps(x, t)
    torch.testing.assert_close(guided.eps(x, t), (1 + w) * eps_c - w * eps_u)
    torch.testing.assert_close(pipeline.eps(x, t, cond, guidance=w), (1 + w) * eps_c - w * eps_u)


def test_conditioned_model_file_round_trip_and_samples(pipeline, conditioned_file):
    assert pipeline.conditioned and pipeline.model.condition_dim == CONDITION_DIM + FLAGS
    info = load_model(conditioned_file)[3]
    assert info["format_version"] == 2 and info["condition"]["names"][0] == "r_x0"
    c0, c1 = conditions_of(2)
    a = ComposedSampler(pipeline).sample(3, steps=4, seed=0, condition=c0)
    b = ComposedSampler(pipeline).sample(3, steps=4, seed=0, condition=c1)
    np.testing.assert_array_equal(a, ComposedSampler(pipeline).sample(3, steps=4, seed=0, condition=c0))
    assert not np.allclose(a, b)
    per_sample = ComposedSampler(pipeline).sample(2, steps=4, seed=0, condition=np.stack([c0, c1]), batch_size=1)
    assert per_sample.shape == (2, 20, 17) and np.all(np.isfinite(per_sample))
    with pytest.raises(ValueError, match="shape"):
        ComposedSampler(pipeline).sample(2, steps=4, condition=np.zeros(5))


def test_version_1_model_files_load_without_a_condition(tiny_model_file, tmp_path):
    """The format before conditioning (no condition_dim, no condition entry) still loads."""
    data = torch.load(tiny_model_file, weights_only=True)
    data["format_version"] = 1
    del data["model"]["condition_dim"], data["condition"]
    old = tmp_path / "v1.pt"
    torch.save(data, old)
    pipeline = TrajectoryPipeline.from_file(old, device="cpu")
    assert not pipeline.conditioned and pipeline.model.condition_dim == 0
    assert ComposedSampler(pipeline).sample(2, steps=3).shape == (2, 20, 17)
    with pytest.raises(ValueError, match="unconditioned"):
        ComposedSampler(pipeline).sample(2, steps=3, condition=condition_vector(Problem()))


def test_non_finite_weights_are_refused(conditioned_file, tmp_path):
    data = torch.load(conditioned_file, weights_only=True)
    key = next(k for k, v in data["state_dict"].items() if v.is_floating_point())
    data["state_dict"][key] = data["state_dict"][key].clone().fill_(float("nan"))
    bad = tmp_path / "nan.pt"
    torch.save(data, bad)
    with pytest.raises(ModelFileError, match="non-finite weights"):
        load_model(bad)
    assert data["format"] == FORMAT


def test_a_condition_scaler_that_does_not_fit_is_refused(conditioned_file, tmp_path):
    data = torch.load(conditioned_file, weights_only=True)
    data["condition"] = None
    bad = tmp_path / "mismatch.pt"
    torch.save(data, bad)
    with pytest.raises(ModelFileError, match="condition_dim"):
        load_model(bad)


def test_training_without_conditions_gives_an_unconditioned_model(solved_trajectories, tmp_path):
    assert Trainer(TrainConfig(**TINY), solved_trajectories, tmp_path / "m.pt").model.condition_dim == 0
    with pytest.raises(ConfigError, match="conditions"):
        Trainer(TrainConfig(**TINY), solved_trajectories, tmp_path / "m.pt", conditions=np.zeros((2, 20)))
    with pytest.raises(ValueError, match="unet1d"):
        build_model("unet2d", condition_dim=CONDITION_DIM + FLAGS)

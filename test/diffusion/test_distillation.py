"""Distillation of a forward-only student from an energy teacher (difftraj_ros.diffusion.distillation)."""

import numpy as np
import pytest
import torch

from difftraj_ros.diffusion.checkpoint import load_model
from difftraj_ros.diffusion.conditioning import condition_input, inpainted_mask
from difftraj_ros.diffusion.distillation import DistillConfig, Distiller
from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.schedule import NoiseSchedule

TINY = {"steps": 6, "batch_size": 8, "warmup_steps": 2, "validation_every": 3, "checkpoint_every": 3}


@pytest.fixture(scope="module")
def teacher(tmp_path_factory, solved_trajectories):
    from test_conditioning import TINY as TINY_TRAIN
    from test_conditioning import conditions_of

    from difftraj_ros.diffusion.training import TrainConfig, Trainer

    out = tmp_path_factory.mktemp("teacher") / "model.pt"
    Trainer(TrainConfig(**TINY_TRAIN), solved_trajectories, out, conditions=conditions_of(len(solved_trajectories))
            ).run(progress=False)
    return TrajectoryPipeline.from_file(out, device="cpu")


def test_v_parameterization_is_the_stated_eps_and_x0():
    torch.manual_seed(0)
    model = build_model(widths=(8, 16), time_dim=16, parameterization="v", diffusion_steps=50).eval()
    schedule = NoiseSchedule(50)
    x, t = torch.randn(3, 20, 17), torch.tensor([0, 20, 40])
    with torch.no_grad():
        v = model.network(x, t)
        abar = schedule.alpha_bar[t].float().view(-1, 1, 1)
        torch.testing.assert_close(model.eps(x, t), (1 - abar).sqrt() * x + abar.sqrt() * v)
        x0 = (x - (1 - abar).sqrt() * model.eps(x, t)) / abar.sqrt()
        torch.testing.assert_close(x0, abar.sqrt() * x - (1 - abar).sqrt() * v, rtol=1e-3, atol=1e-3)
    assert not model.has_energy and "alpha_bar" not in model.state_dict()


def test_distilled_student_is_a_drop_in_model_file_and_resumes(teacher, solved_trajectories, tmp_path):
    conditions = np.repeat(teacher.condition_scaler.center[None], len(solved_trajectories), axis=0)
    config = DistillConfig(**TINY)

    def distiller(out):
        return Distiller(teacher, solved_trajectories, conditions, out, config,
                         validation=(solved_trajectories[:4], conditions[:4]))

    distiller(tmp_path / "straight.pt").run(progress=False)
    out = tmp_path / "student.pt"
    interrupted = distiller(out)
    step = interrupted.train_step

    def crash_after_the_checkpoint():
        if interrupted.step == 4:
            raise KeyboardInterrupt
        return step()

    interrupted.train_step = crash_after_the_checkpoint
    with pytest.raises(KeyboardInterrupt):
        interrupted.run(progress=False)
    resumed = distiller(out)
    resumed.run(progress=False)
    straight, resumed_weights = load_model(tmp_path / "straight.pt")[0], load_model(out)[0]
    for a, b in zip(straight.state_dict().values(), resumed_weights.state_dict().values()):
        torch.testing.assert_close(a, b)
    model, scaler, schedule, info = load_model(out)
    assert info["model"]["parameterization"] == "v" and info["training"]["steps"] == 6
    assert info["condition"] == teacher.info["condition"] and np.array_equal(scaler.center, teacher.scaler.center)
    student = TrajectoryPipeline.from_file(out, device="cpu")
    assert student.forward_only and student.conditioned
    cond = student.condition_input(conditions[0], 2, use_site=False)
    assert cond.shape == (2, teacher.model.condition_dim)
    assert student.eps(torch.randn(2, 20, 17), 10, cond).shape == (2, 20, 17)
    assert len(info["training"]["history"]["val_loss"]) == 2


def test_batches_carry_the_teachers_masks_and_the_inpainted_entries(teacher, solved_trajectories, tmp_path):
    conditions = np.repeat(teacher.condition_scaler.center[None], len(solved_trajectories), axis=0)
    config = DistillConfig(**dict(TINY, batch_size=400, inpaint_fraction=0.5, condition_dropout=0.1,
                                  site_dropout=0.2))
    distiller = Distiller(teacher, solved_trajectories, conditions, tmp_path / "s.pt", config)
    x_t, t, cond, target = distiller.batch()
    use_condition, use_site = cond[:, -2], cond[:, -1]
    assert abs(float((use_condition == 0).float().mean()) - 0.1) < 0.05
    assert abs(float((use_site[use_condition == 1] == 0).float().mean()) - 0.2) < 0.06
    mask = inpainted_mask(teacher.horizon, teacher.channels)
    clean = (x_t[:, mask][:, None] == distiller.x0[:, mask][None]).all(dim=-1).any(dim=1)
    assert 0.35 < float(clean.float().mean()) < 0.65
    assert int(t.max()) <= teacher.schedule.sampling_start
    torch.testing.assert_close(target, teacher.model.eps(x_t, t, cond))


def test_the_shipped_student_matches_its_teacher_on_held_out_noised_inputs(bundled_pipeline):
    """The bundled ε student against the bundled energy model on noised samples of held-out Table 2 problems.

    Measured: relative ε error 0.1 % at t = 900, 2 % at t = 300, 12 % at t = 30 (where ε_T is sharpest)."""
    from difftraj_ros.composition.composed import ComposedSampler
    from difftraj_ros.data.conditions import table2_conditions
    from difftraj_ros.diffusion.checkpoint import BUNDLED_STUDENT

    student = TrajectoryPipeline.from_file(BUNDLED_STUDENT, device="cpu")
    assert student.forward_only and student.info["condition"] == bundled_pipeline.info["condition"]
    conditions = table2_conditions(32, seed=9)
    x0 = bundled_pipeline.to_scaled(ComposedSampler(bundled_pipeline).sample(32, steps=10, seed=3,
                                                                             condition=conditions))
    flags = torch.ones(32, dtype=torch.bool)
    scaled = torch.as_tensor(bundled_pipeline.condition_scaler.transform(conditions), dtype=torch.float32)
    cond = condition_input(scaled, flags, flags)
    generator = torch.Generator().manual_seed(0)
    for t, bound in ((900, 0.01), (300, 0.06), (30, 0.25)):
        x_t = bundled_pipeline.schedule.add_noise(x0, torch.randn(x0.shape, generator=generator), torch.full((32,), t))
        teacher_eps = bundled_pipeline.eps(x_t, t, cond)
        with torch.inference_mode():
            student_eps = student.eps(x_t, t, cond)
        relative = float(((student_eps - teacher_eps) ** 2).mean() / (teacher_eps ** 2).mean())
        assert relative < bound, (t, relative)

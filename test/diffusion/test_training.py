import dataclasses

import numpy as np
import pytest
import torch
from conftest import TINY_TRAIN_CONFIG

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.data.dataset import load_training_trajectories
from difftraj_ros.diffusion.checkpoint import ModelFileError, load_model
from difftraj_ros.diffusion.training import TrainConfig, Trainer


def tiny_config(**changes):
    return TrainConfig(**{**TINY_TRAIN_CONFIG, **changes})


def test_train_yaml_matches_the_defaults():
    assert TrainConfig.from_yaml("config/train.yaml") == TrainConfig()


def test_a_training_step_reduces_the_loss_on_a_fixed_batch(solved_trajectories):
    """Repeated steps on one fixed batch (same x_0, t, ε) must lower its loss."""
    trainer = Trainer(tiny_config(learning_rate=3e-3, warmup_steps=0), solved_trajectories, "unused.pt")
    x0 = trainer.train_data
    generator = torch.Generator().manual_seed(0)
    t = torch.randint(0, 50, (len(x0),), generator=generator)
    noise = torch.randn(x0.shape, generator=generator)

    def fixed_loss():
        return trainer.model.loss(x0, t, noise, trainer.schedule)

    before = float(fixed_loss().detach())
    for _ in range(20):
        loss = fixed_loss()
        trainer.optimizer.zero_grad()
        loss.backward()
        trainer.optimizer.step()
    assert float(fixed_loss().detach()) < 0.7 * before


def test_training_is_reproducible_and_resume_continues_exactly(solved_trajectories, tmp_path):
    straight = Trainer(tiny_config(steps=8, checkpoint_every=4), solved_trajectories, tmp_path / "a.pt")
    straight.run(progress=False)

    # The same run interrupted right after its step-4 checkpoint.
    interrupted = Trainer(tiny_config(steps=8, checkpoint_every=4), solved_trajectories, tmp_path / "c.pt")
    while interrupted.step < 4:
        interrupted.train_step()
    interrupted.save_state()
    resumed = Trainer(tiny_config(steps=8, checkpoint_every=4), solved_trajectories, tmp_path / "c.pt")
    assert resumed.try_resume() == 4
    resumed.run(progress=False)

    for key, value in straight.ema.state_dict().items():
        assert torch.equal(value, resumed.ema.state_dict()[key]), key
    again = Trainer(tiny_config(steps=8, checkpoint_every=4), solved_trajectories, tmp_path / "d.pt")
    again.run(progress=False)
    assert all(torch.equal(v, again.model.state_dict()[k]) for k, v in straight.model.state_dict().items())


def test_resume_refuses_a_state_from_another_config(solved_trajectories, tmp_path):
    Trainer(tiny_config(steps=2, checkpoint_every=2), solved_trajectories, tmp_path / "m.pt").run(progress=False)
    other = Trainer(tiny_config(steps=2, checkpoint_every=2, learning_rate=5e-4), solved_trajectories,
                    tmp_path / "m.pt")
    with pytest.raises(ModelFileError, match="different config"):
        other.run(progress=False)


def test_checkpoint_round_trip(tiny_model_file, solved_trajectories):
    model, scaler, schedule, info = load_model(tiny_model_file)
    assert schedule.train_steps == TINY_TRAIN_CONFIG["diffusion_steps"]
    assert info["model"]["widths"] == list(TINY_TRAIN_CONFIG["widths"])
    assert info["training"]["steps"] == TINY_TRAIN_CONFIG["steps"]
    np.testing.assert_allclose(scaler.center, np.median(solved_trajectories.reshape(-1, 17), axis=0))
    state = torch.load(tiny_model_file, weights_only=True)["state_dict"]
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())


def test_bad_model_files_give_clear_errors(tiny_model_file, tmp_path):
    with pytest.raises(ModelFileError, match="no such file"):
        load_model(tmp_path / "missing.pt")
    with pytest.raises(ModelFileError, match="is a directory, not a model file"):
        load_model(tmp_path)
    with pytest.raises(ModelFileError, match="not a regular file"):
        load_model("/dev/zero")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(tiny_model_file.read_bytes()[:1000])
    with pytest.raises(ModelFileError, match="truncated or corrupt"):
        load_model(truncated)
    data = torch.load(tiny_model_file, weights_only=True)
    data["model"]["widths"] = [8, 32]
    mismatched = tmp_path / "mismatched.pt"
    torch.save(data, mismatched)
    with pytest.raises(ModelFileError, match="do not match"):
        load_model(mismatched)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(ModelFileError, match="not a difftraj_ros model"):
        load_model(foreign)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="architecture"):
        TrainConfig(architecture="transformer")
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ConfigError, match="ema_decay"):
        dataclasses.replace(TrainConfig(), ema_decay=1.0)


def test_training_data_is_validated(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.full((3, 20, 17), np.nan))
    with pytest.raises(ConfigError, match="non-finite"):
        load_training_trajectories(bad)
    np.save(bad, np.zeros((20, 17)))
    with pytest.raises(ConfigError, match="shape"):
        load_training_trajectories(bad)


def test_train_command_trains_and_resumes(solved_trajectories, tmp_path, capsys):
    import yaml

    from difftraj_ros.cli import main

    data, config, out = tmp_path / "data.npy", tmp_path / "train.yaml", tmp_path / "model.pt"
    np.save(data, solved_trajectories)
    config.write_text(yaml.safe_dump({**TINY_TRAIN_CONFIG, "widths": list(TINY_TRAIN_CONFIG["widths"]), "steps": 4,
                                      "checkpoint_every": 2, "conditioned": False}))  # a bare array: no conditions
    args = ["train", "--data", str(data), "--config", str(config), "--out", str(out)]
    assert main(args) == 0
    assert load_model(out)[3]["training"]["steps"] == 4
    assert main(args) == 0
    assert "resuming from step 4" in capsys.readouterr().out
    assert main(["train", "--data", str(tmp_path / "none.npy"), "--out", str(out)]) == 2


def test_the_v_loss_is_the_eps_loss_over_alpha_bar(solved_trajectories):
    """v-matching ‖v − v_θ‖² equals the ε-matching loss / ᾱ_t, per entry (diffusion/model.py)."""
    trainer = Trainer(tiny_config(parameterization="v", architecture="mlp", widths=(32, 32)), solved_trajectories,
                      "unused.pt")
    x0, model = trainer.train_data[:1], trainer.model
    t, noise = torch.tensor([30]), torch.randn(x0.shape, generator=torch.Generator().manual_seed(1))
    x_t = trainer.schedule.add_noise(x0, noise, t)
    with torch.no_grad():
        eps_loss = float(((model.eps(x_t, t) - noise) ** 2).mean())
    alpha_bar = float(trainer.schedule.alpha_bar_at(t))
    assert float(model.loss(x0, t, noise, trainer.schedule)) == pytest.approx(eps_loss / alpha_bar, rel=1e-4)


@pytest.mark.parametrize("given", [False, True])
def test_site_flags_from_the_data_decide_what_the_network_sees(solved_trajectories, given):
    """A free-site dataset's flags replace the random site dropout (0.5 here): every entry shows the site
    exactly when its flag says so (the condition input's last entry is the m_site flag)."""
    conditions = np.random.default_rng(0).normal(size=(len(solved_trajectories), 20))
    config = tiny_config(condition_dropout=0.0, site_dropout=0.5, batch_size=32, inpaint_fraction=1.0,
                         t_max="sampling")
    trainer = Trainer(config, solved_trajectories, "unused.pt", conditions=conditions,
                      site_given=np.full(len(solved_trajectories), given))
    seen = []
    trainer.model.network.register_forward_hook(lambda module, args, out: seen.append(args[2].clone()))
    trainer.train_step()
    assert seen[0][:, -1].tolist() == [float(given)] * config.batch_size


def test_site_flags_must_match_the_data(solved_trajectories):
    conditions = np.zeros((len(solved_trajectories), 20))
    with pytest.raises(ConfigError, match="site_given"):
        Trainer(tiny_config(), solved_trajectories, "unused.pt", conditions=conditions, site_given=[True])


def test_the_planner_training_config_loads():
    config = TrainConfig.from_yaml("config/train_planner.yaml")
    assert (config.architecture, config.parameterization, config.t_max) == ("mlp", "v", "sampling")


def test_a_smooth_basis_model_round_trips_through_its_file(solved_trajectories, tmp_path):
    config = tiny_config(architecture="mlp", parameterization="v", widths=(16, 16), basis_points=(6, 10, 12, 12, 6))
    out = tmp_path / "basis.pt"
    Trainer(config, solved_trajectories, out).run()
    model, _, _, info = load_model(out)
    assert info["model"]["basis"] == {"points": [6, 10, 12, 12, 6], "degree": 3}
    assert model.basis is not None and model.basis.points == (6, 10, 12, 12, 6)


def test_a_basis_is_refused_where_it_cannot_work():
    with pytest.raises(ConfigError, match="basis_points"):
        TrainConfig(parameterization="eps", basis_points=(6, 10, 12, 12, 6))
    with pytest.raises(ConfigError, match="basis_points"):
        TrainConfig(parameterization="v", scaling="per_node", basis_points=(6, 10, 12, 12, 6))

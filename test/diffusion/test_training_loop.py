"""The shared training loop (difftraj_ros.diffusion.training_loop): the schedule, and a third trainer built on it."""

import math

import pytest
import torch
from conftest import TINY_TRAIN_CONFIG

from difftraj_ros.diffusion.checkpoint import ModelFileError, load_model
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.training import TrainConfig
from difftraj_ros.diffusion.training_loop import TrainingLoop, learning_rate_at


def test_the_learning_rate_warms_up_linearly_then_decays_by_cosine_to_its_floor():
    config = TrainConfig(learning_rate=1e-3, warmup_steps=10, steps=110, final_lr_fraction=0.1)
    assert [learning_rate_at(config, s) for s in (0, 4, 9)] == pytest.approx([1e-4, 5e-4, 1e-3])
    assert learning_rate_at(config, 60) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5))
    assert learning_rate_at(config, 110) == pytest.approx(1e-4) == learning_rate_at(config, 500)
    rates = [learning_rate_at(config, s) for s in range(10, 111)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))


class Regression(TrainingLoop):
    """A third trainer: the network's ε output regressed onto fixed targets (ε = x at t = 0)."""

    STATE_FORMAT = "test.regression_state"
    LABEL = "regressing"

    def __init__(self, config, data, out):
        super().__init__(config, out)
        self.build_model(config.model_config(data.shape[1], data.shape[2]), config.diffusion_steps)
        self.scaler = RobustScaler.fit(data.numpy())
        self.data = data

    def batch_loss(self):
        index = torch.randint(0, len(self.data), (self.config.batch_size,), generator=self.generator)
        x = self.data[index]
        return ((self.model.eps(x, torch.zeros(len(x), dtype=torch.long)) - x) ** 2).mean()

    def validation_values(self):
        return {"val_loss": math.nan}

    def fingerprint_fields(self):
        return {"n": len(self.data)}

    def provenance_fields(self):
        return {"data": "gaussian"}


def test_a_subclass_gets_the_history_checkpoints_and_resume(tmp_path):
    config = TrainConfig(**{**TINY_TRAIN_CONFIG, "parameterization": "eps", "conditioned": False, "steps": 6,
                            "validation_every": 3, "checkpoint_every": 3})
    data = torch.randn(16, 20, 17, generator=torch.Generator().manual_seed(0))
    straight = Regression(config, data, tmp_path / "a.pt")
    provenance = straight.run(progress=False)
    assert provenance["history"]["step"] == [3, 6] and provenance["data"] == "gaussian"
    assert load_model(tmp_path / "a.pt")[3]["training"]["steps"] == 6

    interrupted = Regression(config, data, tmp_path / "b.pt")
    for _ in range(3):
        interrupted.train_step()
    interrupted.save_state()
    resumed = Regression(config, data, tmp_path / "b.pt")
    resumed.run(progress=False)
    assert all(torch.equal(v, resumed.ema.state_dict()[k]) for k, v in straight.ema.state_dict().items())
    with pytest.raises(ModelFileError, match="different config"):
        Regression(config, data[:8], tmp_path / "b.pt").run(progress=False)

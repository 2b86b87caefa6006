"""Training the trajectory diffusion model on a dataset of SCvx solutions.

Loss: the paper's ε-matching loss ``E ‖ε − ε_θ(√ᾱ_t x_0 + σ_t ε, t)‖²`` with ``t`` uniform over
the schedule, on robust-scaled trajectories (``scaler.py``). Adam with linear warm-up and cosine
decay, gradient-norm clipping, and an exponential moving average (EMA) of the weights, which is
what the model file ships.

Conditioning (``conditioned: true``): each trajectory comes with its problem's condition
``(D,)`` (``conditioning.py``), normalized by a ``ConditionScaler`` fit on the training split and
saved in the model file; per batch entry the whole condition is dropped with probability
``condition_dropout`` (so the same network is also the unconditional model, for classifier-free
guidance) and otherwise the landing site alone with ``site_dropout`` (the planner's free site).

Runs are reproducible: one seed fixes the weight init, the train/validation split, the batches,
the steps and the noise. Every ``checkpoint_every`` steps the full state (weights, EMA, Adam,
random generator, history) goes to ``OUT.state.pt`` and the EMA model to ``OUT``, both written
atomically; rerunning the same command resumes from the state file and ends with the same
weights as an uninterrupted run.
"""

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from difftraj_ros.core.validation import ConfigError, check_declared, load_yaml, parameter
from difftraj_ros.diffusion.checkpoint import ModelFileError, read_checkpoint, save_model
from difftraj_ros.diffusion.conditioning import FLAGS, ConditionScaler, condition_input, drop_masks
from difftraj_ros.diffusion.model import PARAMETERIZATIONS, build_model
from difftraj_ros.diffusion.networks import ARCHITECTURES
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule

SCALINGS = ("per_channel", "per_node")   # scaler.RobustScaler.fit
STATE_FORMAT = "difftraj_ros.train_state"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Mirrors ``config/train.yaml``; see the comments there."""

    architecture: str = parameter("unet1d", "network", choices=sorted(ARCHITECTURES))
    parameterization: str = parameter("energy", "what the network predicts", choices=PARAMETERIZATIONS)
    widths: tuple = parameter((32, 64, 64), "channels per U-Net level", 1, 4096)
    time_dim: int = parameter(64, "sinusoidal time-embedding width", 1, 4096)
    diffusion_steps: int = parameter(1000, "T of the cosine schedule", 2, 100000)
    batch_size: int = parameter(64, "trajectories per optimizer step", 1, 65536)
    steps: int = parameter(20000, "optimizer steps", 1, 10**9)
    learning_rate: float = parameter(1e-3, "Adam peak learning rate", 1e-9, 1.0)
    warmup_steps: int = parameter(200, "linear warm-up steps, then cosine decay", 0, 10**9)
    final_lr_fraction: float = parameter(0.05, "the decay ends at this fraction of the peak", 1e-6, 1.0)
    grad_clip: float = parameter(1.0, "gradient-norm clip", 1e-9, 1e9)
    ema_decay: float = parameter(0.998, "EMA of the weights (the EMA weights are shipped)", 0.0, 0.999999)
    validation_fraction: float = parameter(0.05, "share of the dataset held out for the validation loss", 0.0, 0.49)
    validation_every: int = parameter(250, "steps between validation losses", 1, 10**9)
    checkpoint_every: int = parameter(250, "steps between checkpoints", 1, 10**9)
    seed: int = parameter(0, "seed of the weights, the split, the batches and the noise", 0, 2**63 - 1)
    threads: int = parameter(1, "torch CPU threads (0: torch's default)", 0, 1024)
    conditioned: bool = parameter(True, "condition on the problem's parameters (FiLM)")
    condition_dropout: float = parameter(0.1, "share of batch entries trained unconditionally", 0.0, 1.0)
    site_dropout: float = parameter(0.2, "of the rest, share with the landing site hidden", 0.0, 1.0)
    scaling: str = parameter("per_channel", "trajectory scaling", choices=SCALINGS)

    def __post_init__(self):
        check_declared(self)
        if not self.widths:
            raise ConfigError("widths", "must list at least one channel count")

    @classmethod
    def from_yaml(cls, path):
        return load_yaml(cls, path)

    def model_config(self, horizon, channels, condition_dim=0):
        return {"architecture": self.architecture, "parameterization": self.parameterization, "horizon": horizon,
                "channels": channels, "widths": list(self.widths), "time_dim": self.time_dim,
                "condition_dim": condition_dim}

    def learning_rate_at(self, step):
        """Linear warm-up to ``learning_rate``, then cosine decay to ``final_lr_fraction`` of it."""
        if step < self.warmup_steps:
            return self.learning_rate * (step + 1) / self.warmup_steps
        progress = (step - self.warmup_steps) / max(self.steps - self.warmup_steps, 1)
        floor = self.final_lr_fraction
        return self.learning_rate * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0))))


class Trainer:
    """One training run: ``Trainer(config, trajectories, out, conditions=c).run()``.

    ``trajectories (N, K, C)`` physical; ``conditions (N, D)`` their problems' conditions. The
    model is conditioned when ``config.conditioned`` and conditions are given; ``conditions=None``
    trains an unconditioned model (``difftraj train`` refuses a conditioned config without them).
    """

    def __init__(self, config, trajectories, out, device="cpu", source=None, dataset_seed=None, conditions=None):
        self.config, self.out, self.device = config, Path(out), device
        self.dataset_seed = dataset_seed
        self.state_path = self.out.with_name(self.out.name + ".state.pt")
        self.source = str(source) if source is not None else None
        if config.threads:
            torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        _, horizon, channels = trajectories.shape
        conditioned = config.conditioned and conditions is not None
        if conditioned:
            conditions = np.asarray(conditions, dtype=float)
            if conditions.ndim != 2 or len(conditions) != len(trajectories) or not np.all(np.isfinite(conditions)):
                raise ConfigError("conditions", f"expected finite ({len(trajectories)}, D), got {conditions.shape}")
        condition_dim = conditions.shape[1] + FLAGS if conditioned else 0
        self.model_config = config.model_config(horizon, channels, condition_dim)
        self.model = build_model(**self.model_config, diffusion_steps=config.diffusion_steps).to(device)
        self.ema = build_model(**self.model_config, diffusion_steps=config.diffusion_steps).to(device)
        self.ema.load_state_dict(self.model.state_dict())
        self.ema.eval()
        self.schedule = NoiseSchedule(config.diffusion_steps)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate)
        self.generator = torch.Generator().manual_seed(config.seed)

        order = torch.randperm(len(trajectories), generator=self.generator).numpy()
        n_val = int(round(config.validation_fraction * len(trajectories)))
        val, train = trajectories[order[:n_val]], trajectories[order[n_val:]]
        self.condition_scaler = None
        self.train_cond = self.val_cond = None
        if conditioned:
            self.condition_scaler = ConditionScaler.fit(conditions[order[n_val:]])
            self.train_cond, self.val_cond = (
                torch.as_tensor(self.condition_scaler.transform(conditions[part]), dtype=torch.float32, device=device)
                for part in (order[n_val:], order[:n_val]))
        self.scaler = RobustScaler.fit(train, per_node=config.scaling == "per_node")
        self.train_data = torch.as_tensor(self.scaler.transform(train), dtype=torch.float32, device=device)
        self.val_data = torch.as_tensor(self.scaler.transform(val), dtype=torch.float32, device=device)
        # Fixed validation draws, so the validation loss is comparable across steps and runs.
        val_gen = torch.Generator().manual_seed(config.seed + 1)
        self.val_t = torch.randint(0, config.diffusion_steps, (len(val),), generator=val_gen).to(device)
        self.val_noise = torch.randn(self.val_data.shape, generator=val_gen).to(device)
        self.step = 0
        self.history = {"step": [], "train_loss": [], "val_loss": [], "lr": []}
        self.wall_s = 0.0

    # --- state -----------------------------------------------------------------------------------
    def _fingerprint(self):
        config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self.config).items()}
        return {"config": config, "n_train": int(len(self.train_data)), "scaler": self.scaler.to_dict(),
                "condition": self.condition_scaler.to_dict() if self.condition_scaler is not None else None}

    def save_state(self):
        state = {"format": STATE_FORMAT, "fingerprint": self._fingerprint(), "step": self.step,
                 "model": self.model.state_dict(), "ema": self.ema.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state(),
                 "history": self.history, "wall_s": self.wall_s}
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        torch.save(state, tmp)
        tmp.replace(self.state_path)
        save_model(self.out, self.model_config, self.ema, self.scaler, self.config.diffusion_steps, self.provenance(),
                   self.condition_scaler)

    def try_resume(self):
        """Load ``OUT.state.pt`` if present; returns the step resumed from (0 if none)."""
        if not self.state_path.exists():
            return 0
        state = read_checkpoint(self.state_path)
        if state.get("format") != STATE_FORMAT:
            raise ModelFileError(self.state_path, "not a difftraj_ros training state file")
        if state["fingerprint"] != self._fingerprint():
            raise ModelFileError(self.state_path, "was written by a run with a different config or dataset; "
                                                  "delete it (or choose another --out) to start over")
        self.model.load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.history, self.step, self.wall_s = state["history"], int(state["step"]), float(state["wall_s"])
        return self.step

    def provenance(self):
        last = {key: values[-1] for key, values in self.history.items() if values}
        return {"dataset": self.source, "dataset_seed": self.dataset_seed,
                "n_train": int(len(self.train_data)), "n_validation": int(len(self.val_data)),
                "steps": self.step, "config": self._fingerprint()["config"], "wall_s": round(self.wall_s, 1),
                "last": last, "history": self.history}

    # --- loop ------------------------------------------------------------------------------------
    def validation_loss(self):
        if len(self.val_data) == 0:
            return float("nan")
        losses = []
        for start in range(0, len(self.val_data), 256):
            sl = slice(start, start + 256)
            x_t = self.schedule.add_noise(self.val_data[sl], self.val_noise[sl], self.val_t[sl])
            cond = None
            if self.val_cond is not None:  # the validation loss is the fully conditioned model's
                flags = torch.ones(len(x_t), dtype=torch.bool, device=self.device)
                cond = condition_input(self.val_cond[sl], flags, flags)
            eps = self.ema.eps(x_t, self.val_t[sl], cond).detach()
            losses.append(((eps - self.val_noise[sl]) ** 2).mean(dim=(1, 2)))
        return float(torch.cat(losses).mean())

    def train_step(self):
        cfg = self.config
        index = torch.randint(0, len(self.train_data), (cfg.batch_size,), generator=self.generator)
        t = torch.randint(0, cfg.diffusion_steps, (cfg.batch_size,), generator=self.generator)
        noise = torch.randn((cfg.batch_size,) + tuple(self.train_data.shape[1:]), generator=self.generator)
        cond = None
        if self.train_cond is not None:
            use_condition, use_site = drop_masks(cfg.batch_size, cfg.condition_dropout, cfg.site_dropout,
                                                 self.generator)
            cond = condition_input(self.train_cond[index.to(self.device)], use_condition.to(self.device),
                                   use_site.to(self.device))
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.learning_rate_at(self.step)
        self.model.train()
        loss = self.model.loss(self.train_data[index.to(self.device)], t.to(self.device), noise.to(self.device),
                               self.schedule, cond)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            decay = min(cfg.ema_decay, (1 + self.step) / (10 + self.step))
            for ema_p, p in zip(self.ema.parameters(), self.model.parameters()):
                ema_p.lerp_(p, 1 - decay)
        self.step += 1
        return float(loss.detach())

    def run(self, resume=True, progress=True):
        """Train to ``config.steps``; returns the provenance dict written into the model file."""
        cfg = self.config
        if resume and self.try_resume():
            print(f"resuming from step {self.step} ({self.state_path})")
        bar = tqdm(total=cfg.steps, initial=self.step, desc="training", unit="step", disable=not progress,
                   dynamic_ncols=True)
        running, count = 0.0, 0
        started = time.perf_counter() - self.wall_s
        while self.step < cfg.steps:
            running += self.train_step()
            count += 1
            bar.update(1)
            if self.step % cfg.validation_every == 0 or self.step == cfg.steps:
                self.history["step"].append(self.step)
                self.history["train_loss"].append(running / count)
                self.history["val_loss"].append(self.validation_loss())
                self.history["lr"].append(cfg.learning_rate_at(self.step - 1))
                bar.set_postfix(loss=f"{running / count:.4f}", val=f"{self.history['val_loss'][-1]:.4f}")
                running, count = 0.0, 0
            if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                self.wall_s = time.perf_counter() - started
                self.save_state()
        bar.close()
        return self.provenance()


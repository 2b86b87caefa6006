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
Given ``site_given (N,)`` (a free-site dataset, ``data/free_site.py``) each entry's site is shown or
hidden as the data says instead: a free-site optimum is learned as what the state's site-hidden
condition lands on, not the uniform prior of the drawn sites. ``inpaint_fraction`` of the batch entries
show the planner's inpainted entries (node 0's state, the touchdown channels) clean, as the inpainting
sampler does (left out of the loss); ``t_max: sampling`` draws ``t`` only up to the schedule's
``sampling_start`` (the steps a sampler visits).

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

from difftraj_ros.core.validation import ConfigError, as_choice, as_int, as_scalar, load_yaml
from difftraj_ros.diffusion.checkpoint import ModelFileError, read_checkpoint, save_model
from difftraj_ros.diffusion.conditioning import FLAGS, ConditionScaler, condition_input, drop_masks, inpainted_mask
from difftraj_ros.diffusion.model import PARAMETERIZATIONS, build_model
from difftraj_ros.diffusion.networks import ARCHITECTURES
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule

SCALINGS = ("per_channel", "per_node")   # scaler.RobustScaler.fit
T_MAX = ("schedule", "sampling")   # training steps t drawn up to T − 1, or up to the schedule's sampling_start
STATE_FORMAT = "difftraj_ros.train_state"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Mirrors ``config/train.yaml``; see the comments there."""

    architecture: str = "unet1d"
    parameterization: str = "energy"
    widths: tuple = (32, 64, 64)
    time_dim: int = 64
    diffusion_steps: int = 1000
    batch_size: int = 64
    steps: int = 20000
    learning_rate: float = 1e-3
    warmup_steps: int = 200
    final_lr_fraction: float = 0.05
    grad_clip: float = 1.0
    ema_decay: float = 0.998
    validation_fraction: float = 0.05
    validation_every: int = 250
    checkpoint_every: int = 250
    seed: int = 0
    threads: int = 1
    conditioned: bool = True
    condition_dropout: float = 0.1
    site_dropout: float = 0.2
    scaling: str = "per_channel"
    inpaint_fraction: float = 0.0
    t_max: str = "schedule"

    def __post_init__(self):
        as_choice("architecture", self.architecture, sorted(ARCHITECTURES))
        as_choice("parameterization", self.parameterization, PARAMETERIZATIONS)
        as_choice("scaling", self.scaling, SCALINGS)
        object.__setattr__(self, "widths", tuple(as_int("widths", w, 1) for w in self.widths))
        for name in ("time_dim", "diffusion_steps", "batch_size", "steps", "validation_every", "checkpoint_every",
                     "threads"):
            as_int(name, getattr(self, name), 1)
        as_int("seed", self.seed, 0)
        if not self.widths:
            raise ConfigError("widths", "must list at least one channel count")
        as_scalar("learning_rate", self.learning_rate, 0.0, low_open=True)
        as_scalar("ema_decay", self.ema_decay, 0.0, 1.0, high_open=True)
        if not 0 <= self.validation_fraction < 0.5:
            raise ConfigError("validation_fraction", f"must be in [0, 0.5), got {self.validation_fraction!r}")
        if not 0 < self.final_lr_fraction <= 1:
            raise ConfigError("final_lr_fraction", f"must be in (0, 1], got {self.final_lr_fraction!r}")
        for name in ("condition_dropout", "site_dropout", "inpaint_fraction"):
            as_scalar(name, getattr(self, name), 0.0, 1.0)
        as_choice("t_max", self.t_max, T_MAX)
        if self.warmup_steps < 0 or self.threads < 0 or not self.grad_clip > 0:
            raise ConfigError("warmup_steps/threads/grad_clip", "warmup_steps, threads >= 0 and grad_clip > 0")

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

    def __init__(self, config, trajectories, out, device="cpu", source=None, dataset_seed=None, conditions=None,
                 site_given=None):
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
        self.site_given = None
        if conditioned and site_given is not None:
            site_given = np.asarray(site_given, dtype=bool)
            if site_given.shape != (len(trajectories),):
                raise ConfigError("site_given", f"expected ({len(trajectories)},) flags, got {site_given.shape}")
            self.site_given = torch.as_tensor(site_given[order[n_val:]], device=device)
        self.known = inpainted_mask(horizon, channels).to(device)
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
        t_high = self.schedule.sampling_start + 1 if cfg.t_max == "sampling" else cfg.diffusion_steps
        t = torch.randint(0, t_high, (cfg.batch_size,), generator=self.generator)
        noise = torch.randn((cfg.batch_size,) + tuple(self.train_data.shape[1:]), generator=self.generator)
        cond = known = None
        if self.train_cond is not None:
            use_condition, use_site = drop_masks(cfg.batch_size, cfg.condition_dropout, cfg.site_dropout,
                                                 self.generator)
            use_site = use_site.to(self.device)
            if self.site_given is not None:
                use_site = self.site_given[index.to(self.device)]
            cond = condition_input(self.train_cond[index.to(self.device)], use_condition.to(self.device), use_site)
        if cfg.inpaint_fraction > 0:
            inpaint = (torch.rand(cfg.batch_size, generator=self.generator) < cfg.inpaint_fraction).to(self.device)
            known = self.known[None] & inpaint[:, None, None]
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.learning_rate_at(self.step)
        self.model.train()
        loss = self.model.loss(self.train_data[index.to(self.device)], t.to(self.device), noise.to(self.device),
                               self.schedule, cond, known)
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


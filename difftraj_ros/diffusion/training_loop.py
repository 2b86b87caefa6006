"""The training loop shared by every trainer: optimizer, EMA, schedule, resume, checkpoints, provenance.

One step: the learning rate of the schedule below, the subclass's loss on one batch, Adam with
gradient-norm clipping, then an exponential moving average (EMA) of the weights, with the decay
warmed up as ``min(ema_decay, (1 + step) / (10 + step))``. The EMA network is what a model file
ships. The learning rate is a linear warm-up to ``learning_rate`` over ``warmup_steps``, then a
cosine decay to ``final_lr_fraction`` of it at ``steps``::

    lr(s) = lr₀ (s + 1) / warmup                          s < warmup
    lr(s) = lr₀ (f + (1 − f) ½ (1 + cos(π min(p, 1))))   p = (s − warmup) / (steps − warmup)

Every ``validation_every`` steps a history row (``step``, ``train_loss``: the mean since the last
row, the subclass's validation values, ``lr``) is appended; every ``checkpoint_every`` steps the
full state (weights, EMA, Adam, random generator, history, wall time) goes to ``OUT.state.pt``
and the EMA model to ``OUT``, both written atomically. Rerunning the same run resumes from the
state file and ends with the same weights as an uninterrupted one; a state file written by a
different config or data is refused.
"""

import dataclasses
import math
import time
from pathlib import Path

import torch
from tqdm import tqdm

from difftraj_ros.diffusion.checkpoint import ModelFileError, read_checkpoint, save_model
from difftraj_ros.diffusion.model import build_model


def learning_rate_at(config, step):
    """The schedule above for ``config`` (``learning_rate``, ``warmup_steps``, ``final_lr_fraction``, ``steps``)."""
    if step < config.warmup_steps:
        return config.learning_rate * (step + 1) / config.warmup_steps
    progress = min((step - config.warmup_steps) / max(config.steps - config.warmup_steps, 1), 1.0)
    floor = config.final_lr_fraction
    return config.learning_rate * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress)))


class TrainingLoop:
    """The loop of one resumable run, ``SubClass(...).run()``; a subclass brings its loss and its data.

    A subclass provides:

    - ``STATE_FORMAT``: the ``format`` string of its state files, and ``LABEL``: the progress
      bar's word (``"training"``); ``VALIDATION``: the names of its validation values, in the
      order they join the history rows (``("val_loss",)``).
    - in ``__init__``: ``super().__init__(config, out, device)`` first (threads, the global seed,
      the empty history), then ``self.build_model(model_config, diffusion_steps, init_state)``
      (network, EMA copy, Adam, the run's ``self.generator``), then its data, and the two
      scalers the model file ships: ``self.scaler`` (``RobustScaler``) and
      ``self.condition_scaler`` (``ConditionScaler`` or ``None``).
    - ``batch_loss()``: the scalar loss of ``self.model`` on one batch drawn with
      ``self.generator`` (all randomness of a step from it, so a resumed run repeats it).
    - ``validation_values()``: a dict of the ``VALIDATION`` names to floats, from ``self.ema``.
    - ``fingerprint_fields()``: what besides the config must match for a state file to resume
      (data sizes, scalers, a teacher), JSON-like.
    - ``provenance_fields()``: what the model file's ``training`` record says of the data.

    ``config`` carries ``steps``, ``batch_size``, ``learning_rate``, ``warmup_steps``,
    ``final_lr_fraction``, ``grad_clip``, ``ema_decay``, ``validation_every``,
    ``checkpoint_every``, ``seed`` and ``threads`` (``training.TrainConfig``).
    """

    STATE_FORMAT = None
    LABEL = "training"
    VALIDATION = ("val_loss",)

    def __init__(self, config, out, device="cpu"):
        self.config, self.out, self.device = config, Path(out), device
        self.state_path = self.out.with_name(self.out.name + ".state.pt")
        if config.threads:
            torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        self.step, self.wall_s = 0, 0.0
        self.history = {key: [] for key in ("step", "train_loss", *self.VALIDATION, "lr")}
        self.scaler = self.condition_scaler = None

    def build_model(self, model_config, diffusion_steps, init_state=None):
        """The trained network (from ``init_state`` if given), its EMA copy, Adam and the run's generator."""
        self.model_config, self.diffusion_steps = model_config, diffusion_steps
        self.model = build_model(**model_config, diffusion_steps=diffusion_steps).to(self.device)
        self.ema = build_model(**model_config, diffusion_steps=diffusion_steps).to(self.device)
        if init_state is not None:
            self.model.load_state_dict(init_state)
        self.ema.load_state_dict(self.model.state_dict())
        self.ema.eval()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.config.learning_rate)
        self.generator = torch.Generator().manual_seed(self.config.seed)

    # --- what a subclass provides ------------------------------------------------------------------
    def batch_loss(self):
        raise NotImplementedError

    def validation_values(self):
        raise NotImplementedError

    def fingerprint_fields(self):
        raise NotImplementedError

    def provenance_fields(self):
        raise NotImplementedError

    # --- state -------------------------------------------------------------------------------------
    def config_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self.config).items()}

    def fingerprint(self):
        return {"config": self.config_dict(), **self.fingerprint_fields()}

    def provenance(self):
        """The model file's ``training`` record: the data, the steps, the config, the last row and the history."""
        last = {key: values[-1] for key, values in self.history.items() if values}
        return {**self.provenance_fields(), "steps": self.step, "config": self.config_dict(),
                "wall_s": round(self.wall_s, 1), "last": last, "history": self.history}

    def save_state(self):
        """``OUT.state.pt`` (everything a resume needs), then the EMA model file ``OUT``; both atomic."""
        state = {"format": self.STATE_FORMAT, "fingerprint": self.fingerprint(), "step": self.step,
                 "model": self.model.state_dict(), "ema": self.ema.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state(),
                 "history": self.history, "wall_s": self.wall_s}
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        torch.save(state, tmp)
        tmp.replace(self.state_path)
        save_model(self.out, self.model_config, self.ema, self.scaler, self.diffusion_steps, self.provenance(),
                   self.condition_scaler)

    def try_resume(self):
        """Load ``OUT.state.pt`` if present; returns the step resumed from (0 if none)."""
        if not self.state_path.exists():
            return 0
        state = read_checkpoint(self.state_path)
        if state.get("format") != self.STATE_FORMAT:
            raise ModelFileError(self.state_path, f"not a difftraj_ros {self.LABEL} state file")
        if state["fingerprint"] != self.fingerprint():
            raise ModelFileError(self.state_path, "was written by a run with a different config or data; "
                                                  "delete it (or choose another --out) to start over")
        self.model.load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.history, self.step, self.wall_s = state["history"], int(state["step"]), float(state["wall_s"])
        return self.step

    # --- loop --------------------------------------------------------------------------------------
    def train_step(self):
        """One optimizer step on ``batch_loss()`` and the EMA update; returns the loss."""
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate_at(self.config, self.step)
        self.model.train()
        loss = self.batch_loss()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            decay = min(self.config.ema_decay, (1 + self.step) / (10 + self.step))
            for ema_p, p in zip(self.ema.parameters(), self.model.parameters()):
                ema_p.lerp_(p, 1 - decay)
        self.step += 1
        return float(loss.detach())

    def record(self, train_loss):
        """Append one history row; returns its validation values."""
        values = self.validation_values()
        row = {"step": self.step, "train_loss": train_loss, **values,
               "lr": learning_rate_at(self.config, self.step - 1)}
        for key in self.history:
            self.history[key].append(row[key])
        return values

    def run(self, resume=True, progress=True):
        """Train to ``config.steps``; returns the provenance dict written into the model file."""
        cfg = self.config
        if resume and self.try_resume():
            print(f"resuming from step {self.step} ({self.state_path})")
        bar = tqdm(total=cfg.steps, initial=self.step, desc=self.LABEL, unit="step", disable=not progress,
                   dynamic_ncols=True)
        running, count = 0.0, 0
        started = time.perf_counter() - self.wall_s
        while self.step < cfg.steps:
            running += self.train_step()
            count += 1
            bar.update(1)
            if self.step % cfg.validation_every == 0 or self.step == cfg.steps:
                values = self.record(running / count)
                bar.set_postfix(loss=f"{running / count:.4f}", **{k: f"{v:.4f}" for k, v in values.items()})
                running, count = 0.0, 0
            if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                self.wall_s = time.perf_counter() - started
                self.save_state()
        bar.close()
        return self.provenance()

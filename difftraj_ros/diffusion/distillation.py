"""Distilling an ε-network from the energy model: forward passes only at sampling time.

The energy teacher's ε-prediction is a gradient, ``ε_T(x, t | c) = ∇ₓ Ê_T(x, t | c)`` (one forward
and one backward pass, ``model.py``). The student is a forward-only network of the teacher's
architecture (``parameterization`` ``"v"`` by default, or ``"eps"``), trained to match it pointwise
on noised teacher samples, in the units of the v-prediction::

    x_t = √ᾱ_t x_0 + σ_t z,    x_0 ~ teacher samples,  t ~ U{0..sampling_start},  z ~ N(0, I)
    L   = mean ‖ε_S(x_t, t | c̃) − ε_T(x_t, t | c̃)‖² / ᾱ_t      (= ‖v_S − v_T‖²; "eps": no 1/ᾱ_t)

The ``1/ᾱ_t`` weight is the error of the denoised estimate ``x̂_0`` (``σ_t/√ᾱ_t`` per unit of ε)
plus the ε error, so the noisiest steps, which a few-step sampler takes first, are matched as
closely as the rest; steps above ``sampling_start`` (never sampled, ``schedule.py``) are not
drawn. Measured at 2,250 steps with the plain ε loss and an ε student: ε relative error 1.5 %
at ``sampling_start`` but ``x̂_0`` off by 11 IQR there (0.06 at t = 91).

with the teacher's conditioning interface (its ``ConditionScaler``, ``condition_input`` and the
training dropout of the whole condition / the site alone, ``conditioning.drop_masks``), its robust
scaler and its schedule, so a student file is a drop-in model file. With probability
``inpaint_fraction`` a batch entry has the planner's inpainted entries (node 0's state, the last
node's touchdown channels, ``layout.TOUCHDOWN``) set to their clean values, as the inpainting
sampler presents them at every noise level. No dataset is needed: ``x_0`` and their conditions
come from the caller (``difftraj distill`` samples the teacher on Table 2 conditions).

Runs are resumable as ``training.Trainer``: the full state goes to ``OUT.state.pt`` every
``checkpoint_every`` steps, the EMA student to ``OUT``; rerunning the same command resumes.
"""

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, check_declared, parameter
from difftraj_ros.diffusion.checkpoint import ModelFileError, read_checkpoint, save_model
from difftraj_ros.diffusion.conditioning import condition_input, drop_masks
from difftraj_ros.diffusion.model import build_model

STATE_FORMAT = "difftraj_ros.distill_state"


@dataclasses.dataclass(frozen=True)
class DistillConfig:
    """Distillation settings; the defaults fit ~30 min of one shared CPU core."""

    steps: int = parameter(10000, "optimizer steps", 1, 10**9)
    batch_size: int = parameter(64, "trajectories per optimizer step", 1, 65536)
    learning_rate: float = parameter(1e-3, "Adam peak learning rate", 1e-9, 1.0)
    warmup_steps: int = parameter(200, "linear warm-up steps, then cosine decay", 0, 10**9)
    final_lr_fraction: float = parameter(0.05, "the decay ends at this fraction of the peak", 1e-6, 1.0)
    grad_clip: float = parameter(1.0, "gradient-norm clip", 1e-9, 1e9)
    ema_decay: float = parameter(0.998, "EMA of the weights", 0.0, 0.999999)
    # as the teacher's training (config/train.yaml)
    condition_dropout: float = parameter(0.1, "share of batch entries trained unconditionally", 0.0, 1.0)
    site_dropout: float = parameter(0.2, "of the rest, share with the landing site hidden", 0.0, 1.0)
    inpaint_fraction: float = parameter(0.5, "share of batch entries with inpainted nodes", 0.0, 1.0)
    validation_every: int = parameter(250, "steps between validation losses", 1, 10**9)
    checkpoint_every: int = parameter(250, "steps between checkpoints", 1, 10**9)
    parameterization: str = parameter("v", "what the student predicts", choices=("eps", "v"))
    seed: int = parameter(0, "seed of the weights, the batches and the noise", 0, 2**63 - 1)
    threads: int = parameter(1, "torch CPU threads (0: torch's default)", 0, 1024)

    def __post_init__(self):
        check_declared(self)

    def learning_rate_at(self, step):
        """Linear warm-up to ``learning_rate``, then cosine decay to ``final_lr_fraction`` of it."""
        if step < self.warmup_steps:
            return self.learning_rate * (step + 1) / self.warmup_steps
        progress = min((step - self.warmup_steps) / max(self.steps - self.warmup_steps, 1), 1.0)
        floor = self.final_lr_fraction
        return self.learning_rate * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress)))


def inpainted_mask(horizon, channels):
    """``(K, C)`` bool: the planner's inpainted entries (node 0's state, the last node's touchdown)."""
    mask = torch.zeros(horizon, channels, dtype=torch.bool)
    mask[0, L.STATE] = True
    mask[-1, L.TOUCHDOWN] = True
    return mask


class Distiller:
    """``Distiller(teacher, samples, conditions, out, config).run()``.

    ``teacher``: a conditioned energy ``TrajectoryPipeline``; ``samples (N, K, C)`` physical
    teacher samples and ``conditions (N, D)`` their physical conditions; ``validation`` an optional
    ``(samples, conditions)`` pair held out for the validation loss (fixed t and noise); ``init``
    an optional model file of the same network whose weights the student starts from.
    """

    def __init__(self, teacher, samples, conditions, out, config=None, validation=None, init=None):
        self.config = config = config or DistillConfig()
        if not (teacher.model.has_energy and teacher.conditioned):
            raise ConfigError("teacher", "distillation needs a conditioned energy model")
        if config.threads:
            torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        self.teacher, self.out, self.device = teacher, Path(out), teacher.device
        self.state_path = self.out.with_name(self.out.name + ".state.pt")
        info = teacher.info
        self.model_config = dict(info["model"], parameterization=config.parameterization)
        steps = teacher.schedule.train_steps
        self.student = build_model(**self.model_config, diffusion_steps=steps).to(self.device)
        self.ema = build_model(**self.model_config, diffusion_steps=steps).to(self.device)
        self.init = str(init) if init is not None else None
        if init is not None:
            self.student.load_state_dict(read_checkpoint(init)["state_dict"])
        self.ema.load_state_dict(self.student.state_dict())
        self.ema.eval()
        self.optimizer = torch.optim.Adam(self.student.parameters(), lr=config.learning_rate)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.x0, self.cond = self._tensors(samples, conditions)
        self.mask = inpainted_mask(teacher.horizon, teacher.channels).to(self.device)
        self.val = self._validation_set(validation) if validation is not None else None
        self.step, self.wall_s = 0, 0.0
        self.history = {"step": [], "train_loss": [], "val_loss": [], "val_relative": [], "lr": []}

    def _tensors(self, samples, conditions):
        samples, conditions = np.asarray(samples, dtype=float), np.asarray(conditions, dtype=float)
        if samples.ndim != 3 or len(conditions) != len(samples) or not np.all(np.isfinite(samples)):
            raise ConfigError("samples", f"need finite (N, K, C) samples with one condition each, got "
                                         f"{samples.shape} and {conditions.shape}")
        scaled = torch.as_tensor(self.teacher.condition_scaler.transform(conditions), dtype=torch.float32,
                                 device=self.device)
        return self.teacher.to_scaled(samples), scaled

    def _validation_set(self, validation):
        """Held-out ``(x_t, t, cond, ε_T)`` with the fully conditioned model, fixed draws."""
        x0, cond = self._tensors(*validation)
        gen = torch.Generator().manual_seed(self.config.seed + 1)
        t = torch.randint(0, self.teacher.schedule.sampling_start + 1, (len(x0),), generator=gen).to(self.device)
        x_t = self.teacher.schedule.add_noise(x0, torch.randn(x0.shape, generator=gen).to(self.device), t)
        flags = torch.ones(len(x0), dtype=torch.bool, device=self.device)
        cond = condition_input(cond, flags, flags)
        target = torch.cat([self.teacher.model.eps(x_t[i:i + 256], t[i:i + 256], cond[i:i + 256])
                            for i in range(0, len(x0), 256)])
        return x_t, t, cond, target

    # --- state -----------------------------------------------------------------------------------
    def _fingerprint(self):
        return {"config": dataclasses.asdict(self.config), "n_samples": int(len(self.x0)), "init": self.init,
                "teacher": self.teacher.info.get("training", {}).get("config")}

    def provenance(self):
        last = {key: values[-1] for key, values in self.history.items() if values}
        return {"distilled_from": self.teacher.info.get("source", "energy teacher"),
                "teacher_training": {k: v for k, v in self.teacher.info.get("training", {}).items()
                                     if k != "history"},
                "n_samples": int(len(self.x0)), "init": self.init, "steps": self.step,
                "config": dataclasses.asdict(self.config),
                "wall_s": round(self.wall_s, 1), "last": last, "history": self.history}

    def save_state(self):
        state = {"format": STATE_FORMAT, "fingerprint": self._fingerprint(), "step": self.step,
                 "model": self.student.state_dict(), "ema": self.ema.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state(),
                 "history": self.history, "wall_s": self.wall_s}
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(state, tmp)
        tmp.replace(self.state_path)
        save_model(self.out, self.model_config, self.ema, self.teacher.scaler, self.teacher.schedule.train_steps,
                   self.provenance(), self.teacher.condition_scaler)

    def try_resume(self):
        """Load ``OUT.state.pt`` if present; returns the step resumed from (0 if none)."""
        if not self.state_path.exists():
            return 0
        state = read_checkpoint(self.state_path)
        if state.get("format") != STATE_FORMAT or state["fingerprint"] != self._fingerprint():
            raise ModelFileError(self.state_path, "is not the state of this distillation run; delete it to start over")
        self.student.load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.history, self.step, self.wall_s = state["history"], int(state["step"]), float(state["wall_s"])
        return self.step

    # --- loop ------------------------------------------------------------------------------------
    def batch(self):
        """One training batch ``(x_t, t, cond, ε_T)`` (module docstring)."""
        cfg, gen = self.config, self.generator
        index = torch.randint(0, len(self.x0), (cfg.batch_size,), generator=gen).to(self.device)
        t = torch.randint(0, self.teacher.schedule.sampling_start + 1, (cfg.batch_size,), generator=gen).to(self.device)
        noise = torch.randn((cfg.batch_size,) + tuple(self.x0.shape[1:]), generator=gen).to(self.device)
        x0 = self.x0[index]
        x_t = self.teacher.schedule.add_noise(x0, noise, t)
        inpaint = (torch.rand(cfg.batch_size, generator=gen) < cfg.inpaint_fraction).to(self.device)
        x_t = torch.where(inpaint[:, None, None] & self.mask, x0, x_t)
        use_condition, use_site = drop_masks(cfg.batch_size, cfg.condition_dropout, cfg.site_dropout, gen)
        cond = condition_input(self.cond[index], use_condition.to(self.device), use_site.to(self.device))
        return x_t, t, cond, self.teacher.model.eps(x_t, t, cond).detach()

    def loss(self, model, x_t, t, cond, target):
        """``mean ‖ε_S − ε_T‖² / ᾱ_t`` for a v student, without the weight for an ε one (module docstring)."""
        error = ((model.eps(x_t, t, cond) - target) ** 2).mean(dim=(1, 2))
        if self.config.parameterization == "eps":
            return error.mean()
        return (error / self.teacher.schedule.alpha_bar_at(t).to(x_t.dtype).to(self.device)).mean()

    def train_step(self):
        x_t, t, cond, target = self.batch()
        for group in self.optimizer.param_groups:
            group["lr"] = self.config.learning_rate_at(self.step)
        self.student.train()
        loss = self.loss(self.student, x_t, t, cond, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.student.parameters(), self.config.grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            decay = min(self.config.ema_decay, (1 + self.step) / (10 + self.step))
            for ema_p, p in zip(self.ema.parameters(), self.student.parameters()):
                ema_p.lerp_(p, 1 - decay)
        self.step += 1
        return float(loss.detach())

    def validation_loss(self):
        """``(loss, mean ‖ε_S − ε_T‖² / mean ‖ε_T‖²)`` of the EMA student on the held-out set."""
        if self.val is None:
            return math.nan, math.nan
        x_t, t, cond, target = self.val
        with torch.inference_mode():
            eps = self.ema.eps(x_t, t, cond)
            loss = float(self.loss(self.ema, x_t, t, cond, target))
        return loss, float(((eps - target) ** 2).mean() / (target ** 2).mean())

    def run(self, resume=True, progress=True):
        """Distill to ``config.steps``; returns the provenance written into the model file."""
        cfg = self.config
        if resume and self.try_resume():
            print(f"resuming from step {self.step} ({self.state_path})")
        bar = tqdm(total=cfg.steps, initial=self.step, desc="distilling", unit="step", disable=not progress,
                   dynamic_ncols=True)
        running, count = 0.0, 0
        started = time.perf_counter() - self.wall_s
        while self.step < cfg.steps:
            running += self.train_step()
            count += 1
            bar.update(1)
            if self.step % cfg.validation_every == 0 or self.step == cfg.steps:
                val, relative = self.validation_loss()
                for key, value in (("step", self.step), ("train_loss", running / count), ("val_loss", val),
                                   ("val_relative", relative), ("lr", cfg.learning_rate_at(self.step - 1))):
                    self.history[key].append(value)
                bar.set_postfix(loss=f"{running / count:.4f}", val=f"{val:.4f}", rel=f"{relative:.3f}")
                running, count = 0.0, 0
            if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                self.wall_s = time.perf_counter() - started
                self.save_state()
        bar.close()
        return self.provenance()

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

Runs are resumable as ``training.Trainer`` (the loop is ``training_loop.TrainingLoop``): the full
state goes to ``OUT.state.pt`` every ``checkpoint_every`` steps, the EMA student to ``OUT``;
rerunning the same command resumes.
"""

import dataclasses
import math

import numpy as np
import torch

from difftraj_ros.core.validation import ConfigError, check_declared, parameter
from difftraj_ros.diffusion.checkpoint import read_checkpoint
from difftraj_ros.diffusion.conditioning import condition_input, drop_masks, inpainted_mask
from difftraj_ros.diffusion.training_loop import TrainingLoop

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



class Distiller(TrainingLoop):
    """``Distiller(teacher, samples, conditions, out, config).run()``.

    ``teacher``: a conditioned energy ``TrajectoryPipeline``; ``samples (N, K, C)`` physical
    teacher samples and ``conditions (N, D)`` their physical conditions; ``validation`` an optional
    ``(samples, conditions)`` pair held out for the validation loss (fixed t and noise); ``init``
    an optional model file of the same network whose weights the student starts from. The loop,
    resume and checkpoints are ``training_loop.TrainingLoop``'s; ``self.model`` is the student.
    """

    STATE_FORMAT = STATE_FORMAT
    LABEL = "distilling"
    VALIDATION = ("val_loss", "val_relative")

    def __init__(self, teacher, samples, conditions, out, config=None, validation=None, init=None):
        config = config or DistillConfig()
        if not (teacher.model.has_energy and teacher.conditioned):
            raise ConfigError("teacher", "distillation needs a conditioned energy model")
        super().__init__(config, out, teacher.device)
        self.teacher = teacher
        self.init = str(init) if init is not None else None
        init_state = read_checkpoint(init)["state_dict"] if init is not None else None
        self.build_model(dict(teacher.info["model"], parameterization=config.parameterization),
                         teacher.schedule.train_steps, init_state)
        self.scaler, self.condition_scaler = teacher.scaler, teacher.condition_scaler
        self.x0, self.cond = self._tensors(samples, conditions)
        self.mask = inpainted_mask(teacher.horizon, teacher.channels).to(self.device)
        self.val = self._validation_set(validation) if validation is not None else None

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

    def fingerprint_fields(self):
        return {"n_samples": int(len(self.x0)), "init": self.init,
                "teacher": self.teacher.info.get("training", {}).get("config")}

    def provenance_fields(self):
        return {"distilled_from": self.teacher.info.get("source", "energy teacher"),
                "teacher_training": {k: v for k, v in self.teacher.info.get("training", {}).items()
                                     if k != "history"},
                "n_samples": int(len(self.x0)), "init": self.init}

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

    def batch_loss(self):
        return self.loss(self.model, *self.batch())

    def validation_values(self):
        """The EMA student's loss and ``mean ‖ε_S − ε_T‖² / mean ‖ε_T‖²`` on the held-out set (NaN without one)."""
        if self.val is None:
            return {"val_loss": math.nan, "val_relative": math.nan}
        x_t, t, cond, target = self.val
        with torch.inference_mode():
            eps = self.ema.eps(x_t, t, cond)
            loss = float(self.loss(self.ema, x_t, t, cond, target))
        return {"val_loss": loss, "val_relative": float(((eps - target) ** 2).mean() / (target ** 2).mean())}

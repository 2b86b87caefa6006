"""Training the trajectory diffusion model on a dataset of SCvx solutions.

Loss: the paper's ε-matching loss ``E ‖ε − ε_θ(√ᾱ_t x_0 + σ_t ε, t)‖²`` with ``t`` uniform over
the schedule, on robust-scaled trajectories (``scaler.py``). Adam with linear warm-up and cosine
decay, gradient-norm clipping, and an exponential moving average (EMA) of the weights, which is
what the model file ships; the loop is ``training_loop.TrainingLoop``'s.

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

import numpy as np
import torch

from difftraj_ros.core.validation import ConfigError, check_declared, load_yaml, parameter
from difftraj_ros.diffusion.conditioning import FLAGS, ConditionScaler, condition_input, drop_masks, inpainted_mask
from difftraj_ros.diffusion.model import PARAMETERIZATIONS
from difftraj_ros.diffusion.networks import ARCHITECTURES
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule
from difftraj_ros.diffusion.training_loop import TrainingLoop

SCALINGS = ("per_channel", "per_node")   # scaler.RobustScaler.fit
T_MAX = ("schedule", "sampling")   # training steps t drawn up to T − 1, or up to the schedule's sampling_start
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
    inpaint_fraction: float = parameter(0.0, "share of batch entries shown node 0 and the touchdown clean (left out "
                                             "of the loss), as the inpainting sampler shows them", 0.0, 1.0)
    basis_points: tuple = parameter((), "spline control points of r, v, q, w and m (empty: no smooth basis; needs "
                                        "the v parameterization)", 2, 1024)
    basis_degree: int = parameter(3, "degree of the spline basis", 1, 16)
    t_max: str = parameter("schedule", "training steps drawn up to T - 1 (schedule) or the sampling start",
                           choices=T_MAX)

    def __post_init__(self):
        check_declared(self)
        if not self.widths:
            raise ConfigError("widths", "must list at least one channel count")
        if self.basis_points and self.parameterization != "v":
            raise ConfigError("basis_points", f"a smooth basis needs parameterization v, not {self.parameterization}")
        if self.basis_points and self.scaling != "per_channel":   # per-node scaling would bend the splines
            raise ConfigError("basis_points", "a smooth basis needs scaling per_channel")

    @classmethod
    def from_yaml(cls, path):
        return load_yaml(cls, path)

    def model_config(self, horizon, channels, condition_dim=0):
        basis = {"points": list(self.basis_points), "degree": self.basis_degree} if self.basis_points else None
        return {"architecture": self.architecture, "parameterization": self.parameterization, "horizon": horizon,
                "channels": channels, "widths": list(self.widths), "time_dim": self.time_dim,
                "condition_dim": condition_dim,
                "basis": basis}



class Trainer(TrainingLoop):
    """One training run: ``Trainer(config, trajectories, out, conditions=c).run()``.

    ``trajectories (N, K, C)`` physical; ``conditions (N, D)`` their problems' conditions. The
    model is conditioned when ``config.conditioned`` and conditions are given; ``conditions=None``
    trains an unconditioned model (``difftraj train`` refuses a conditioned config without them).
    The loop, resume and checkpoints are ``training_loop.TrainingLoop``'s.
    """

    STATE_FORMAT = STATE_FORMAT
    LABEL = "training"
    VALIDATION = ("val_loss",)

    def __init__(self, config, trajectories, out, device="cpu", source=None, dataset_seed=None, conditions=None,
                 site_given=None):
        super().__init__(config, out, device)
        self.dataset_seed = dataset_seed
        self.source = str(source) if source is not None else None
        _, horizon, channels = trajectories.shape
        conditioned = config.conditioned and conditions is not None
        if conditioned:
            conditions = np.asarray(conditions, dtype=float)
            if conditions.ndim != 2 or len(conditions) != len(trajectories) or not np.all(np.isfinite(conditions)):
                raise ConfigError("conditions", f"expected finite ({len(trajectories)}, D), got {conditions.shape}")
        condition_dim = conditions.shape[1] + FLAGS if conditioned else 0
        self.build_model(config.model_config(horizon, channels, condition_dim), config.diffusion_steps)
        self.schedule = NoiseSchedule(config.diffusion_steps)
        if site_given is not None:
            site_given = np.asarray(site_given, dtype=bool)
            if site_given.shape != (len(trajectories),):
                raise ConfigError("site_given", f"expected ({len(trajectories)},) flags, got {site_given.shape}")
        self.known = inpainted_mask(horizon, channels).to(device)
        self._split(trajectories, conditions if conditioned else None, site_given if conditioned else None)

    def _split(self, trajectories, conditions, site_given):
        """The seeded train/validation split, scaled; the fixed validation draws of ``t`` and the noise."""
        config, device = self.config, self.device
        order = torch.randperm(len(trajectories), generator=self.generator).numpy()
        n_val = int(round(config.validation_fraction * len(trajectories)))
        val, train = trajectories[order[:n_val]], trajectories[order[n_val:]]
        self.train_cond = self.val_cond = None
        self.site_given = None if site_given is None else torch.as_tensor(site_given[order[n_val:]], device=device)
        if conditions is not None:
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

    def fingerprint_fields(self):
        return {"n_train": int(len(self.train_data)), "scaler": self.scaler.to_dict(),
                "condition": self.condition_scaler.to_dict() if self.condition_scaler is not None else None}

    def provenance_fields(self):
        return {"dataset": self.source, "dataset_seed": self.dataset_seed,
                "n_train": int(len(self.train_data)), "n_validation": int(len(self.val_data))}

    def validation_values(self):
        """The EMA model's ε loss on the held-out split, fully conditioned (NaN without one)."""
        if len(self.val_data) == 0:
            return {"val_loss": float("nan")}
        losses = []
        for start in range(0, len(self.val_data), 256):
            sl = slice(start, start + 256)
            x_t = self.schedule.add_noise(self.val_data[sl], self.val_noise[sl], self.val_t[sl])
            cond = None
            if self.val_cond is not None:
                flags = torch.ones(len(x_t), dtype=torch.bool, device=self.device)
                cond = condition_input(self.val_cond[sl], flags, flags)
            eps = self.ema.eps(x_t, self.val_t[sl], cond).detach()
            losses.append(((eps - self.val_noise[sl]) ** 2).mean(dim=(1, 2)))
        return {"val_loss": float(torch.cat(losses).mean())}

    def batch_loss(self):
        """The ε-matching loss (module docstring) on one batch, with the condition dropout."""
        cfg, device = self.config, self.device
        index = torch.randint(0, len(self.train_data), (cfg.batch_size,), generator=self.generator).to(device)
        t_high = self.schedule.sampling_start + 1 if cfg.t_max == "sampling" else cfg.diffusion_steps
        t = torch.randint(0, t_high, (cfg.batch_size,), generator=self.generator)
        noise = torch.randn((cfg.batch_size,) + tuple(self.train_data.shape[1:]), generator=self.generator)
        cond = known = None
        if self.train_cond is not None:
            use_condition, use_site = drop_masks(cfg.batch_size, cfg.condition_dropout, cfg.site_dropout,
                                                 self.generator)
            use_site = use_site.to(device) if self.site_given is None else self.site_given[index]
            cond = condition_input(self.train_cond[index], use_condition.to(device), use_site)
        if cfg.inpaint_fraction > 0:
            inpaint = (torch.rand(cfg.batch_size, generator=self.generator) < cfg.inpaint_fraction).to(device)
            known = self.known[None] & inpaint[:, None, None]
        return self.model.loss(self.train_data[index], t.to(device), noise.to(device), self.schedule, cond, known)

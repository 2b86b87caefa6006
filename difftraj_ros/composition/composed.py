"""Composed sampling set up from ``config/composition.yaml``: glideslope and risk-map negation,
inpainting and an optional MCMC corrector around a model file (energy or ε).

    composed = ComposedSampler(pipeline, CompositionConfig.from_yaml(path),
                               glideslope_deg=30, risk_map=map, inpainting=constraints)
    trajectories = composed.sample(n, seed=0, condition=c)   # c: a problem condition, or None

``sample`` runs the one reverse loop (``loop.reverse_process``) with the composed score
``ε = (1 + Σα) ε_model − Σ α_j σ_t ∇E_j`` (``terms.py``; closed-form gradients of the analytic
terms, ``energies.py``). With an ε-model and no corrector the loop is forward passes only, under
``torch.inference_mode``; MCMC correctors need energies, so an energy model. A conditioned model
is ``ε_θ(x, t | c)`` in every composition (``ModelEnergy``), guided with the sampler's ``guidance``
weight w: ``ε = (1 + w) ε(x | c) − w ε(x)`` (classifier-free guidance; default 0, measured best in
the README; not a ``CompositionConfig`` field, whose sections are the planner's ROS parameters).
With ``mixture`` (conditions ``(M, D)``, ``difftraj sample --problem A --problem B``) the model term
is the paper's mixture of the conditionals, ``p(x) = (1/M) Σ_m p(x | c_m)`` (``terms.Mixture``:
``ε = Σ_m π_m ε(x | c_m)`` with ``π`` the per-sample posterior weights, which need energies).
"""

import dataclasses

import numpy as np
import torch

from difftraj_ros.composition import energies
from difftraj_ros.composition.loop import reverse_process
from difftraj_ros.composition.mcmc import CORRECTORS, build_corrector
from difftraj_ros.composition.terms import TIME_SCALINGS, Mixture, ModelEnergy, Negation, TrajectoryEnergy
from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import (
    ConfigError,
    as_choice,
    as_scalar,
    check_declared,
    from_mapping,
    parameter,
    read_mapping,
)
from difftraj_ros.diffusion.samplers import build_scheduler, default_steps


@dataclasses.dataclass(frozen=True)
class GlideslopeTerm:
    """The negated glideslope energy ``E = −λ Σ_k softplus(tan γ ‖r_xy‖ − r_z)²``."""

    alpha: float = parameter(0.3, "negation weight (the paper's 1.3 / 0.3: 0.3)", 0.0, 10.0)
    penalty: float = parameter(0.03, "lambda of the glideslope energy", 0.0, 100.0)
    time_scaling: str = parameter("constant", "the term's weight over the reverse steps", choices=TIME_SCALINGS)

    def __post_init__(self):
        check_declared(self, "glideslope.")


@dataclasses.dataclass(frozen=True)
class RiskTerm:
    """The negated landing-risk energy ``E = λ Σ_k w_k max(0, τ − R(x_k, y_k)) s(t)``. ``nodes`` index the
    model's horizon; negative ones count from the end (−1: the landing node)."""

    alpha: float = parameter(0.3, "negation weight", 0.0, 10.0)
    penalty: float = parameter(2.0, "lambda of the risk energy", 0.0, 1000.0)
    threshold: float = parameter(1.0, "tau: risk (0..1) below which a node's energy is counted", 0.0, 1.0)
    # Checked against the model's horizon K (-K..K-1) when the model is known (check_horizon).
    nodes: tuple = parameter((-5, -4, -3, -2, -1), "horizon nodes the risk is read at (negative: from the end)",
                             -1024, 1023)
    weights: tuple = parameter((1.0, 2.0, 2.0, 2.0, 1.0), "w_k, one per node", 0.0, 100.0)
    time_scaling: str = parameter("constant", "the term's weight over the reverse steps", choices=TIME_SCALINGS)

    def __post_init__(self):
        check_declared(self, "risk.")
        if not self.nodes or len(self.nodes) != len(self.weights):
            raise ConfigError("risk.weights", f"need one weight per node: {len(self.nodes)} nodes, "
                                              f"{len(self.weights)} weights")

    def check_horizon(self, horizon):
        """Refuse ``nodes`` outside ``−K..K−1`` for a model of ``horizon`` K nodes."""
        for k in self.nodes:
            if not -horizon <= k < horizon:
                raise ConfigError("risk.nodes", f"node {k} outside the model's {horizon} nodes "
                                                f"({-horizon}..{horizon - 1})")


@dataclasses.dataclass(frozen=True)
class McmcTerm:
    """An MCMC corrector between reverse steps (energy models only)."""

    kind: str = parameter("none", "corrector", choices=CORRECTORS)
    # Each step is one more network evaluation (with its gradient) per reverse step and candidate.
    steps: int = parameter(2, "MCMC steps per noise level", 1, 50)
    step_scale: float = parameter(0.1, "corrector step size, relative", 1e-6, 10.0)
    t_min_fraction: float = parameter(0.1, "only at steps t >= t_min_fraction * T (the noisier part)", 0.0, 1.0)

    def __post_init__(self):
        check_declared(self, "mcmc.")


@dataclasses.dataclass(frozen=True)
class CompositionConfig:
    """Mirrors ``config/composition.yaml``; see the comments there."""

    glideslope: GlideslopeTerm = GlideslopeTerm()
    risk: RiskTerm = RiskTerm()
    mcmc: McmcTerm = McmcTerm()

    @classmethod
    def from_mapping(cls, data):
        sections = {"glideslope": GlideslopeTerm, "risk": RiskTerm, "mcmc": McmcTerm}
        data = dict(data)
        for key, section in sections.items():
            if key in data:
                data[key] = from_mapping(section, data[key] or {})
        return from_mapping(cls, data)

    @classmethod
    def from_yaml(cls, path):
        return cls.from_mapping(read_mapping(path))


class ComposedSampler:
    """A pipeline plus the composition asked for; ``mcmc`` overrides the config's kind;
    ``guidance`` is the classifier-free guidance weight w ≥ 0 of a conditioned model;
    ``projection`` an optional projection of the denoised estimate (``projection.DenoisedProjection``),
    applied at every step on top of (or, with ``glideslope_deg=None``, instead of) the negation."""

    def __init__(self, pipeline, config=None, glideslope_deg=None, risk_map=None, inpainting=None, mcmc=None,
                 guidance=0.0, projection=None):
        self.pipeline, self.config = pipeline, config or CompositionConfig()
        self.projection = projection
        self.guidance = as_scalar("guidance", guidance, 0.0)
        self.inpainting = inpainting
        negated, alphas, sharpen = [], [], []
        if glideslope_deg is not None:
            glideslope = self.config.glideslope
            negated.append(TrajectoryEnergy(
                lambda z: energies.glideslope_energy(z, glideslope_deg, glideslope.penalty), pipeline,
                time_scaling=glideslope.time_scaling,
                grad=lambda z: energies.glideslope_energy_grad(z, glideslope_deg, glideslope.penalty)))
            alphas.append(glideslope.alpha)
            sharpen.append(True)    # the paper's 1.3 / 0.3
        if risk_map is not None:
            risk = self.config.risk   # distinct names: each lambda reads its own term when called
            risk.check_horizon(pipeline.horizon)
            arguments = (risk_map, risk.nodes, risk.weights, risk.threshold, risk.penalty)
            negated.append(TrajectoryEnergy(lambda z: energies.risk_energy(z, *arguments), pipeline,
                                            time_scaling=risk.time_scaling,
                                            grad=lambda z: energies.risk_energy_grad(z, *arguments)))
            alphas.append(risk.alpha)
            sharpen.append(False)   # the paper's p_traj / p_risk^α
        kind = mcmc if mcmc is not None else self.config.mcmc.kind
        as_choice("mcmc", kind, CORRECTORS)
        if kind != "none" and not pipeline.model.has_energy:
            raise ConfigError("mcmc", f"the {kind} corrector needs energies; this model predicts ε directly "
                                      "(use an energy model, or mcmc none)")
        kept = [i for i, alpha in enumerate(alphas) if alpha != 0.0]   # a zero-weight term changes nothing
        self.negated, self.alphas = [negated[i] for i in kept], [alphas[i] for i in kept]
        self.sharpen = [sharpen[i] for i in kept]
        self.kind = kind

    def _denoised(self, known):
        """The map of the denoised estimate at every step: the ``projection`` (if any), then, for a model with a
        smooth basis, the nearest smooth trajectory through the known entries and the landing site
        (``basis.project_known``), so that the composed terms and the projection never leave the basis, the
        inpainting stays exact and a site the projection moved stays moved."""
        basis = self.pipeline.model.basis
        if basis is None:
            return self.projection
        mask = torch.zeros(self.pipeline.horizon, self.pipeline.channels, dtype=torch.bool, device=self.pipeline.device)
        mask[-1, L.R_XY] = True   # the landing site as the model and the projection left it: the curve is fit to it
        mask = mask if known is None else mask | known.mask
        projection = self.projection or (lambda x0: x0)
        return lambda x0: basis.project_known(projection(x0) if known is None else known(projection(x0)), mask)

    def composed(self, cond=None, mixture=None):
        """The composed term (energy ``E_t`` and score ``eps``) for a batch's condition input ``cond``,
        or for the equal-weight mixture of the conditionals of the condition inputs ``mixture``."""
        if mixture is not None:
            model = Mixture(*(ModelEnergy(self.pipeline, c, self.guidance) for c in mixture))
        else:
            model = ModelEnergy(self.pipeline, cond, self.guidance)
        return Negation(model, self.negated, self.alphas, self.sharpen) if self.negated else model

    def _mixture(self, mixture, condition):
        """``mixture`` as an ``(M, D)`` array, refused where a mixture cannot be sampled."""
        mixture = np.asarray(mixture, dtype=float)
        if condition is not None or mixture.ndim != 2 or len(mixture) < 1:
            raise ConfigError("mixture", f"needs conditions (M, D) instead of one condition, got {mixture.shape}")
        if not (self.pipeline.conditioned and self.pipeline.model.has_energy):
            raise ConfigError("mixture", "a mixture of conditionals needs a conditioned energy model (its "
                                         "weights are energies); this model is not one")
        return mixture

    def sample(self, n, sampler="ddim", steps=None, seed=0, batch_size=1000, callback=None, condition=None,
               use_site=True, should_stop=None, init=None, skip=0, mixture=None):
        """``(n, K, 17)`` physical trajectories of the composed distribution, conditioned on
        ``condition`` (``(D,)`` or ``(n, D)``; None: unconditional) or on the ``mixture`` of the
        conditions ``(M, D)`` (module docstring), the site hidden without ``use_site``.

        Reproducible for a ``seed``: batches of ``batch_size`` share one generator, so the result
        depends only on ``(n, batch_size, seed, sampler, steps)`` and the condition.
        ``callback(t, x)`` sees the scaled batch before every step and ``(−1, x_0)`` at the end;
        ``should_stop()`` is asked before every network evaluation: True ends sampling and
        ``sample`` returns None. The inpainted entries of the result are exact. ``init``: a physical
        trajectory ``(K, 17)`` (for all samples, e.g. the previous plan) that the reverse process
        starts from, noised to the level of the schedule's step ``skip`` (``loop.reverse_process``):
        only ``steps − skip`` network evaluations.
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        pipeline = self.pipeline
        generator = torch.Generator().manual_seed(int(seed))
        mcmc_generator = torch.Generator().manual_seed(int(seed) + 1)
        scheduler = build_scheduler(sampler, pipeline.schedule)
        steps = default_steps(sampler, pipeline.schedule) if steps is None else steps
        known = self.inpainting.known(pipeline) if self.inpainting is not None else None
        condition = None if condition is None else np.asarray(condition, dtype=float)
        per_sample = condition is not None and condition.ndim == 2
        if per_sample and len(condition) != n:
            raise ValueError(f"{len(condition)} conditions for {n} samples")
        init = None if init is None else pipeline.to_scaled(init)
        mixture = None if mixture is None else self._mixture(mixture, condition)
        out = []
        for start in range(0, n, batch_size):
            count = min(batch_size, n - start)
            cond = pipeline.condition_input(condition[start:start + count] if per_sample else condition, count,
                                            use_site)
            term = self.composed(cond, None if mixture is None else
                                 [pipeline.condition_input(c, count, use_site) for c in mixture])
            corrector = None
            if self.kind != "none":
                options = self.config.mcmc
                corrector = build_corrector(self.kind, term, pipeline.schedule, mcmc_generator, steps=options.steps,
                                            step_scale=options.step_scale, t_min_fraction=options.t_min_fraction)
            x = reverse_process(term.eps, scheduler, (count, pipeline.horizon, pipeline.channels), steps,
                                generator, pipeline.device, known=known, corrector=corrector, callback=callback,
                                should_stop=should_stop, forward_only=pipeline.forward_only and corrector is None,
                                denoised=self._denoised(known), init=init, skip=skip)
            if x is None:
                return None
            z = pipeline.to_physical(x)
            out.append(self.inpainting.apply(z) if self.inpainting is not None else z)
        return np.concatenate(out, axis=0)

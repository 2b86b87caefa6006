"""Composed sampling set up from ``config/composition.yaml``: glideslope and risk-map negation,
inpainting and an optional MCMC corrector around the bundled (or any energy) model.

    composed = ComposedSampler(generator, CompositionConfig.from_yaml(path),
                               glideslope_deg=30, risk_map=map, inpainting=constraints)
    trajectories = composed.sample(n, seed=0)

With nothing to compose, ``sample`` is exactly ``generator.sample``.
"""

import dataclasses

import torch

from . import energies
from .composition import TIME_SCALINGS, ModelEnergy, Negation, TrajectoryEnergy, composed_eps
from .config import ConfigError, from_mapping, read_mapping
from .mcmc import build_corrector

MCMC_KINDS = ("none", "ula", "mala", "hmc")


def _nonnegative(owner, name, value):
    if not (isinstance(value, (int, float)) and value >= 0):
        raise ConfigError(f"{owner}.{name}", f"must be a number >= 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class GlideslopeTerm:
    alpha: float = 0.3
    penalty: float = 0.03
    time_scaling: str = "constant"

    def __post_init__(self):
        _nonnegative("glideslope", "alpha", self.alpha)
        _nonnegative("glideslope", "penalty", self.penalty)
        if self.time_scaling not in TIME_SCALINGS:
            raise ConfigError("glideslope.time_scaling", f"expected one of {TIME_SCALINGS}")


@dataclasses.dataclass(frozen=True)
class RiskTerm:
    alpha: float = 0.3
    penalty: float = 2.0
    threshold: float = 1.0
    nodes: tuple = (15, 16, 17, 18, 19)
    weights: tuple = (1.0, 2.0, 2.0, 2.0, 1.0)
    time_scaling: str = "constant"

    def __post_init__(self):
        _nonnegative("risk", "alpha", self.alpha)
        _nonnegative("risk", "penalty", self.penalty)
        _nonnegative("risk", "threshold", self.threshold)
        object.__setattr__(self, "nodes", tuple(int(k) for k in self.nodes))
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        if not self.nodes or len(self.nodes) != len(self.weights):
            raise ConfigError("risk.weights", f"need one weight per node: {len(self.nodes)} nodes, "
                                              f"{len(self.weights)} weights")
        for w in self.weights:
            _nonnegative("risk", "weights", w)
        if self.time_scaling not in TIME_SCALINGS:
            raise ConfigError("risk.time_scaling", f"expected one of {TIME_SCALINGS}")


@dataclasses.dataclass(frozen=True)
class McmcTerm:
    kind: str = "none"
    steps: int = 2
    step_scale: float = 0.1
    t_min_fraction: float = 0.1

    def __post_init__(self):
        if self.kind not in MCMC_KINDS:
            raise ConfigError("mcmc.kind", f"expected one of {MCMC_KINDS}, got {self.kind!r}")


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
    """A generator plus the composition asked for; ``mcmc`` overrides the config's kind."""

    def __init__(self, generator, config=None, glideslope_deg=None, risk_map=None, inpainting=None, mcmc=None):
        self.generator, self.config = generator, config or CompositionConfig()
        self.inpainting = inpainting
        negated, alphas = [], []
        if glideslope_deg is not None:
            glideslope = self.config.glideslope
            negated.append(TrajectoryEnergy(
                lambda z: energies.glideslope_energy(z, glideslope_deg, glideslope.penalty), generator,
                time_scaling=glideslope.time_scaling))
            alphas.append(glideslope.alpha)
        if risk_map is not None:
            risk = self.config.risk   # distinct names: each lambda reads its own term when called
            negated.append(TrajectoryEnergy(
                lambda z: energies.risk_energy(z, risk_map, risk.nodes, risk.weights, risk.threshold, risk.penalty),
                generator, time_scaling=risk.time_scaling))
            alphas.append(risk.alpha)
        kind = mcmc if mcmc is not None else self.config.mcmc.kind
        if kind not in MCMC_KINDS:
            raise ConfigError("mcmc", f"expected one of {MCMC_KINDS}, got {kind!r}")
        self.energy = None
        if negated or kind != "none":
            model = ModelEnergy(generator)
            self.energy = Negation(model, negated, alphas) if negated else model
        self.kind = kind

    def sample(self, n, sampler="ddim", steps=None, seed=0, batch_size=1000, callback=None):
        """``(n, K, 17)`` physical trajectories of the composed distribution."""
        eps_fn = composed_eps(self.energy, self.generator.schedule) if self.energy is not None else None
        corrector = None
        if self.kind != "none":
            options = self.config.mcmc
            corrector = build_corrector(self.kind, self.energy, self.generator.schedule,
                                        torch.Generator().manual_seed(int(seed) + 1), steps=options.steps,
                                        step_scale=options.step_scale, t_min_fraction=options.t_min_fraction)
        return self.generator.sample(n, sampler=sampler, steps=steps, seed=seed, batch_size=batch_size,
                                     eps_fn=eps_fn, callback=callback, corrector=corrector,
                                     inpainting=self.inpainting)

"""Planner settings: :class:`PlannerConfig` (the ``planner`` section of ``config/planner.yaml``)
and the measured constants of the refinement stage."""

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from difftraj_ros.composition.composed import CompositionConfig, RiskTerm
from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import LandingBox
from difftraj_ros.core.validation import (
    ConfigError,
    Spec,
    check_declared,
    entries,
    from_mapping,
    parameter,
)
from difftraj_ros.diffusion.samplers import SAMPLERS
from difftraj_ros.planning.selections import SITE_SELECTIONS, WARM_STARTS, choices_text, load
from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.vehicle.problem import OBJECTIVES, Problem

# Refinement settings: the solver's defaults but at most 25 iterations. `bench planner --n 60`: accepted
# warm starts take a median 6; the failing candidates are sites infeasible under the glideslope, where
# SCvx cycles to its cap. Cap 50: 56/60 accepted, p90 2.52 s; 25: 56/60, p90 1.93 s; 15: 54/60.
REFINEMENT_SCVX = {"max_iterations": 25}
# A warm refinement starts near its optimum: one whose defect has not fallen 10 % in 4 iterations (tested from
# iteration 8 on) while still above 5e-3 is not converging (cold solves keep the solver's window: a cold solve
# may plateau for 8). bench planner --n 50 --seed 11: the refinements that stalled so ended at defects 0.013-0.043;
# one that was creeping down at 7.8e-4 would have converged (hence the floor).
WARM_STALL_WINDOW = 4
WARM_STALL_DEFECT = 5e-3
COLD_START_RESERVE_S = 0.5   # time kept for the cold start (a cold solve: median 0.34 s, README)
CONE_MARGIN = 0.9   # a landing site is reachable when the start is this far inside its glideslope cone
# Candidates landing this close to a site where SCvx did not converge are skipped (`bench planner --n 60`:
# radius 0 → 42 plans from a candidate, p90 1.93 s; 0.3 → 44, 2.11 s; 1.0 → 43, 1.34 s).
FAILED_SITE_RADIUS = 1.0
# The planner's sampling (models/planner.pt, 24 requests side by side with the baseline, load 4-7): 16
# candidates x 4 DDIM steps p50 0.095 s, median t_f ratio 1.000; 2 steps: t_f 1.21x; 6 steps or 32
# candidates: p50 0.12 s, no better (docs/measurements.md#planner-node).
PLANNER_CANDIDATES = 16
PLANNER_DDIM_STEPS = 4
# The risk negation where the planner composes it, beside the site steering: weight 0.05 growing with the signal
# (time scaling "signal"). Spline model, 4 steps, 10 requests: position roughness 3.2x the optima's without the
# negation, 3.6x with this, 8.7x at 0.05 constant and 47x at 0.3 signal; samples on risky ground 0-1 % each
# (the steering); docs/measurements.md#the-planners-samples-one-by-one-issue-31.
PLANNER_RISK_ALPHA = 0.05
PLANNER_RISK_SCALING = "signal"
# Replanning from the previous plan (planning/replan.py): the state must lie within this distance
# (max of the position and velocity offsets, non-dimensional) of the plan; 0 turns it off.
REPLAN_TOLERANCE = 0.1
REPLAN_STEPS = 2   # reverse steps (of ``steps``) run from the previous plan noised to that level

OUT_OF_RANGE_ACTIONS = ("cold_start", "reject")
NO_FALLBACK = "none"
# Site-hidden samples steered towards admissible ground by at most this much per reverse step (m). 10 requests
# of random obstacle fields, 16 samples x 4 steps of the spline model: samples on risky ground 45 % unsteered,
# 10 % at 1 m, 1 % at 2 m, position roughness unchanged (5.6x the optima's median; docs/measurements.md).
SITE_STEERING_STEP = 2.0
# The composition's safe boxes: 0.5, 1 and 2 m measured alike (30 requests: 5 SCvx iterations, t_f 1.000 each).
SITE_BOX_WIDTH = 1.0

# Vehicle fields of Problem the planner takes from its configuration (the state gives the rest), declared
# here (their defaults are Problem's).
VEHICLE_FIELDS = {
    "m_dry": Spec("dry mass (a state's mass must exceed it)", 0.01, 100.0),
    "T_min": Spec("least thrust", 0.01, 100.0),
    "T_max": Spec("largest thrust", 0.01, 100.0),
    "gimbal_max_deg": Spec("largest gimbal angle", 1.0, 90.0, "deg"),
    "tilt_max_deg": Spec("largest tilt of the body axis from the vertical", 1.0, 180.0, "deg"),
    "w_max_deg_s": Spec("largest body rate", 1.0, 3600.0, "deg/s"),
    "landing_box": Spec("x_min, x_max, y_min, y_max of admissible landing sites", -1000.0, 1000.0),
    "objective": Spec("what SCvx minimises", choices=OBJECTIVES),
}


@dataclass(frozen=True)
class CompositionSelection:
    """The ``composition`` selection's settings (``selection.composition.*``)."""

    site_box_width: float = parameter(SITE_BOX_WIDTH, "largest width of the safe box a candidate's site moves in "
                                                      "(0: fixed sites)", 0.0, 8.0)
    site_steering_step: float = parameter(SITE_STEERING_STEP, "largest move per reverse step of a sample's landing "
                                                              "site towards the nearest admissible cell (0: off, the "
                                                              "risk negation alone)", 0.0, 8.0, "m")

    def __post_init__(self):
        check_declared(self, "selection.composition.")


@dataclass(frozen=True)
class DivertSelection:
    """The ``divert`` selection's settings (``selection.divert.*``)."""

    target_width: float = parameter(0.3, "largest width of a target's safe box (0: fixed sites)", 0.0, 8.0)
    warm_start: str = parameter("divert", f"warm start of a target's refinement: {choices_text(WARM_STARTS)}",
                                choices=tuple(WARM_STARTS))

    def __post_init__(self):
        check_declared(self, "selection.divert.")


@dataclass(frozen=True)
class RetrievalSelection:
    """The ``retrieval`` selection's settings (``selection.retrieval.*``)."""

    neighbours: int = parameter(PLANNER_CANDIDATES, "library trajectories nearest in condition, refined nearest "
                                                    "first", 1, 1024)
    site_box_width: float = parameter(SITE_BOX_WIDTH, "largest width of the safe box a retrieved trajectory's site "
                                                      "moves in (0: fixed sites)", 0.0, 8.0)

    def __post_init__(self):
        check_declared(self, "selection.retrieval.")


@dataclass(frozen=True)
class SelectionSettings:
    """Each site selection's own settings, a section per selection (``selection.<name>.*``)."""

    composition: CompositionSelection = field(default_factory=CompositionSelection)
    divert: DivertSelection = field(default_factory=DivertSelection)
    retrieval: RetrievalSelection = field(default_factory=RetrievalSelection)

    @classmethod
    def from_mapping(cls, data):
        sections = {f.name: f.type for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(sections))
        if unknown:
            raise ConfigError(f"selection.{unknown[0]}", f"unknown section; known: {sorted(sections)}")
        return cls(**{name: from_mapping(sections[name], value) if isinstance(value, dict) else value
                      for name, value in data.items()})


# The flat names of settings that moved into a selection's section: still read, with a deprecation warning.
DEPRECATED_NAMES = {
    "target_width": ("selection.divert.target_width",),
    "warm_start": ("selection.divert.warm_start",),
    "site_box_width": ("selection.composition.site_box_width", "selection.retrieval.site_box_width"),
}


def renamed(flat):
    """The dotted settings ``flat`` with each of :data:`DEPRECATED_NAMES` replaced by its new names (where
    those are not given as well), one :class:`FutureWarning` line per old name."""
    out = dict(flat)
    for old, new in DEPRECATED_NAMES.items():
        if old in out:
            value = out.pop(old)
            warnings.warn(f"planner setting {old!r} is deprecated: use {' and '.join(map(repr, new))}", FutureWarning,
                          stacklevel=3)
            out.update({name: value for name in new if name not in flat})
    return out


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (the ``planner`` section of ``config/planner.yaml``).

    ``site_selection``: one of :data:`~difftraj_ros.planning.selections.SITE_SELECTIONS`:
    ``composition`` (the default, the paper's: samples with the site hidden, their mean and then the
    admissible ones by predicted cost refined in safe boxes), ``retrieval`` (the nearest dataset trajectories
    refined the same way) or ``divert`` (a free-site SCvx solve first, then the admissible cells nearest to its
    site in safe boxes, warm-started); each reads its own section of ``selection``
    (:class:`SelectionSettings`: ``selection.composition.site_box_width``, ``selection.divert.target_width``,
    ``selection.divert.warm_start``, ``selection.retrieval.neighbours`` …; the old flat names
    :data:`DEPRECATED_NAMES` still work, with a warning).
    ``fallback``: the selection tried, without the model, when the selection accepts nothing (``none``: no
    fallback); then, with ``cold_start``, the cold start: the chain :attr:`fallback_chain`, see
    :mod:`~difftraj_ros.planning.planner`.
    ``candidates``: diffusion samples per sampling (the composition's, and a diffusion warm start's).
    ``reachability``: screen every site with the 3-DoF test (:mod:`~difftraj_ros.planning.reachability`)
    before a refinement is spent on it. ``projection``: impose the glideslope by projecting every denoised
    estimate onto its cone, the thrust bounds and (site hidden) the landing box
    (:class:`~difftraj_ros.composition.projection.DenoisedProjection`) instead of the glideslope negation
    (the risk map stays composed by negation, ``composition.risk``).
    ``glideslope_deg`` (None or 0: off) is both composed into the sampling and imposed on SCvx.
    ``out_of_range``: what to do, where the model is used (:attr:`uses_model`), with a state outside
    its training range (Table 2 widened by ``range_margin`` of each range's width): ``cold_start``
    (skip sampling) or ``reject``.
    ``replan_tolerance``: a previous plan passed to ``Planner.plan`` is used only when the state lies
    within this offset of it (:func:`~difftraj_ros.planning.replan.locate`; 0: never);
    ``replan_steps``: the reverse steps (the last ``min(replan_steps, steps)`` of the ``steps``-step
    schedule) that the diffusion samples of a replan run from the previous plan, noised to that step's level.
    """

    site_selection: str = parameter("composition", f"where a plan lands and how: {choices_text(SITE_SELECTIONS)}",
                                    choices=tuple(SITE_SELECTIONS))
    fallback: str = parameter("divert", "site selection tried without the model when the selection accepts "
                                        "nothing (none: straight to the cold start)",
                              choices=(*SITE_SELECTIONS, NO_FALLBACK))
    reachability: bool = parameter(True, "screen each landing site with the 3-DoF reachability test before "
                                         "refining it")
    projection: bool = parameter(True, "impose the glideslope by projecting each denoised estimate onto its cone "
                                       "(and the thrust bounds and landing box) instead of composing it by negation")
    # One reverse step of 1024 candidates: 0.6 s (student) / 1.35 s (energy teacher) on 2 loaded cores, and
    # the deadline is checked between network evaluations; each candidate logs 2.7 KB.
    candidates: int = parameter(PLANNER_CANDIDATES, "diffusion samples per sampling", 1, 1024)
    sampler: str = parameter("ddim", "reverse sampler", choices=SAMPLERS)
    # At most the model's schedule allows (the bundled models: 1000; checked against the model on set).
    steps: int = parameter(PLANNER_DDIM_STEPS, "reverse diffusion steps", 1, 1000)
    seed: int = parameter(0, "sampling seed: the same inputs give the same plan", 0, 2**31 - 1)
    # A warm-started refinement takes ~0.05 s at best: 64 fill the default 3 s deadline.
    max_refinements: int = parameter(4, "candidates refined with SCvx before the cold start", 1, 64)
    # tan(89 deg) = 57: a steeper cone leaves a needle above the site.
    glideslope_deg: Optional[float] = parameter(30.0, "glideslope cone angle above the ground, composed into "
                                                      "sampling and imposed on SCvx; 0 = off", 0.0, 89.0, "deg",
                                                off=0.0)
    risk_threshold: float = parameter(0.05, "highest acceptable landing-site risk, 0..1 (also what the targets "
                                            "must meet)", 0.0, 1.0)
    propagation_tolerance: float = parameter(1e-3, "max miss of the nonlinear propagation at touchdown "
                                                   "(non-dimensional)", 1e-9, 1.0)
    constraint_tolerance: float = parameter(1e-4, "max violation of any node constraint (non-dimensional)", 1e-9, 1.0)
    # A plan holds the plan lock (goals, the service and the timer wait) for up to its deadline.
    deadline_s: float = parameter(3.0, "wall-clock budget of one plan (checked at every sampling step and SCvx "
                                       "iteration)", 1e-6, 3600.0, "s")
    cold_start: bool = parameter(True, "try a cold-start SCvx solve when every candidate fails")
    out_of_range: str = parameter("cold_start", "what a state outside the model's training range gets",
                                  choices=OUT_OF_RANGE_ACTIONS)
    range_margin: float = parameter(0.25, "training range widened by this fraction of its width on both sides",
                                    0.0, 10.0)
    replan_tolerance: float = parameter(REPLAN_TOLERANCE, "a replan starts from the last accepted plan when the "
                                                          "state lies within this distance of it (max of position "
                                                          "and velocity offsets, non-dimensional); 0 = always plan "
                                                          "fresh", 0.0, 100.0)
    replan_steps: int = parameter(REPLAN_STEPS, "reverse diffusion steps (the last of steps, at most steps) a "
                                                "replan's samples run from the previous plan noised to that level",
                                  1, 1000)
    selection: SelectionSettings = field(default_factory=SelectionSettings)
    vehicle: dict = entries(VEHICLE_FIELDS, Problem)
    composition: CompositionConfig = field(default_factory=lambda: CompositionConfig(
        risk=RiskTerm(alpha=PLANNER_RISK_ALPHA, time_scaling=PLANNER_RISK_SCALING)))
    scvx: ScvxSettings = field(default_factory=lambda: ScvxSettings(**REFINEMENT_SCVX))

    def __post_init__(self):
        check_declared(self)
        if isinstance(self.selection, dict):
            object.__setattr__(self, "selection", SelectionSettings.from_mapping(self.selection))
        if isinstance(self.composition, dict):
            object.__setattr__(self, "composition", CompositionConfig.from_mapping(self.composition))
        if isinstance(self.scvx, dict):
            object.__setattr__(self, "scvx", from_mapping(ScvxSettings, self.scvx))
        self.problem_for(Problem().x0, (0.0, 0.0))  # the vehicle fields must make a valid Problem

    @classmethod
    def from_mapping(cls, data):
        """From a nested mapping (a config file's); the :data:`DEPRECATED_NAMES` at its top level still work,
        each with a deprecation warning."""
        moved = renamed({old: data[old] for old in DEPRECATED_NAMES if old in data})
        data = {key: value for key, value in data.items() if key not in DEPRECATED_NAMES}
        if moved:
            given = data.get("selection", {})
            data["selection"] = {name: dict(section) for name, section in given.items()}
            for name, value in moved.items():
                _, section, key = name.split(".")
                data["selection"].setdefault(section, {}).setdefault(key, value)   # the new name wins
        return from_mapping(cls, data)

    def describe(self):
        """One line saying what a planner with this configuration does (the node's startup log)."""
        chain = " -> ".join(self.fallback_chain + (("cold start",) if self.cold_start else ()))
        line = f"planning: {load(SITE_SELECTIONS, self.site_selection).describe(self)}; fallback chain: {chain}"
        if self.replan_tolerance > 0.0:
            return line + f"; replans from the previous plan within {self.replan_tolerance:g}"
        return line + "; replans fresh"

    @property
    def fallback_chain(self):
        """The site selections a plan tries in turn, by name: ``site_selection``, then ``fallback`` (without the
        model; skipped when it is the selection or ``none``); the cold start, with ``cold_start``, comes last."""
        return tuple(dict.fromkeys(name for name in (self.site_selection, self.fallback) if name in SITE_SELECTIONS))

    @property
    def uses_model(self):
        """Whether plans sample the diffusion model (composition, or diffusion warm starts)."""
        return load(SITE_SELECTIONS, self.site_selection).uses_model(self)

    @property
    def landing_box(self):
        """The :class:`~difftraj_ros.core.geometry.LandingBox` of admissible landing sites."""
        return LandingBox(*self.vehicle.get("landing_box", Problem.landing_box))

    def problem_for(self, state, site, K=L.HORIZON):
        """The SCvx problem with ``K`` nodes from ``state (14,)`` to ``site (2,)`` with this vehicle."""
        state = np.asarray(state, dtype=float)
        return Problem(r0=tuple(state[L.R]), v0=tuple(state[L.V]), q0=tuple(state[L.Q]), w0=tuple(state[L.W]),
                       m_wet=float(state[L.M]), landing_site=tuple(float(s) for s in site),
                       glideslope_deg=self.glideslope_deg, K=K, **self.vehicle)

"""Planner settings: :class:`PlannerConfig` (the ``planner`` section of ``config/planner.yaml``)
and the measured constants of the refinement stage."""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from difftraj_ros.composition.composed import CompositionConfig
from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import LandingBox
from difftraj_ros.core.validation import ConfigError, as_choice, as_int, as_scalar, from_mapping
from difftraj_ros.diffusion.samplers import SAMPLERS
from difftraj_ros.planning.strategies import SITE_SELECTIONS, WARM_STARTS
from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.vehicle.problem import Problem

# Refinement settings: the solver's defaults but at most 25 iterations. `bench planner --n 60`: accepted
# warm starts take a median 6; the failing candidates are sites infeasible under the glideslope, where
# SCvx cycles to its cap. Cap 50: 56/60 accepted, p90 2.52 s; 25: 56/60, p90 1.93 s; 15: 54/60.
REFINEMENT_SCVX = {"max_iterations": 25}
COLD_START_RESERVE_S = 0.5   # time kept for the cold start (a cold solve: median 0.34 s, README)
CONE_MARGIN = 0.9   # a landing site is reachable when the start is this far inside its glideslope cone
# Candidates landing this close to a site where SCvx did not converge are skipped (`bench planner --n 60`:
# radius 0 → 42 plans from a candidate, p90 1.93 s; 0.3 → 44, 2.11 s; 1.0 → 43, 1.34 s).
FAILED_SITE_RADIUS = 1.0
# `bench planner --n 60` (bundled model): 10 steps p50 0.69 s, 41 plans from a candidate; 20 steps
# p50 1.17 s, 39; 56 and 55 of 60 accepted with the cold start.
PLANNER_DDIM_STEPS = 10
# Replanning from the previous plan (planning/replan.py): the state must lie within this distance
# (max of the position and velocity offsets, non-dimensional) of the plan; 0 turns it off.
REPLAN_TOLERANCE = 0.1
REPLAN_STEPS = 5   # reverse steps (of ``steps``) run from the previous plan noised to that level

OUT_OF_RANGE_ACTIONS = ("cold_start", "reject")
# `bench planner --baseline`: the composition's candidate boxes (docs/measurements.md#planner-node).
SITE_BOX_WIDTH = 1.0

# Vehicle fields of Problem the planner takes from its configuration (the state gives the rest).
VEHICLE_FIELDS = ("m_dry", "T_min", "T_max", "gimbal_max_deg", "tilt_max_deg", "w_max_deg_s", "landing_box",
                  "objective")


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (the ``planner`` section of ``config/planner.yaml``).

    ``site_selection``: a strategy of :data:`~difftraj_ros.planning.strategies.SITE_SELECTIONS`:
    ``composition`` (the default, the paper's: risk-negated samples with the site hidden, ranked by
    predicted cost under the risk threshold, refined in safe boxes up to ``site_box_width`` wide, then
    the divert) or ``divert`` (a free-site SCvx solve first, then the admissible cells nearest to its site
    with safe boxes up to ``target_width`` wide, warm-started by ``warm_start``, one of
    :data:`~difftraj_ros.planning.strategies.WARM_STARTS`); see :mod:`~difftraj_ros.planning.planner`.
    ``candidates``: diffusion samples per sampling.
    ``reachability``: screen every site with the 3-DoF test (:mod:`~difftraj_ros.planning.reachability`)
    before a refinement is spent on it. ``projection``: impose the glideslope by projecting every denoised
    estimate onto its cone, the thrust bounds and (site hidden) the landing box
    (:class:`~difftraj_ros.composition.projection.DenoisedProjection`) instead of the glideslope negation
    (the risk map stays composed by negation, ``composition.risk``).
    ``glideslope_deg`` (None: off) is both composed into the sampling and imposed on SCvx.
    ``out_of_range``: what to do, where the model is used (:attr:`uses_model`), with a state outside
    its training range (Table 2 widened by ``range_margin`` of each range's width): ``cold_start``
    (skip sampling) or ``reject``.
    ``replan_tolerance``: a previous plan passed to ``Planner.plan`` is used only when the state lies
    within this offset of it (:func:`~difftraj_ros.planning.replan.locate`; 0: never);
    ``replan_steps``: the reverse steps (the last ``min(replan_steps, steps)`` of the ``steps``-step
    schedule) that the diffusion samples of a replan run from the previous plan, noised to that step's level.
    """

    site_selection: str = "composition"
    target_width: float = 0.3
    site_box_width: float = SITE_BOX_WIDTH
    warm_start: str = "divert"
    reachability: bool = True
    projection: bool = True
    candidates: int = 64
    sampler: str = "ddim"
    steps: int = PLANNER_DDIM_STEPS
    seed: int = 0
    max_refinements: int = 4
    glideslope_deg: Optional[float] = 30.0
    risk_threshold: float = 0.05
    risk_weight: float = 10.0
    fuel_weight: float = 1.0
    defect_weight: float = 1.0
    propagation_tolerance: float = 1e-3
    constraint_tolerance: float = 1e-4
    deadline_s: float = 3.0
    cold_start: bool = True
    out_of_range: str = "cold_start"
    range_margin: float = 0.25
    replan_tolerance: float = REPLAN_TOLERANCE
    replan_steps: int = REPLAN_STEPS
    vehicle: dict = field(default_factory=dict)
    composition: CompositionConfig = field(default_factory=CompositionConfig)
    scvx: ScvxSettings = field(default_factory=lambda: ScvxSettings(**REFINEMENT_SCVX))

    def __post_init__(self):
        for name in ("candidates", "steps", "max_refinements"):
            as_int(name, getattr(self, name), 1)
        as_int("replan_steps", self.replan_steps, 1)
        as_int("seed", self.seed, 0)
        as_choice("sampler", self.sampler, SAMPLERS)
        as_choice("site_selection", self.site_selection, tuple(SITE_SELECTIONS))
        as_choice("warm_start", self.warm_start, tuple(WARM_STARTS))
        as_scalar("target_width", self.target_width, 0.0, 8.0)
        as_scalar("site_box_width", self.site_box_width, 0.0, 8.0)
        if self.glideslope_deg is not None:
            as_scalar("glideslope_deg", self.glideslope_deg, 0.0, 90.0, high_open=True)
        as_scalar("risk_threshold", self.risk_threshold, 0.0, 1.0)
        for name in ("risk_weight", "fuel_weight", "defect_weight", "range_margin", "replan_tolerance"):
            as_scalar(name, getattr(self, name), 0.0)
        for name in ("propagation_tolerance", "constraint_tolerance", "deadline_s"):
            as_scalar(name, getattr(self, name), 0.0, low_open=True)
        as_choice("out_of_range", self.out_of_range, OUT_OF_RANGE_ACTIONS)
        unknown = set(self.vehicle) - set(VEHICLE_FIELDS)
        if unknown:
            raise ConfigError("vehicle", f"unknown fields {sorted(unknown)}; expected some of {VEHICLE_FIELDS}")
        if isinstance(self.composition, dict):
            object.__setattr__(self, "composition", CompositionConfig.from_mapping(self.composition))
        if isinstance(self.scvx, dict):
            object.__setattr__(self, "scvx", from_mapping(ScvxSettings, self.scvx))
        self.problem_for(Problem().x0, (0.0, 0.0))  # the vehicle fields must make a valid Problem

    @classmethod
    def from_mapping(cls, data):
        return from_mapping(cls, data)

    def describe(self):
        """One line saying what a planner with this configuration does (the node's startup log)."""
        line = SITE_SELECTIONS[self.site_selection].describe(self)
        if self.cold_start:
            line += "; cold start last"
        if self.replan_tolerance > 0.0:
            return line + f"; replans from the previous plan within {self.replan_tolerance:g}"
        return line + "; replans fresh"

    @property
    def uses_model(self):
        """Whether plans sample the diffusion model (composition, or diffusion warm starts)."""
        return SITE_SELECTIONS[self.site_selection].uses_model(self)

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

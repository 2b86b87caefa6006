"""The landing planner used by the ROS node: composed diffusion sampling, ranking, SCvx refinement.

One call of :meth:`Planner.plan` turns a lander state ``(14,)`` (layout of :mod:`layout`) and a
:class:`~risk_map.RiskMap` into a :class:`Plan`:

1. **Sample** ``candidates`` trajectories from the bundled model composed at inference time:
   node 0 inpainted to the current state and the last node to touchdown (altitude 0, v_f, upright,
   no rate; the site's x, y left free), the glideslope cone and the risk map by negation
   (:class:`~composer.ComposedSampler`).
2. **Rank** them by ``score = w_risk·R(site) + w_fuel·(m_0 − m_K) + w_defect·d`` where ``d``
   is the translational dynamics defect (:func:`translational_defect`); candidates whose site is
   riskier than ``risk_threshold`` or outside the landing box go last.
3. **Refine** the best ones in order with SCvx, warm-started from the sample with the landing
   site fixed at the candidate's. A refinement is accepted only if SCvx converged, every node
   constraint holds, the nonlinear propagation (:mod:`feasibility`) lands within
   ``propagation_tolerance`` and the site's risk is at most the threshold.
4. If none is accepted, a **cold start** to the nearest admissible low-risk cell, then failure.

A deadline bounds the whole call: sampling is cut off with ``TIMEOUT``; before each refinement
the planner checks that the previous refinement's duration, plus a reserve for the cold start,
still fits, and otherwise goes on to the cold start; ``TIMEOUT`` if even that cannot start. No ROS import: the node in :mod:`planner_node` adapts messages.
"""

import enum
import math
import time
import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import layout as L
from .composer import CompositionConfig, ComposedSampler
from .composition import Inpainting
from .config import ConfigError, as_scalar, from_mapping
from .feasibility import constraint_violations, final_error
from .problem import Problem
from .quaternion import to_dcm, to_euler_deg
from .samplers import SAMPLERS
from .sampling import ProblemDistribution
from .scvx import ScvxSettings, estimate_t_f, solve


class PlanStatus(enum.IntEnum):
    """Outcome of a plan; the values are ``difftraj_msgs/Trajectory``'s ``STATUS_*`` constants."""

    OK = 0
    OK_COLD_START = 1
    CANDIDATE = 2
    FAILED = 10
    TIMEOUT = 11
    INVALID_INPUT = 12
    STALE_INPUT = 13
    NO_INPUT = 14

    @property
    def accepted(self):
        return self in (PlanStatus.OK, PlanStatus.OK_COLD_START)


# Refinement settings measured on diffusion samples (README, planner figures): a softer trust-region
# penalty than the solver's default lets t_f move further per iteration (8-10 SCvx iterations
# instead of 15-23, and ~25 % shorter t_f), a 3 % cost tolerance stops the slow final crawl, and
# 10 iterations bound a failing refinement (accepted ones: median 6; 15 gave the same acceptance
# on `bench planner --n 60` with p90 latency 2.27 s instead of 1.85 s).
REFINEMENT_SCVX = dict(trust_penalty=0.03, tol_cost=0.03, max_iterations=10)
COLD_START_RESERVE_S = 0.5   # time kept for the cold start (a cold solve: median 0.34 s, README)
CONE_MARGIN = 0.9   # a landing site is reachable when the start is this far inside its glideslope cone
# `bench planner --n 60`: 10 steps p50 0.62-0.72 s / p90 1.85-2.07 s, 52 plans from a candidate;
# 20 steps p50 1.08 s / p90 1.58 s, 56; both 57/60 accepted with the cold start.
PLANNER_DDIM_STEPS = 10

# Vehicle fields of Problem the planner takes from its configuration (the state gives the rest).
VEHICLE_FIELDS = ("m_dry", "T_min", "T_max", "gimbal_max_deg", "tilt_max_deg", "w_max_deg_s", "landing_box",
                  "objective")


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (the ``planner`` section of ``config/planner.yaml``).

    ``glideslope_deg`` (None: off) is both composed into the sampling and imposed on SCvx.
    ``out_of_range``: what to do with a state outside the model's training range (Table 2
    widened by ``range_margin`` of each range's width): ``cold_start`` (skip sampling) or ``reject``.
    """

    candidates: int = 64
    sampler: str = "ddim"
    steps: int = PLANNER_DDIM_STEPS
    seed: int = 0
    max_refinements: int = 4
    glideslope_deg: Optional[float] = 30.0
    risk_threshold: float = 0.2
    risk_weight: float = 10.0
    fuel_weight: float = 1.0
    defect_weight: float = 1.0
    propagation_tolerance: float = 1e-3
    constraint_tolerance: float = 1e-4
    deadline_s: float = 3.0
    cold_start: bool = True
    out_of_range: str = "cold_start"
    range_margin: float = 0.25
    vehicle: dict = field(default_factory=dict)
    composition: CompositionConfig = field(default_factory=CompositionConfig)
    scvx: ScvxSettings = field(default_factory=lambda: ScvxSettings(**REFINEMENT_SCVX))

    def __post_init__(self):
        for name in ("candidates", "steps", "max_refinements"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(name, f"expected an integer >= 1, got {value!r}")
        if self.sampler not in SAMPLERS:
            raise ConfigError("sampler", f"expected one of {SAMPLERS}, got {self.sampler!r}")
        if self.glideslope_deg is not None:
            as_scalar("glideslope_deg", self.glideslope_deg, 0.0, 90.0, high_open=True)
        as_scalar("risk_threshold", self.risk_threshold, 0.0, 1.0)
        for name in ("risk_weight", "fuel_weight", "defect_weight", "range_margin"):
            as_scalar(name, getattr(self, name), 0.0)
        for name in ("propagation_tolerance", "constraint_tolerance", "deadline_s"):
            as_scalar(name, getattr(self, name), 0.0, low_open=True)
        if self.out_of_range not in ("cold_start", "reject"):
            raise ConfigError("out_of_range", f"expected 'cold_start' or 'reject', got {self.out_of_range!r}")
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

    @property
    def landing_box(self):
        """``(x_min, x_max, y_min, y_max)`` of admissible landing sites."""
        return tuple(self.vehicle.get("landing_box", Problem.landing_box))

    def problem_for(self, state, site):
        """The SCvx problem from ``state (14,)`` to ``site (2,)`` with this vehicle."""
        state = np.asarray(state, dtype=float)
        return Problem(r0=tuple(state[L.R]), v0=tuple(state[L.V]), q0=tuple(state[L.Q]), w0=tuple(state[L.W]),
                       m_wet=float(state[L.M]), landing_site=tuple(float(s) for s in site),
                       glideslope_deg=self.glideslope_deg, **self.vehicle)


@dataclass
class Plan:
    """What :meth:`Planner.plan` returns.

    ``trajectory (K, 17)`` and ``t_f`` are set only when ``status.accepted``. ``candidates
    (N, K, 17)``, ``candidate_risks (N,)`` and ``scores (N,)`` are the samples in sampling order
    (empty when sampling was skipped); ``selected`` indexes the candidate the plan was refined
    from (−1: none, e.g. a cold start). Times are wall seconds.
    """

    status: PlanStatus
    message: str
    trajectory: Optional[np.ndarray] = None
    t_f: float = math.nan
    landing_site: Optional[np.ndarray] = None
    landing_risk: float = math.nan
    scvx_iterations: int = 0
    virtual_control_norm: float = math.nan
    propagation_error: float = math.nan
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, 20, L.CHANNELS)))
    candidate_risks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    selected: int = -1
    refinements: int = 0
    time_sampling: float = 0.0
    time_ranking: float = 0.0
    time_refining: float = 0.0

    @property
    def fuel(self):
        return math.nan if self.trajectory is None else float(self.trajectory[0, L.M] - self.trajectory[-1, L.M])


class PlanningTimeout(Exception):
    """Raised inside the sampler's callback when the deadline passes."""


@dataclass
class _Attempt:
    """One SCvx refinement: its solution, checks and the reason it was rejected (None: accepted)."""

    solution: object
    site: np.ndarray
    risk: float
    propagation_error: float
    rejection: Optional[str]


class Planner:
    """Plans landings with a :class:`~generator.TrajectoryGenerator` and a :class:`PlannerConfig`."""

    def __init__(self, generator, config=None):
        self.generator = generator
        self.config = config or PlannerConfig()
        self.training_ranges = training_ranges(ProblemDistribution(), self.config.range_margin)

    def warm_up(self):
        """Compile the SCvx sub-problem (seconds, once per thread) and run the sampler once."""
        problem = self.config.problem_for(Problem().x0, (0.0, 0.0))
        solve(problem, settings=dataclasses.replace(self.config.scvx, max_iterations=1))
        self.generator.sample(1, sampler=self.config.sampler, steps=2, seed=0)

    def check_state(self, state):
        """Reasons ``state (14,)`` cannot be planned from (empty list: fine)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (L.STATE_DIM,):
            return [f"state must have {L.STATE_DIM} entries, got shape {state.shape}"]
        if not np.all(np.isfinite(state)):
            return ["state has non-finite entries"]
        problems = []
        if abs(np.linalg.norm(state[L.Q]) - 1.0) > 1e-6:
            problems.append(f"attitude quaternion norm {np.linalg.norm(state[L.Q]):.6g} is not 1")
        m_dry = self.config.vehicle.get("m_dry", Problem.m_dry)
        if state[L.M] <= m_dry:
            problems.append(f"mass {state[L.M]:.6g} is not above the dry mass {m_dry:.6g}")
        if state[2] <= 0.0:
            problems.append(f"altitude {state[2]:.6g} is not above the ground")
        return problems

    def out_of_range(self, state):
        """Names of the state quantities outside the (widened) training range, with their values."""
        values = state_quantities(state)
        return [f"{name} = {values[name]:.3g} not in [{low:.3g}, {high:.3g}]"
                for name, (low, high) in self.training_ranges.items() if not low <= values[name] <= high]

    def plan(self, state, risk_map, seed=None):
        """A :class:`Plan` from ``state (14,)`` over ``risk_map``; never raises on bad input."""
        start = time.perf_counter()
        deadline = start + self.config.deadline_s
        problems = self.check_state(state)
        if problems:
            return Plan(PlanStatus.INVALID_INPUT, "; ".join(problems))
        state = np.asarray(state, dtype=float)
        outside = self.out_of_range(state)
        note = ""
        if outside:
            note = "state outside the model's training range (" + "; ".join(outside) + ")"
            if self.config.out_of_range == "reject":
                return Plan(PlanStatus.INVALID_INPUT, note)
            plan = Plan(PlanStatus.FAILED, "")
        else:
            try:
                plan = self._sample_and_rank(state, risk_map, deadline, self.config.seed if seed is None else seed)
            except PlanningTimeout:
                return Plan(PlanStatus.TIMEOUT, f"deadline {self.config.deadline_s:g} s passed while sampling",
                            time_sampling=time.perf_counter() - start)
            self._refine(plan, state, risk_map, deadline)
        if not plan.status.accepted and plan.status != PlanStatus.TIMEOUT and self.config.cold_start:
            self._cold_start(plan, state, risk_map, deadline)
        if note:
            plan.message = f"{plan.message}; {note}" if plan.message else note
        return plan

    # --- steps --------------------------------------------------------------------------------

    def _sample_and_rank(self, state, risk_map, deadline, seed):
        config = self.config

        def check_deadline(t, x):
            if time.perf_counter() > deadline:
                raise PlanningTimeout

        t0 = time.perf_counter()
        inpainting = Inpainting.initial_state(state).merged(touchdown_inpainting(config.problem_for(state, (0, 0))))
        sampler = ComposedSampler(self.generator, config.composition, glideslope_deg=config.glideslope_deg,
                                  risk_map=risk_map, inpainting=inpainting)
        candidates = sampler.sample(config.candidates, sampler=config.sampler, steps=config.steps, seed=seed,
                                    callback=check_deadline)
        t1 = time.perf_counter()
        sites = candidates[:, -1, 0:2]
        finite = np.all(np.isfinite(sites), axis=1)
        risks = np.ones(len(candidates))   # a diverged sample's site counts as an obstacle
        risks[finite] = risk_map.lookup(sites[finite])
        scores = self.scores(candidates, risks)
        t2 = time.perf_counter()
        return Plan(PlanStatus.FAILED, "", candidates=candidates, candidate_risks=risks, scores=scores,
                    time_sampling=t1 - t0, time_ranking=t2 - t1)

    def scores(self, candidates, risks):
        """Ranking score ``(N,)`` of ``candidates (N, K, 17)`` with site risks ``(N,)``: lower is better.

        Inadmissible sites add 10⁶: risk above the threshold, outside the landing box, non-finite,
        or (with a glideslope) so far that the start is outside the site's cone — SCvx would be
        infeasible at node 0.
        """
        config = self.config
        fuel = candidates[:, 0, L.M] - candidates[:, -1, L.M]
        defect = translational_defect(candidates)
        score = config.risk_weight * risks + config.fuel_weight * fuel + config.defect_weight * defect
        box = config.landing_box
        site = candidates[:, -1, 0:2]
        inside = (site[:, 0] >= box[0]) & (site[:, 0] <= box[1]) & (site[:, 1] >= box[2]) & (site[:, 1] <= box[3])
        admissible = inside & (risks <= config.risk_threshold) & np.isfinite(score)
        if config.glideslope_deg is not None:
            start = candidates[:, 0, L.R]
            reach = math.tan(math.radians(config.glideslope_deg)) * np.linalg.norm(site - start[:, 0:2], axis=1)
            admissible &= reach <= CONE_MARGIN * start[:, 2]
        return np.where(admissible, score, 1e6 + np.nan_to_num(score, nan=1e6, posinf=1e6))

    def _refine(self, plan, state, risk_map, deadline):
        """Refine candidates in score order until one is accepted, the budget or the deadline ends."""
        t0 = time.perf_counter()
        last_duration = 0.0
        rejections = []
        for index in np.argsort(plan.scores, kind="stable")[:self.config.max_refinements]:
            if plan.scores[index] >= 1e6:
                rejections.append("no remaining candidate has an admissible landing site")
                break
            reserve = COLD_START_RESERVE_S if self.config.cold_start else 0.0
            if time.perf_counter() + last_duration + reserve > deadline:
                if not self.config.cold_start:
                    plan.status = PlanStatus.TIMEOUT
                rejections.insert(0, f"deadline {self.config.deadline_s:g} s: no refinement accepted in time")
                break
            begin = time.perf_counter()
            candidate = plan.candidates[index]
            attempt = self._attempt(state, candidate[-1, 0:2], risk_map, candidate)
            last_duration = time.perf_counter() - begin
            plan.refinements += 1
            if attempt.rejection is None:
                self._accept(plan, attempt, PlanStatus.OK, int(index))
                break
            rejections.append(f"candidate {index}: {attempt.rejection}")
        if not plan.status.accepted:
            plan.message = "; ".join(rejections) or "no candidates"
        plan.time_refining += time.perf_counter() - t0

    def _cold_start(self, plan, state, risk_map, deadline):
        t0 = time.perf_counter()
        problem = self.config.problem_for(state, (0.0, 0.0))
        site = fallback_site(risk_map, problem, self.config.risk_threshold)
        if site is None:
            reason = f"no cell with risk <= {self.config.risk_threshold:g} inside the glideslope cone"
        elif time.perf_counter() > deadline:
            plan.status, reason = PlanStatus.TIMEOUT, f"deadline {self.config.deadline_s:g} s passed before cold start"
        else:
            attempt = self._attempt(state, site, risk_map, None)
            plan.refinements += 1
            reason = attempt.rejection
            if reason is None:
                self._accept(plan, attempt, PlanStatus.OK_COLD_START, -1, keep_message=True)
        if reason is not None:
            plan.message = f"{plan.message}; cold start: {reason}" if plan.message else f"cold start: {reason}"
        plan.time_refining += time.perf_counter() - t0

    def _attempt(self, state, site, risk_map, guess):
        """SCvx from ``guess`` (None: cold) to ``site``, then the acceptance checks."""
        config = self.config
        box = config.landing_box
        site = np.array([np.clip(site[0], box[0], box[1]), np.clip(site[1], box[2], box[3])])
        problem = config.problem_for(state, site)
        risk = float(risk_map.lookup(site))
        t_f_guess = None if guess is None else estimate_t_f(guess)
        try:
            solution = solve(problem, initial_guess=guess, t_f_guess=t_f_guess, settings=config.scvx)
        except (ValueError, ArithmeticError) as exc:
            return _Attempt(None, site, risk, math.nan, f"SCvx failed: {exc}")
        if not solution.converged:
            return _Attempt(solution, site, risk, math.nan, f"SCvx did not converge ({solution.reason})")
        violations = constraint_violations(problem, solution.trajectory)
        worst = max(violations, key=violations.get)
        if violations[worst] > config.constraint_tolerance:
            return _Attempt(solution, site, risk, math.nan, f"constraint {worst} violated by {violations[worst]:.3g}")
        try:
            error = final_error(problem, solution.trajectory, solution.t_f)
        except RuntimeError as exc:
            return _Attempt(solution, site, risk, math.nan, str(exc))
        if not error <= config.propagation_tolerance:
            return _Attempt(solution, site, risk, error, f"nonlinear propagation misses by {error:.3g}")
        if risk > config.risk_threshold:
            return _Attempt(solution, site, risk, error, f"landing risk {risk:.3g} above {config.risk_threshold:g}")
        return _Attempt(solution, site, risk, error, None)

    @staticmethod
    def _accept(plan, attempt, status, selected, keep_message=False):
        solution = attempt.solution
        plan.status, plan.selected = status, selected
        plan.message = plan.message if keep_message else ""
        plan.trajectory, plan.t_f = solution.trajectory, solution.t_f
        plan.landing_site, plan.landing_risk = attempt.site, attempt.risk
        plan.scvx_iterations = solution.iterations
        last = solution.history[-1] if solution.history else {}
        plan.virtual_control_norm = float(last.get("virtual_control", math.nan))
        plan.propagation_error = attempt.propagation_error


def touchdown_inpainting(problem, horizon=20):
    """The last node's altitude, velocity, attitude and rate fixed to touchdown (site x, y free)."""
    final = problem.final_state()
    return Inpainting.from_entries([{"node": horizon - 1, "channel": c, "value": float(final[c])}
                                    for c in range(2, 13)], horizon)


def translational_defect(trajectories):
    """Max translational dynamics defect per trajectory, ``(N, K, 17) -> (N,)`` (vectorized, cheap).

    With ``Δt = t̂_f / (K − 1)`` from :func:`scvx.estimate_t_f`, the trapezoidal residuals
    ``r_{k+1} − r_k − Δt (v_k + v_{k+1}) / 2`` and ``v_{k+1} − v_k − Δt (a_k + a_{k+1}) / 2`` with
    ``a = R(q) T_B / m + g`` (g = −e_z); the larger max-norm of the two. NaN where t̂_f ≤ 0.
    """
    z = np.asarray(trajectories, dtype=float)
    dt = np.array([estimate_t_f(traj) for traj in z]) / (z.shape[1] - 1)
    r, v, q, m, thrust = z[..., L.R], z[..., L.V], z[..., L.Q], z[..., L.M], z[..., L.T]
    accel = np.einsum("nkij,nkj->nki", to_dcm(q / np.linalg.norm(q, axis=-1, keepdims=True)), thrust)
    accel = accel / m[..., None] + np.array([0.0, 0.0, -1.0])
    dt_ = dt[:, None, None]
    position = r[:, 1:] - r[:, :-1] - dt_ * 0.5 * (v[:, 1:] + v[:, :-1])
    velocity = v[:, 1:] - v[:, :-1] - dt_ * 0.5 * (accel[:, 1:] + accel[:, :-1])
    defect = np.maximum(np.abs(position).max(axis=(1, 2)), np.abs(velocity).max(axis=(1, 2)))
    return np.where(dt > 0, defect, np.nan)


def fallback_site(risk_map, problem, threshold):
    """The cell center with risk ≤ ``threshold`` nearest to the ground point below the lander, inside
    the landing box and (if the problem has one) its glideslope cone; ``(2,)`` or None."""
    xs, ys = risk_map.cell_centers()
    x, y = np.meshgrid(xs, ys)
    x_min, x_max, y_min, y_max = problem.landing_box
    ok = (risk_map.risk <= threshold) & (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)
    distance = np.hypot(x - problem.r0[0], y - problem.r0[1])
    if problem.tan_glideslope is not None:
        ok &= problem.tan_glideslope * distance <= CONE_MARGIN * problem.r0[2]
    if not ok.any():
        return None
    index = np.argmin(np.where(ok, distance, np.inf))
    return np.array([x.flat[index], y.flat[index]])


def state_quantities(state):
    """The Table 2 quantities of ``state (14,)``: position, velocity, pitch/roll (deg),
    body rates (deg per unit time) and mass, keyed as :class:`~sampling.ProblemDistribution`."""
    roll, pitch, _ = to_euler_deg(state[L.Q])
    names = ("r_x0", "r_y0", "r_z0", "v_x0", "v_y0", "v_z0")
    values = dict(zip(names, (float(s) for s in state[:6])))
    values.update(pitch0_deg=pitch, roll0_deg=roll, w_x0_deg_s=math.degrees(state[10]),
                  w_y0_deg_s=math.degrees(state[11]), m_wet=float(state[L.M]))
    return values


def training_ranges(distribution, margin):
    """``{name: (low, high)}`` of the state quantities in ``distribution``, each widened by
    ``margin`` times its width on both sides."""
    names = ("r_x0", "r_y0", "r_z0", "v_x0", "v_y0", "v_z0", "pitch0_deg", "roll0_deg", "w_x0_deg_s",
             "w_y0_deg_s", "m_wet")
    out = {}
    for name in names:
        low, high = getattr(distribution, name)
        pad = margin * (high - low)
        out[name] = (low - pad, high + pad)
    return out

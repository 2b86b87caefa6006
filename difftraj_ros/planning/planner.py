"""The landing planner used by the ROS node: named steps over one request, each returning a value.

One call of :meth:`Planner.plan` turns a lander state ``(14,)`` (layout of :mod:`difftraj_ros.core.layout`) and a
:class:`~difftraj_ros.core.risk_map.RiskMap` into a :class:`Plan`. The inputs are checked once and
become a :class:`PlanRequest` (the state, the map, the problem built once, the stop function); then the
site selection named by ``site_selection`` (:mod:`~difftraj_ros.planning.strategies`) plans. With
``composition`` (the default, the paper's Algorithm 1 and its refinement):

1. **Sample** ``candidates`` trajectories with the site hidden, conditioned on the state and vehicle, node 0
   and the touchdown inpainted, the glideslope and the risk map composed by negation
   (:class:`~difftraj_ros.composition.composed.ComposedSampler`). The planner's model learned the
   free-site optimum of each state (``difftraj dataset --free-site``), so a sample predicts the divert,
   its site and its trajectory, and the risk negation moves it off risky terrain;
2. **Rank** them (:func:`~difftraj_ros.planning.ranking.candidate_costs`): the risk is a constraint, the
   predicted t_f (or fuel) the cost;
3. **Refine** the best warm with its site free inside the safe box around it
   (:func:`~difftraj_ros.planning.sites.safe_box`, up to ``site_box_width`` wide), the next ones if it is
   not accepted (``max_refinements`` in all);
4. if none is accepted, the no-model plan (``divert`` below) joins, so the plan is never worse than the
   planner without a model.

With ``site_selection: divert`` (the no-model plan):

1. **Divert**: an SCvx solve with the landing site free inside the landing box, the cheapest landing
   for this state (:func:`~difftraj_ros.planning.attempt.solve_and_check`). Accepted when its site is
   admissible (risk at most ``risk_threshold``).
2. **Targets**: otherwise the admissible cells nearest to the divert's site, each with a safe box
   that extends from it away from the divert site (:mod:`~difftraj_ros.planning.sites`), refined with
   the site free inside the box, warm-started (``warm_start``) from the divert solution, from the best
   of ``candidates`` diffusion samples conditioned on the state, vehicle and the cell (node 0 and
   touchdown inpainted, the glideslope composed by negation), or cold.

**Replanning.** ``plan(..., previous=plan)`` with the last accepted plan: when the state lies near
it (:func:`~difftraj_ros.planning.replan.locate`, within ``replan_tolerance``), the rest of it
(shifted in time: from the nearest time on, re-interpolated onto K nodes, t_f less the time flown)
is the start. With ``divert`` a **replan** solve comes first: the previous plan's problem again (its
landing site region: the landing box for a divert, a target's box, a cold start's site) from that
guess, or, with ``warm_start: diffusion``, from the best of ``candidates`` samples whose reverse
process starts from the previous plan noised to the level of the last ``replan_steps`` steps;
accepted, it is the plan (stage ``replan``), else the plan is made fresh. With ``composition``
the candidates are sampled that way (a state outside the training range, where nothing is sampled,
gets the no-model plan, whose first step is the SCvx replan). A state far from the previous plan (or a
plan nearly flown) is planned fresh: :attr:`Plan.replan` says which, and why.

Either way, if nothing is accepted, a **cold start** to the admissible cell nearest to the ground point
below the lander, then failure. A deadline bounds the call: it is checked at every sampling step and
before every SCvx iteration (``TIMEOUT``); before each refinement the planner also checks that the
previous one's duration, plus a reserve for the cold start, still fits. A caller's ``should_stop()`` is
checked at the same points (``CANCELED``); ``progress(Progress)`` reports each stage. Terrain off the
risk map is unknown and never a landing site. No ROS import: :mod:`difftraj_ros.ros.planner_node` adapts
messages.
"""

import dataclasses
import enum
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.composition.projection import DenoisedProjection
from difftraj_ros.core import layout as L
from difftraj_ros.core.timeline import remaining
from difftraj_ros.planning.attempt import solve_and_check
from difftraj_ros.planning.config import COLD_START_RESERVE_S, FAILED_SITE_RADIUS, PlannerConfig
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.planning.ranking import (
    INADMISSIBLE,
    candidate_costs,
    condition_quantities,
    model_ranges,
    reachable_cells,
    state_quantities,
    touchdown_inpainting,
    training_ranges,
)
from difftraj_ros.planning.reachability import Reachability, grid_near
from difftraj_ros.planning.replan import locate
from difftraj_ros.planning.retrieval import TrajectoryLibrary
from difftraj_ros.planning.sites import safe_box, targets
from difftraj_ros.planning.strategies import SITE_SELECTIONS, WARM_STARTS
from difftraj_ros.planning.warm_start import boundary_inpainting, problem_condition
from difftraj_ros.scvx.solver import estimate_t_f, solve
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.problem import Problem

COLD_START_CELLS = 5   # admissible cells nearest below the lander the cold start screens for reachability


class PlanStatus(enum.IntEnum):
    """Outcome of a plan; the values are ``difftraj_msgs/Trajectory``'s ``STATUS_*`` constants.
    ``OK``: from the divert, a target or a candidate; ``OK_COLD_START``: from the final cold start."""

    OK = 0
    OK_COLD_START = 1
    CANDIDATE = 2
    FAILED = 10
    TIMEOUT = 11
    INVALID_INPUT = 12
    STALE_INPUT = 13
    NO_INPUT = 14
    CANCELED = 15

    @property
    def accepted(self):
        return self in (PlanStatus.OK, PlanStatus.OK_COLD_START)


@dataclass
class Plan:
    """What :meth:`Planner.plan` returns.

    ``trajectory (K, 17)`` and ``t_f`` are set only when ``status.accepted``. ``candidates
    (N, K, 17)``, ``candidate_risks (N,)`` and ``scores (N,)`` are the diffusion samples of the plan
    (the last target's warm-start samples, or the composition's candidates; empty when none were
    drawn); ``selected`` indexes the candidate the accepted plan was refined from (−1: none).
    ``stage`` names the step that produced the plan (``replan``, ``divert``, ``target``, ``candidate``,
    ``cold start``; '' when none did). ``refinements`` counts SCvx solves and ``iterations_total``
    their iterations (``scvx_iterations``: the accepted solve's). ``site_region`` is the landing-site
    region of the accepted solve's problem, ``(x_min, x_max, y_min, y_max)`` (a fixed site:
    ``(x, x, y, y)``). ``replan``: '' without a previous plan, else whether the plan started from it
    (``from the previous plan (t = τ of t_f, offset d)``) or was made fresh and why. Times are wall seconds.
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
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, L.HORIZON, L.CHANNELS)))
    candidate_risks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    selected: int = -1
    refinements: int = 0
    iterations_total: int = 0
    stage: str = ""
    site_region: tuple = ()
    replan: str = ""
    time_sampling: float = 0.0
    time_ranking: float = 0.0
    time_refining: float = 0.0

    @property
    def fuel(self):
        return math.nan if self.trajectory is None else float(self.trajectory[0, L.M] - self.trajectory[-1, L.M])


@dataclass(frozen=True)
class Progress:
    """What :meth:`Planner.plan` reports to its ``progress`` callback.

    ``stage``: ``replan``, ``divert``, ``sampling``, ``ranking``, ``refining`` or ``cold start``; ``step``/``steps``:
    the sampling step or refinement (1-based) and how many there are at most; ``elapsed_s``: wall
    seconds since the plan started; ``best_candidate``/``best_score``: the best-ranked admissible
    candidate so far (−1 / NaN: none yet).
    """

    stage: str
    step: int
    steps: int
    elapsed_s: float
    best_candidate: int = -1
    best_score: float = math.nan


class Stop:
    """The deadline and the caller's stop request of one plan, checked together."""

    def __init__(self, deadline, should_stop):
        self.deadline, self.should_stop = deadline, should_stop

    def canceled(self):
        return self.should_stop is not None and bool(self.should_stop())

    def expired(self):
        return time.perf_counter() > self.deadline

    def __call__(self):
        """True when the plan must end now (SCvx's and the sampler's ``should_stop``)."""
        return self.expired() or self.canceled()

    def status(self):
        return PlanStatus.CANCELED if self.canceled() else PlanStatus.TIMEOUT


class Reporter:
    """Sends :class:`Progress` to a plan's ``progress`` callback (None: nowhere)."""

    def __init__(self, start, progress):
        self.start, self.progress = start, progress
        self.best = (-1, math.nan)

    def __call__(self, stage, step, steps):
        if self.progress is not None:
            self.progress(Progress(stage, step, steps, time.perf_counter() - self.start, *self.best))


@dataclass(frozen=True)
class Previous:
    """The rest of the previous plan from the current state on: ``trajectory (K, 17)`` over ``t_f``,
    and the ``region`` of landing sites its problem allowed (``Plan.site_region``)."""

    trajectory: np.ndarray
    t_f: float
    region: tuple

    @property
    def site(self):
        return self.trajectory[-1, L.R_XY]


@dataclass(frozen=True)
class PlanRequest:
    """One plan's checked inputs: ``state (14,)``, the map, the fixed-site ``problem`` from the state
    with the configured vehicle (site (0, 0): callers replace the site), the seed, the stop function,
    the progress reporter, the deadline budget (s) and the :class:`Previous` plan to start from (None: fresh)."""

    state: np.ndarray
    risk_map: object
    problem: Problem
    seed: int
    stop: Stop
    report: Reporter
    deadline_s: float
    previous: Optional[Previous] = None

    def at(self, site):
        """The problem with the landing site fixed at ``site (2,)``."""
        return self.problem.replace(landing_site=tuple(float(s) for s in site))

    def within(self, box):
        """The problem with the site free inside ``box`` (``x_min, x_max, y_min, y_max``)."""
        return self.problem.replace(landing_site=None, landing_box=tuple(box))

    def in_region(self, region):
        """The problem of a ``site_region``: the site fixed where the region is a point, else free inside it."""
        x_min, x_max, y_min, y_max = region
        return self.at((x_min, y_min)) if x_min == x_max and y_min == y_max else self.within(region)


class Trail:
    """What the steps of one plan leave behind: rejections, solves, samples and times."""

    def __init__(self):
        self.rejections, self.refinements, self.last_duration = [], 0, 0.0
        self.iterations, self.replan = 0, ""
        self.samples = np.zeros((0, L.HORIZON, L.CHANNELS))
        self.sample_risks, self.scores = np.zeros(0), np.zeros(0)
        self.time_sampling = self.time_ranking = self.time_refining = 0.0

    def plan(self, status, message, attempt=None, stage="", selected=-1):
        plan = Plan(status, message, candidates=self.samples, candidate_risks=self.sample_risks, scores=self.scores,
                    selected=selected, refinements=self.refinements, iterations_total=self.iterations,
                    stage=stage if attempt else "", replan=self.replan, time_sampling=self.time_sampling,
                    time_ranking=self.time_ranking, time_refining=self.time_refining)
        if attempt is not None:
            solution = attempt.solution
            plan.trajectory, plan.t_f, plan.site_region = solution.trajectory, solution.t_f, attempt.region
            plan.landing_site, plan.landing_risk = attempt.site, attempt.risk
            plan.scvx_iterations = solution.iterations
            last = solution.history[-1] if solution.history else {}
            plan.virtual_control_norm = float(last.get("virtual_control", math.nan))
            plan.propagation_error = attempt.propagation_error
        return plan


def timed_solve(request, trail, config, problem, guess=None, t_f_guess=None):
    """One SCvx solve with the acceptance checks (:func:`solve_and_check`), counted and timed in ``trail``."""
    begin = time.perf_counter()
    attempt = solve_and_check(problem, request.risk_map, config, request.stop, guess, t_f_guess)
    trail.last_duration = time.perf_counter() - begin
    trail.time_refining += trail.last_duration
    trail.refinements += 1
    trail.iterations += attempt.solution.iterations if attempt.solution is not None else 0
    return attempt


def ensemble_mean(samples):
    """The mean ``(K, 17)`` of ``samples (N, K, 17)``, quaternions renormalized: the estimate of the optimum
    that averages the model's per-sample errors out; entries equal in every sample (the inpainted ones)
    stay exact. Measured with the bundled planner model (16 requests, 16 samples, 4 steps): its site lies
    0.13 from the free-site optimum (median) where the sample of least predicted t_f lies 0.33 away, and a
    warm solve from it in a 1 m box takes a median 4 SCvx iterations instead of 5 (docs/measurements.md)."""
    mean = np.where(np.all(samples == samples[0], axis=0), samples[0], np.mean(samples, axis=0))
    mean[:, L.Q] /= np.maximum(np.linalg.norm(mean[:, L.Q], axis=1, keepdims=True), 1e-9)
    return mean


class Planner:
    """Plans landings with a :class:`~difftraj_ros.diffusion.pipeline.TrajectoryPipeline` and a
    :class:`~difftraj_ros.planning.config.PlannerConfig`."""

    def __init__(self, pipeline, config=None, library=None):
        self.pipeline = pipeline
        self.config = config or PlannerConfig()
        self._library = library   # the retrieval selection's TrajectoryLibrary (None: the bundled one, on first use)
        self.horizon = pipeline.horizon
        self.training_ranges = model_ranges(pipeline.condition_scaler, self.config.range_margin) \
            or training_ranges(ProblemDistribution(), self.config.range_margin)

    def warm_up(self):
        """Build the SCvx sub-problems (once per thread) and run the sampler once."""
        problem = self.config.problem_for(Problem().x0, (0.0, 0.0), self.horizon)
        once = dataclasses.replace(self.config.scvx, max_iterations=1)
        for structure in (problem, problem.replace(landing_site=None)):
            solve(structure, settings=once)
        ComposedSampler(self.pipeline).sample(1, sampler=self.config.sampler, steps=2, seed=0)

    # --- input checks -------------------------------------------------------------------------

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
        if state[L.R_Z] <= 0.0:
            problems.append(f"altitude {state[L.R_Z]:.6g} is not above the ground")
        return problems

    def out_of_range(self, state):
        """Names of the state quantities outside the (widened) training range, with their values: the
        model's own (its training conditions' state entries) where its file records them, else Table 2's."""
        values = state_quantities(state) | condition_quantities(state)
        return [f"{name} = {values[name]:.3g} not in [{low:.3g}, {high:.3g}]"
                for name, (low, high) in self.training_ranges.items() if not low <= values[name] <= high]

    def uncovered(self, problem, risk_map):
        """Why ``risk_map`` holds no landing site reachable in ``problem`` (None: it does): no mapped
        cell lies in the landing box and, with a glideslope, under the start's cone."""
        cells, ok = reachable_cells(risk_map, problem)
        if ok.any():
            return None
        x_min, x_max, y_min, y_max = risk_map.extent
        mapped = f"risk map [{x_min:.4g}, {x_max:.4g}] x [{y_min:.4g}, {y_max:.4g}] m"
        box = self.config.landing_box
        if self.config.glideslope_deg and problem.box.contains(cells).any():   # the map covers the box: the cone
            x, y, altitude = (float(c) for c in problem.r0)
            radius = altitude / math.tan(math.radians(self.config.glideslope_deg))
            return (f"no cell centre of the {mapped} in the landing box lies under the {self.config.glideslope_deg:g} "
                    f"deg glideslope from the state: at altitude {altitude:.3g} a site must lie within about "
                    f"{radius:.3g} m of ({x:.3g}, {y:.3g})")
        return (f"{mapped} does not cover the reachable landing area (landing box [{box.x_min:g}, {box.x_max:g}] x "
                f"[{box.y_min:g}, {box.y_max:g}])")

    # --- the plan -----------------------------------------------------------------------------

    def plan(self, state, risk_map, seed=None, deadline_s=None, should_stop=None, progress=None, previous=None):
        """A :class:`Plan` from ``state (14,)`` over ``risk_map``; never raises on bad input.

        ``deadline_s``: wall-clock budget (s; None: ``config.deadline_s``); ``should_stop()``: asked
        at every sampling step and SCvx iteration, true ends the plan ``CANCELED``;
        ``progress(Progress)``: called at each stage; ``previous``: the last accepted :class:`Plan`
        (None: plan fresh), used only when ``state`` lies near it (module docstring).
        """
        start = time.perf_counter()
        config = self.config
        deadline_s = config.deadline_s if deadline_s is None else float(deadline_s)
        problems = self.check_state(state)
        if problems:
            return Plan(PlanStatus.INVALID_INPUT, "; ".join(problems))
        state = np.asarray(state, dtype=float)
        problem = config.problem_for(state, (0.0, 0.0), self.horizon)
        uncovered = self.uncovered(problem, risk_map)
        if uncovered:
            return Plan(PlanStatus.FAILED, uncovered)
        outside = self.out_of_range(state) if config.uses_model else []   # no model, no training range
        note = "state outside the model's training range (" + "; ".join(outside) + ")" if outside else ""
        if outside and config.out_of_range == "reject":
            return Plan(PlanStatus.INVALID_INPUT, note)
        trail = Trail()
        request = PlanRequest(state, risk_map, problem, config.seed if seed is None else int(seed),
                              Stop(start + deadline_s, should_stop), Reporter(start, progress), deadline_s,
                              self._previous(previous, state, risk_map, trail))
        plan = SITE_SELECTIONS[config.site_selection].plan(self, request, trail, use_model=not outside)
        if plan is None and config.cold_start:
            plan = self._cold_start(request, trail)
        if plan is None:
            plan = trail.plan(PlanStatus.FAILED, "; ".join(trail.rejections) or "no candidates")
        if note:
            plan.message = f"{plan.message}; {note}" if plan.message else note
        return plan

    def _previous(self, previous, state, risk_map, trail):
        """The :class:`Previous` rest of the plan ``previous`` when ``state`` lies near it and its site is
        still admissible on ``risk_map``, else None; ``trail.replan`` says which."""
        if previous is None:
            return None
        tolerance = self.config.replan_tolerance
        if not previous.status.accepted or previous.trajectory is None:
            trail.replan = "fresh: the previous plan was not accepted"
        elif tolerance <= 0.0:
            trail.replan = "fresh: replanning from the previous plan is off (replan_tolerance 0)"
        elif not risk_map.contains(previous.trajectory[-1, L.R_XY]) or \
                risk_map.lookup(previous.trajectory[-1, L.R_XY]) > self.config.risk_threshold:
            trail.replan = "fresh: the previous plan's landing site is off the map or no longer admissible"
        else:
            location = locate(previous.trajectory, previous.t_f, state, tolerance)
            trail.replan = location.describe(tolerance)
            if location.near:
                guess, t_f = remaining(previous.trajectory, previous.t_f, location.elapsed, self.horizon)
                site = previous.trajectory[-1, L.R_XY]
                region = previous.site_region or (site[0], site[0], site[1], site[1])
                return Previous(guess, t_f, tuple(float(b) for b in region))
        return None

    # --- steps --------------------------------------------------------------------------------

    def _solve(self, request, trail, problem, guess=None, t_f_guess=None):
        return timed_solve(request, trail, self.config, problem, guess, t_f_guess)

    def _stopped(self, request, trail, where):
        status = request.stop.status()
        reason = "canceled" if status == PlanStatus.CANCELED else f"deadline {request.deadline_s:g} s passed"
        return trail.plan(status, f"{reason} while {where}")

    def _fits(self, request, trail):
        """Whether one more refinement like the last, plus the cold start's reserve, fits the deadline."""
        reserve = COLD_START_RESERVE_S if self.config.cold_start else 0.0
        return time.perf_counter() + trail.last_duration + reserve <= request.stop.deadline

    def _out_of_time(self, request, trail):
        """No refinement fits the deadline any more: a ``TIMEOUT`` plan, or None when the cold start may still try."""
        trail.rejections.insert(0, f"deadline {request.deadline_s:g} s: no refinement accepted in time")
        return None if self.config.cold_start else trail.plan(PlanStatus.TIMEOUT, "; ".join(trail.rejections))

    def _replan(self, request, trail, use_model):
        """The ``divert`` selection's replan: the previous plan's problem solved from its rest (or, with
        ``warm_start: diffusion``, from samples started at it); None when not accepted (plan fresh)."""
        previous = request.previous
        guess, t_f_guess, selected = previous.trajectory, previous.t_f, -1
        if self.config.warm_start == "diffusion" and use_model:
            sampled, selected = self.diffusion_guess(request, trail, previous.site, init=previous.trajectory)
            if request.stop():
                return self._stopped(request, trail, "sampling")
            if sampled is not None:
                guess, t_f_guess = sampled, estimate_t_f(sampled)
        request.report("replan", 1, 1)
        attempt = self._solve(request, trail, request.in_region(previous.region), guess, t_f_guess)
        if attempt.stopped:
            return self._stopped(request, trail, "replanning")
        if attempt.accepted:
            return trail.plan(PlanStatus.OK, "", attempt, stage="replan", selected=selected)
        trail.rejections.append(f"replan: {attempt.rejection}")
        trail.replan += "; not accepted: planned fresh"
        return None

    def divert_and_targets(self, request, trail, use_model):
        """Steps 1–2 of the ``divert`` selection (after a replan, when there is a previous plan); None
        when nothing was accepted (cold start next)."""
        config = self.config
        if request.previous is not None:
            plan = self._replan(request, trail, use_model)
            if plan is not None:
                return plan
        request.report("divert", 1, 1)
        divert = self._solve(request, trail, request.within(tuple(config.landing_box)))
        if divert.stopped:
            return self._stopped(request, trail, "diverting")
        if divert.accepted:
            return trail.plan(PlanStatus.OK, "", divert, stage="divert")
        trail.rejections.append(f"divert: {divert.rejection}")
        preferred = divert.site if np.all(np.isfinite(divert.site)) else request.state[L.R_XY]
        chosen = targets(request.risk_map, request.problem, config.risk_threshold, preferred,
                         config.target_width, config.max_refinements, FAILED_SITE_RADIUS)
        if not chosen:
            trail.rejections.append(f"no admissible landing site (risk <= {config.risk_threshold:g})")
        reach = Reachability(request.problem, t_f_grid=grid_near(divert.solution.t_f if divert.converged else None))
        for number, target in enumerate(chosen, start=1):
            if config.reachability and not self._reachable(trail, reach, target.anchor):
                trail.rejections.append(f"target {np.round(target.anchor, 2).tolist()}: unreachable (3-DoF)")
                continue
            if not self._fits(request, trail):
                return self._out_of_time(request, trail)
            guess, selected = WARM_STARTS[config.warm_start].guess(self, request, trail, target.anchor, divert,
                                                                   use_model)
            if request.stop():
                return self._stopped(request, trail, "sampling")
            request.report("refining", number, len(chosen))
            problem = request.at(target.anchor) if target.fixed else request.within(target.box)
            attempt = self._solve(request, trail, problem, guess, estimate_t_f(guess) if guess is not None else None)
            if attempt.stopped:
                return self._stopped(request, trail, "refining")
            if attempt.accepted:
                return trail.plan(PlanStatus.OK, "", attempt, stage="target", selected=selected)
            trail.rejections.append(f"target {np.round(target.anchor, 2).tolist()}: {attempt.rejection}")
        return None

    @staticmethod
    def _reachable(trail, reach, site):
        """The 3-DoF reachability verdict on ``site (2,)`` (:mod:`~difftraj_ros.planning.reachability`), timed."""
        begin = time.perf_counter()
        verdict = reach.reachable(site)
        trail.time_ranking += time.perf_counter() - begin
        return verdict

    def diffusion_guess(self, request, trail, site, init=None):
        """``(guess (K, 17) or None, selected sample)``: the best by defect of ``candidates`` samples
        conditioned on the state, vehicle and ``site (2,)``, node 0 and touchdown inpainted; from
        ``init (K, 17)`` noised (the last ``replan_steps`` steps) when given, else from noise."""
        samples = self._site_given_samples(request, trail, site, init)
        if samples is None:
            return None, -1
        trail.samples = samples
        trail.sample_risks = request.risk_map.lookup(samples[:, -1, L.R_XY])
        trail.scores = translational_defect(samples, request.problem.g)
        best = int(np.argmin(np.where(np.isfinite(trail.scores), trail.scores, np.inf)))   # closest to feasible
        return samples[best], best

    def _sample(self, request, trail, inpainting, condition, use_site, risk_map, init=None):
        """Composed diffusion samples ``(candidates, K, 17)``; None when the plan was stopped. With
        ``init (K, 17)`` the reverse process runs its last ``replan_steps`` (at most ``steps``) steps
        from ``init`` noised."""
        config = self.config
        skip = 0 if init is None else config.steps - min(config.replan_steps, config.steps)
        count = config.steps - skip
        visited = iter(range(1, count + 2))

        def each_step(t, x):
            if t >= 0:
                request.report("sampling", min(next(visited), count), count)

        begin = time.perf_counter()
        projection = None
        if config.projection:   # the denoised estimate projected onto the glideslope, thrust bounds and box
            p = request.problem
            projection = DenoisedProjection(self.pipeline, config.glideslope_deg, (p.T_min, p.T_max),
                                            site=not use_site and config.glideslope_deg is not None,
                                            landing_box=tuple(config.landing_box))
        sampler = ComposedSampler(self.pipeline, config.composition,
                                  glideslope_deg=None if projection else config.glideslope_deg,
                                  risk_map=risk_map, inpainting=inpainting, projection=projection)
        samples = sampler.sample(config.candidates, sampler=config.sampler, steps=config.steps, seed=request.seed,
                                 callback=each_step, condition=condition, use_site=use_site, should_stop=request.stop,
                                 init=init, skip=skip)
        trail.time_sampling += time.perf_counter() - begin
        return samples

    def compose_and_refine(self, request, trail):
        """The ``composition`` selection (module docstring): sample with the site hidden (from the previous
        plan noised, when replanning); refine the samples' mean, then the admissible samples in cost order,
        then the admissible cells nearest the mean's site from samples given each cell; then the no-model
        plan (``divert``)."""
        inpainting = Inpainting.initial_state(request.state, self.horizon).merged(
            touchdown_inpainting(request.problem, self.horizon))
        # A conditioned model sees this state and vehicle; the site stays hidden (the risk negation picks it).
        condition = problem_condition(self.pipeline, request.problem)
        init = request.previous.trajectory if request.previous is not None else None
        samples = self._sample(request, trail, inpainting, condition, use_site=False, risk_map=request.risk_map,
                               init=init)
        if samples is None:
            return self._stopped(request, trail, "sampling")
        request.report("ranking", 1, 1)
        begin = time.perf_counter()
        candidates = np.concatenate([samples, ensemble_mean(samples)[None]])
        self._rank(request, trail, candidates)
        mean = len(samples)
        order = [mean] + [int(i) for i in np.argsort(trail.scores[:mean], kind="stable")
                          if trail.scores[i] < INADMISSIBLE]
        trail.time_ranking = time.perf_counter() - begin
        request.report.best = (mean, float(trail.scores[mean]))

        config = self.config

        def site_given(target):   # the model's estimate of the optimum to the target's cell
            return lambda: self._site_given_mean(request, trail, target.anchor)

        def proposals():
            for index in order:   # a mean on risky ground goes to the nearest safe cell, from samples given it
                target = self._target(request, trail, index)
                if target is None:
                    continue
                admissible = trail.scores[index] < INADMISSIBLE
                yield index, target, (lambda i=index: candidates[i]) if admissible else site_given(target)
            nearest = targets(request.risk_map, request.problem, config.risk_threshold, candidates[mean, -1, L.R_XY],
                              config.site_box_width, config.max_refinements, FAILED_SITE_RADIUS)
            for target in nearest:   # the cells nearest the predicted divert site, as the baseline's
                yield mean, target, site_given(target)

        return self._refine_in_order(request, trail, proposals())

    def retrieve_and_refine(self, request, trail):
        """The ``retrieval`` selection (:mod:`~difftraj_ros.planning.retrieval`): the ``candidates`` library
        trajectories nearest in condition, refined nearest first as the composition refines its samples (one
        on risky ground in the box of the admissible cell nearest its site); then the no-model plan."""
        begin = time.perf_counter()
        if self._library is None:
            self._library = TrajectoryLibrary.from_file()
        candidates = self._library.nearest(request.problem, self.config.candidates)
        trail.time_sampling += time.perf_counter() - begin
        request.report("ranking", 1, 1)
        begin = time.perf_counter()
        self._rank(request, trail, candidates)
        trail.time_ranking = time.perf_counter() - begin
        placed = ((index, self._target(request, trail, index)) for index in range(len(candidates)))
        return self._refine_in_order(request, trail, ((index, target, lambda i=index: candidates[i])
                                                      for index, target in placed if target is not None))

    def _rank(self, request, trail, candidates):
        """The candidates, their site risks and costs (:func:`~difftraj_ros.planning.ranking.candidate_costs`)
        into ``trail``."""
        trail.samples = candidates
        trail.sample_risks, mapped = self._risks(request, candidates)
        trail.scores = candidate_costs(candidates, trail.sample_risks, self.config, mapped=mapped)

    def _target(self, request, trail, index):
        """Where candidate ``index`` is refined: the safe box centred near its site when that is admissible,
        else the box of the admissible cell nearest its site, extending away from it (None: no admissible cell)."""
        config, site = self.config, trail.samples[index, -1, L.R_XY]
        if trail.scores[index] < INADMISSIBLE:
            return safe_box(request.risk_map, request.problem, config.risk_threshold, site, config.site_box_width)
        if not np.all(np.isfinite(site)):
            return None
        nearest = targets(request.risk_map, request.problem, config.risk_threshold, site, config.site_box_width, 1,
                          0.0)
        return nearest[0] if nearest else None

    def _refine_in_order(self, request, trail, proposals):
        """Refine ``proposals``, ``(candidate index, target, guess())`` (at most ``max_refinements``), each
        warm from ``guess()`` with its site free in the target's box; one whose anchor lies near an anchor
        that failed is skipped (it poses nearly the same problem). The first accepted is the plan; then the
        no-model plan (``divert``). ``guess()`` returns None when the plan was stopped."""
        config = self.config
        failed = []
        for index, target, guess in proposals:
            if trail.refinements >= config.max_refinements:
                break
            if any(np.linalg.norm(target.anchor - site) < FAILED_SITE_RADIUS for site in failed):
                continue
            if not self._fits(request, trail):
                return self._out_of_time(request, trail)
            start = guess()
            if start is None:
                return self._stopped(request, trail, "sampling")
            request.report("refining", trail.refinements + 1, config.max_refinements)
            problem = request.at(target.anchor) if target.fixed else request.within(target.box)
            attempt = self._solve(request, trail, problem, start, estimate_t_f(start))
            if attempt.stopped:
                return self._stopped(request, trail, f"refining candidate {index}")
            if attempt.accepted:
                return trail.plan(PlanStatus.OK, "", attempt, stage="candidate", selected=int(index))
            trail.rejections.append(f"candidate {index} at {np.round(target.anchor, 2).tolist()}: {attempt.rejection}")
            failed.append(target.anchor)
        if not trail.refinements and not failed:
            trail.rejections.append(f"no admissible landing site (risk <= {config.risk_threshold:g})")
        return self.divert_and_targets(request, trail, use_model=False)

    def _site_given_samples(self, request, trail, site, init=None):
        """``candidates`` samples conditioned on the state, vehicle and ``site (2,)``, node 0 and the touchdown
        inpainted (from ``init`` noised, see :meth:`_sample`); None when the plan was stopped."""
        problem = request.at(site)
        return self._sample(request, trail, boundary_inpainting(problem, self.horizon),
                            problem_condition(self.pipeline, problem), use_site=True, risk_map=None, init=init)

    def _site_given_mean(self, request, trail, site):
        """The mean of the site-given samples (:meth:`_site_given_samples`): the model's estimate of the
        optimum to that site; None when the plan was stopped."""
        samples = self._site_given_samples(request, trail, site)
        return None if samples is None else ensemble_mean(samples)

    @staticmethod
    def _risks(request, candidates):
        """``(risks (N,), mapped (N,))`` of the candidates' sites; a diverged site counts as an obstacle."""
        sites = candidates[:, -1, L.R_XY]
        finite = np.all(np.isfinite(sites), axis=1)
        risks, mapped = np.ones(len(candidates)), np.zeros(len(candidates), dtype=bool)
        risks[finite] = request.risk_map.lookup(sites[finite])
        mapped[finite] = request.risk_map.contains(sites[finite])
        return risks, mapped

    def _cold_start(self, request, trail):
        """A cold solve to the admissible cell nearest to the ground point below the lander (of the
        :data:`COLD_START_CELLS` nearest, the first the reachability test passes)."""
        config = self.config
        cells = targets(request.risk_map, request.problem, config.risk_threshold, request.state[L.R_XY], 0.0,
                        COLD_START_CELLS, 0.0)
        reach = Reachability(request.problem)
        site = next((t.anchor for t in cells if not config.reachability or self._reachable(trail, reach, t.anchor)),
                    None)
        if site is None:
            reason = (f"no mapped cell with risk <= {config.risk_threshold:g} inside the glideslope cone"
                      + (" that the 3-DoF test can reach" if config.reachability and cells else ""))
        elif request.stop():
            return self._stopped(request, trail, "cold-starting")
        else:
            request.report("cold start", 1, 1)
            attempt = self._solve(request, trail, request.at(site))
            if attempt.stopped:
                return self._stopped(request, trail, "cold-starting")
            message = "; ".join(trail.rejections)
            if attempt.accepted:
                return trail.plan(PlanStatus.OK_COLD_START, message, attempt, stage="cold start")
            reason = attempt.rejection
        trail.rejections.append(f"cold start: {reason}")
        return trail.plan(PlanStatus.FAILED, "; ".join(trail.rejections))

"""The landing planner used by the ROS node: composed diffusion sampling, ranking, SCvx refinement.

One call of :meth:`Planner.plan` turns a lander state ``(14,)`` (layout of :mod:`difftraj_ros.core.layout`) and a
:class:`~difftraj_ros.core.risk_map.RiskMap` into a :class:`Plan`:

1. **Sample** ``candidates`` trajectories from the bundled model composed at inference time:
   node 0 inpainted to the current state and the last node to touchdown (altitude 0, v_f, upright,
   no rate; the site's x, y left free), the glideslope cone and the risk map by negation
   (:class:`~difftraj_ros.composition.composed.ComposedSampler`).
2. **Rank** them by ``score = w_risk·R(site) + w_fuel·(m_0 − m_K) + w_defect·d`` where ``d``
   is the translational dynamics defect (:mod:`~difftraj_ros.planning.ranking`); candidates whose site is
   riskier than ``risk_threshold`` or outside the landing box go last.
3. **Refine** the best ones in order with SCvx, warm-started from the sample with the landing
   site fixed at the candidate's. A refinement is accepted only if SCvx converged, every node
   constraint holds, the nonlinear propagation (:mod:`~difftraj_ros.vehicle.feasibility`) lands within
   ``propagation_tolerance`` and the site's risk is at most the threshold.
4. If none is accepted, a **cold start** to the nearest admissible low-risk cell, then failure.

A deadline bounds the whole call: it is checked at every sampling step and before every SCvx
iteration, so a plan ends at most one step or one iteration after it (``TIMEOUT``); before each
refinement the planner also checks that the previous refinement's duration, plus a reserve for
the cold start, still fits, and otherwise goes on to the cold start. A caller's ``should_stop()``
is checked at the same points and ends the plan with ``CANCELED``; ``progress(Progress)`` reports
each stage. Terrain off the risk map is unknown (``RiskMap.unknown_risk``) and never a landing
site; a map with no cell in the reachable landing area ends the plan ``FAILED`` at once.
No ROS import: the node in :mod:`difftraj_ros.ros.planner_node` adapts messages.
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
from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.planning.config import COLD_START_RESERVE_S, FAILED_SITE_RADIUS, PlannerConfig
from difftraj_ros.planning.ranking import (
    INADMISSIBLE,
    candidate_scores,
    fallback_site,
    reachable_cells,
    state_quantities,
    touchdown_inpainting,
    training_ranges,
)
from difftraj_ros.scvx.solver import estimate_t_f, solve
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.feasibility import constraint_violations, final_error
from difftraj_ros.vehicle.problem import Problem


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
    CANCELED = 15

    @property
    def accepted(self):
        return self in (PlanStatus.OK, PlanStatus.OK_COLD_START)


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
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, L.HORIZON, L.CHANNELS)))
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


class PlanningCanceled(Exception):
    """Raised inside the sampler's callback when the caller's ``should_stop()`` is true."""


@dataclass(frozen=True)
class Progress:
    """What :meth:`Planner.plan` reports to its ``progress`` callback.

    ``stage``: ``sampling``, ``ranking``, ``refining`` or ``cold start``; ``step``/``steps``: the
    sampling step or refinement (1-based) and how many there are at most; ``elapsed_s``: wall
    seconds since the plan started; ``best_candidate``/``best_score``: the best-ranked admissible
    candidate so far (−1 / NaN: none yet).
    """

    stage: str
    step: int
    steps: int
    elapsed_s: float
    best_candidate: int = -1
    best_score: float = math.nan


class _Stop:
    """The deadline and the caller's stop request of one plan, checked together."""

    def __init__(self, deadline, should_stop):
        self.deadline, self.should_stop = deadline, should_stop

    def canceled(self):
        return self.should_stop is not None and bool(self.should_stop())

    def expired(self):
        return time.perf_counter() > self.deadline

    def __call__(self):
        """True when the plan must end now (SCvx's ``should_stop``)."""
        return self.expired() or self.canceled()

    def check(self):
        """Raise :class:`PlanningCanceled` or :class:`PlanningTimeout` when the plan must end."""
        if self.canceled():
            raise PlanningCanceled
        if self.expired():
            raise PlanningTimeout


@dataclass
class _Attempt:
    """One SCvx refinement: its solution, checks and the reason it was rejected (None: accepted)."""

    solution: object
    site: np.ndarray
    risk: float
    propagation_error: float
    rejection: Optional[str]
    stopped: bool = False   # ended by the deadline or a stop request, not judged


_FINAL = (PlanStatus.TIMEOUT, PlanStatus.CANCELED)   # no cold start after these


class _Reporter:
    """Sends :class:`Progress` to a plan's ``progress`` callback (None: nowhere)."""

    def __init__(self, start, progress):
        self.start, self.progress = start, progress
        self.best = (-1, math.nan)

    def __call__(self, stage, step, steps):
        if self.progress is not None:
            self.progress(Progress(stage, step, steps, time.perf_counter() - self.start, *self.best))


class Planner:
    """Plans landings with a :class:`~difftraj_ros.diffusion.pipeline.TrajectoryPipeline` and a
    :class:`~difftraj_ros.planning.config.PlannerConfig`."""

    def __init__(self, pipeline, config=None):
        self.pipeline = pipeline
        self.config = config or PlannerConfig()
        self.horizon = pipeline.horizon
        self.gravity = Problem().g
        self.training_ranges = training_ranges(ProblemDistribution(), self.config.range_margin)

    def warm_up(self):
        """Build the SCvx sub-problem (once per thread; seconds with the cvxpy backend) and run the sampler once."""
        problem = self.config.problem_for(Problem().x0, (0.0, 0.0), self.horizon)
        solve(problem, settings=dataclasses.replace(self.config.scvx, max_iterations=1))
        ComposedSampler(self.pipeline).sample(1, sampler=self.config.sampler, steps=2, seed=0)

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
        """Names of the state quantities outside the (widened) training range, with their values."""
        values = state_quantities(state)
        return [f"{name} = {values[name]:.3g} not in [{low:.3g}, {high:.3g}]"
                for name, (low, high) in self.training_ranges.items() if not low <= values[name] <= high]

    def uncovered(self, state, risk_map):
        """Why ``risk_map`` holds no landing site reachable from ``state (14,)`` (None: it does):
        no mapped cell lies in the landing box and, with a glideslope, under the start's cone."""
        problem = self.config.problem_for(state, (0.0, 0.0), self.horizon)
        if reachable_cells(risk_map, problem)[1].any():
            return None
        x_min, x_max, y_min, y_max = risk_map.extent
        box = self.config.landing_box
        cone = f" under the {self.config.glideslope_deg:g} deg glideslope" if self.config.glideslope_deg else ""
        return (f"risk map [{x_min:.4g}, {x_max:.4g}] x [{y_min:.4g}, {y_max:.4g}] m does not cover the reachable "
                f"landing area (landing box [{box.x_min:g}, {box.x_max:g}] x [{box.y_min:g}, {box.y_max:g}]{cone})")

    def plan(self, state, risk_map, seed=None, deadline_s=None, should_stop=None, progress=None):
        """A :class:`Plan` from ``state (14,)`` over ``risk_map``; never raises on bad input.

        ``deadline_s``: wall-clock budget (s; None: ``config.deadline_s``); ``should_stop()``: asked
        at every sampling step and SCvx iteration, true ends the plan ``CANCELED``;
        ``progress(Progress)``: called at each stage.
        """
        start = time.perf_counter()
        deadline_s = self.config.deadline_s if deadline_s is None else float(deadline_s)
        stop = _Stop(start + deadline_s, should_stop)
        report = _Reporter(start, progress)
        problems = self.check_state(state)
        if problems:
            return Plan(PlanStatus.INVALID_INPUT, "; ".join(problems))
        state = np.asarray(state, dtype=float)
        uncovered = self.uncovered(state, risk_map)
        if uncovered:
            return Plan(PlanStatus.FAILED, uncovered)
        outside = self.out_of_range(state)
        note = ""
        if outside:
            note = "state outside the model's training range (" + "; ".join(outside) + ")"
            if self.config.out_of_range == "reject":
                return Plan(PlanStatus.INVALID_INPUT, note)
            plan = Plan(PlanStatus.FAILED, "")
        else:
            try:
                plan = self._sample_and_rank(state, risk_map, stop, report, self.config.seed if seed is None else seed)
            except PlanningTimeout:
                return Plan(PlanStatus.TIMEOUT, f"deadline {deadline_s:g} s passed while sampling",
                            time_sampling=time.perf_counter() - start)
            except PlanningCanceled:
                return Plan(PlanStatus.CANCELED, "canceled while sampling", time_sampling=time.perf_counter() - start)
            self._refine(plan, state, risk_map, stop, report, deadline_s)
        if not plan.status.accepted and plan.status not in _FINAL and self.config.cold_start:
            self._cold_start(plan, state, risk_map, stop, report, deadline_s)
        if note:
            plan.message = f"{plan.message}; {note}" if plan.message else note
        return plan

    # --- steps --------------------------------------------------------------------------------

    def _sample_and_rank(self, state, risk_map, stop, report, seed):
        config = self.config
        visited = iter(range(1, config.steps + 2))

        def each_step(t, x):
            stop.check()
            report("sampling", min(next(visited), config.steps), config.steps)

        t0 = time.perf_counter()
        touchdown = touchdown_inpainting(config.problem_for(state, (0, 0), self.horizon), self.horizon)
        inpainting = Inpainting.initial_state(state, self.horizon).merged(touchdown)
        sampler = ComposedSampler(self.pipeline, config.composition, glideslope_deg=config.glideslope_deg,
                                  risk_map=risk_map, inpainting=inpainting)
        # A conditioned model sees this state and vehicle; the site stays hidden (the risk negation picks it).
        problem = config.problem_for(state, (0, 0), self.horizon)
        vehicle = condition_vector(problem) if self.pipeline.conditioned else None
        candidates = sampler.sample(config.candidates, sampler=config.sampler, steps=config.steps, seed=seed,
                                    callback=each_step, condition=vehicle, use_site=False)
        t1 = time.perf_counter()
        report("ranking", 1, 1)
        sites = candidates[:, -1, L.R_XY]
        finite = np.all(np.isfinite(sites), axis=1)
        risks = np.ones(len(candidates))   # a diverged sample's site counts as an obstacle
        risks[finite] = risk_map.lookup(sites[finite])
        mapped = np.zeros(len(candidates), dtype=bool)
        mapped[finite] = risk_map.contains(sites[finite])
        scores = candidate_scores(candidates, risks, config, self.gravity, mapped=mapped)
        t2 = time.perf_counter()
        best = int(np.argmin(scores))
        if scores[best] < INADMISSIBLE:
            report.best = (best, float(scores[best]))
        return Plan(PlanStatus.FAILED, "", candidates=candidates, candidate_risks=risks, scores=scores,
                    time_sampling=t1 - t0, time_ranking=t2 - t1)

    def _refine(self, plan, state, risk_map, stop, report, deadline_s):
        """Refine candidates in score order until one is accepted, the budget or the deadline ends.

        A candidate whose site lies within :data:`FAILED_SITE_RADIUS` of a site where SCvx did not
        converge is skipped: its problem is nearly the same one (``bench planner``: the next-ranked
        candidates often land within a few hundredths of a failed site, and fail alike)."""
        t0 = time.perf_counter()
        last_duration = 0.0
        rejections, failed_sites = [], []
        budget = self.config.max_refinements
        for index in np.argsort(plan.scores, kind="stable"):
            if plan.refinements >= budget:
                break
            if plan.scores[index] >= INADMISSIBLE:
                rejections.append("no remaining candidate has an admissible landing site")
                break
            candidate = plan.candidates[index]
            site = candidate[-1, L.R_XY]
            if any(np.linalg.norm(site - failed) < FAILED_SITE_RADIUS for failed in failed_sites):
                continue
            reserve = COLD_START_RESERVE_S if self.config.cold_start else 0.0
            if time.perf_counter() + last_duration + reserve > stop.deadline:
                if not self.config.cold_start:
                    plan.status = PlanStatus.TIMEOUT
                rejections.insert(0, f"deadline {deadline_s:g} s: no refinement accepted in time")
                break
            report("refining", plan.refinements + 1, budget)
            begin = time.perf_counter()
            attempt = self._attempt(state, site, risk_map, candidate, stop)
            last_duration = time.perf_counter() - begin
            plan.refinements += 1
            if attempt.rejection is None:
                self._accept(plan, attempt, PlanStatus.OK, int(index))
                break
            if attempt.stopped:
                plan.status = PlanStatus.CANCELED if stop.canceled() else PlanStatus.TIMEOUT
                rejections.insert(0, "canceled while refining" if plan.status == PlanStatus.CANCELED
                                  else f"deadline {deadline_s:g} s passed while refining candidate {index}")
                break
            rejections.append(f"candidate {index}: {attempt.rejection}")
            if attempt.solution is not None and not attempt.solution.converged:
                failed_sites.append(site)
        if not plan.status.accepted:
            plan.message = "; ".join(rejections) or "no candidates"
        plan.time_refining += time.perf_counter() - t0

    def _cold_start(self, plan, state, risk_map, stop, report, deadline_s):
        t0 = time.perf_counter()
        problem = self.config.problem_for(state, (0.0, 0.0), self.horizon)
        site = fallback_site(risk_map, problem, self.config.risk_threshold)
        if site is None:
            reason = f"no mapped cell with risk <= {self.config.risk_threshold:g} inside the glideslope cone"
        elif stop.canceled():
            plan.status, reason = PlanStatus.CANCELED, "canceled before cold start"
        elif stop.expired():
            plan.status, reason = PlanStatus.TIMEOUT, f"deadline {deadline_s:g} s passed before cold start"
        else:
            report("cold start", 1, 1)
            attempt = self._attempt(state, site, risk_map, None, stop)
            plan.refinements += 1
            reason = attempt.rejection
            if reason is None:
                self._accept(plan, attempt, PlanStatus.OK_COLD_START, -1, keep_message=True)
            elif attempt.stopped:
                plan.status = PlanStatus.CANCELED if stop.canceled() else PlanStatus.TIMEOUT
                reason = "canceled" if plan.status == PlanStatus.CANCELED else f"deadline {deadline_s:g} s passed"
        if reason is not None:
            plan.message = f"{plan.message}; cold start: {reason}" if plan.message else f"cold start: {reason}"
        plan.time_refining += time.perf_counter() - t0

    def _attempt(self, state, site, risk_map, guess, stop):
        """SCvx from ``guess`` (None: cold) to ``site``, then the acceptance checks."""
        config = self.config
        site = config.landing_box.clip(site)
        problem = config.problem_for(state, site, self.horizon)
        risk = float(risk_map.lookup(site))
        if not risk_map.contains(site):
            return _Attempt(None, site, risk, math.nan, "landing site off the risk map")
        t_f_guess = None if guess is None else estimate_t_f(guess)
        try:
            solution = solve(problem, initial_guess=guess, t_f_guess=t_f_guess, settings=config.scvx, should_stop=stop)
        except (ValueError, ArithmeticError) as exc:
            return _Attempt(None, site, risk, math.nan, f"SCvx failed: {exc}")
        if solution.reason == "stopped":
            return _Attempt(solution, site, risk, math.nan, "stopped", stopped=True)
        if not solution.converged:
            return _Attempt(solution, site, risk, math.nan, f"SCvx did not converge ({solution.reason})")
        if stop():   # the checks below take tens of milliseconds (the propagation): not after a stop
            return _Attempt(solution, site, risk, math.nan, "stopped", stopped=True)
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

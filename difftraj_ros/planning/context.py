"""One plan's :class:`PlanContext`: its checked inputs, its stop and deadline, and what its steps leave behind.

Every step of a site selection (:mod:`~difftraj_ros.planning.selections`) takes the context: it poses
problems from it (:meth:`PlanContext.at`, :meth:`~PlanContext.within`), solves through it (counted and
timed), asks it whether one more refinement fits the deadline, records its rejections in it and turns
it into the :class:`~difftraj_ros.planning.plan.Plan` at the end (:meth:`PlanContext.result`).
"""

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.attempt import solve_and_check
from difftraj_ros.planning.config import COLD_START_RESERVE_S, FAILED_SITE_RADIUS
from difftraj_ros.planning.plan import Plan, PlanStatus, Progress


class Stop:
    """The deadline (``time.perf_counter`` seconds) and the caller's stop request of one plan, checked together."""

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
    """Sends :class:`~difftraj_ros.planning.plan.Progress` to a plan's ``progress`` callback (None: nowhere)."""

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


class PlanContext:
    """One plan: ``state (14,)``, the risk map, the fixed-site ``problem`` from the state with the configured
    vehicle (site (0, 0): the steps replace it), the ``config`` (a ``PlannerConfig``), the seed, the
    :class:`Stop`, the :class:`Reporter`, the deadline budget ``deadline_s`` (s) and the :class:`Previous`
    plan to start from (None: fresh).

    What the steps leave: ``rejections`` (why each try failed, in order), ``refinements`` and ``iterations``
    (SCvx solves and their iterations), ``last_duration`` (s, the last solve), ``samples (N, K, 17)``,
    ``sample_risks (N,)`` and ``scores (N,)`` (the candidates drawn last), ``replan`` (the previous plan's
    verdict), the wall times ``time_sampling``, ``time_ranking``, ``time_refining`` (s), ``exhausted``: a step
    found no refinement fits the deadline any more (the fallback chain goes straight to the cold start), and
    ``failed_sites``: the anchors ``(2,)`` whose refinement failed or that the reachability test refused, so
    that no later step of the chain poses nearly the same problem again (:meth:`failed_near`);
    ``abandoned_sites``: the anchors whose warm refinement from a diffusion sample failed: the short stall
    test abandons the guess, it does not prove the site infeasible, so only the composition's later regions
    skip them (a cold or divert-warm solve there is another problem; on ``bench planner --n 50 --seed 11``
    the baseline planned such a site cold);
    ``divert_site``: the touchdown ``(2,)`` of the plan's free-site divert solve, where it ran and has one
    (None otherwise), which the cold start aims at.
    """

    def __init__(self, state, risk_map, problem, config, seed, stop, report, deadline_s, previous=None, replan=""):
        self.state, self.risk_map, self.problem, self.config, self.seed = state, risk_map, problem, config, seed
        self.stop, self.report, self.deadline_s, self.previous = stop, report, deadline_s, previous
        self.rejections, self.refinements, self.iterations, self.last_duration = [], 0, 0, 0.0
        self.samples = np.zeros((0, L.HORIZON, L.CHANNELS))
        self.sample_risks, self.scores = np.zeros(0), np.zeros(0)
        self.replan, self.exhausted, self.failed_sites, self.divert_site = replan, False, [], None
        self.abandoned_sites = []
        self.time_sampling = self.time_ranking = self.time_refining = 0.0

    # --- the problems of this plan ------------------------------------------------------------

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

    # --- solves, time and the deadline --------------------------------------------------------

    def solve(self, problem, guess=None, t_f_guess=None):
        """One SCvx solve with the acceptance checks (:func:`~difftraj_ros.planning.attempt.solve_and_check`),
        counted and timed; returns the :class:`~difftraj_ros.planning.attempt.Attempt`."""
        begin = time.perf_counter()
        attempt = solve_and_check(problem, self.risk_map, self.config, self.stop, guess, t_f_guess)
        self.last_duration = time.perf_counter() - begin
        self.time_refining += self.last_duration
        self.refinements += 1
        self.iterations += attempt.solution.iterations if attempt.solution is not None else 0
        return attempt

    def failed_near(self, site, abandoned=False):
        """Whether ``site (2,)`` lies within ``FAILED_SITE_RADIUS`` of a site that already failed in this plan
        (with ``abandoned``, or of one whose sample refinement was abandoned)."""
        sites = self.failed_sites + (self.abandoned_sites if abandoned else [])
        return any(np.linalg.norm(np.asarray(site) - failed) < FAILED_SITE_RADIUS for failed in sites)

    @contextmanager
    def timing(self, name):
        """Adds the wall time of the ``with`` block to ``time_<name>`` (``sampling`` or ``ranking``)."""
        begin = time.perf_counter()
        try:
            yield
        finally:
            setattr(self, f"time_{name}", getattr(self, f"time_{name}") + time.perf_counter() - begin)

    def reachable(self, reach, site):
        """The 3-DoF verdict of ``reach`` (a :class:`~difftraj_ros.planning.reachability.Reachability`) on
        ``site (2,)``, timed as ranking."""
        with self.timing("ranking"):
            return reach.reachable(site)

    def fits(self):
        """Whether one more refinement like the last, plus the cold start's reserve, fits the deadline."""
        reserve = COLD_START_RESERVE_S if self.config.cold_start else 0.0
        return time.perf_counter() + self.last_duration + reserve <= self.stop.deadline

    def out_of_time(self):
        """No refinement fits the deadline any more: marks the context ``exhausted`` and returns a ``TIMEOUT``
        plan, or None when the cold start may still try."""
        self.exhausted = True
        self.rejections.insert(0, f"deadline {self.deadline_s:g} s: no refinement accepted in time")
        return None if self.config.cold_start else self.result(PlanStatus.TIMEOUT, "; ".join(self.rejections))

    def stopped(self, where):
        """The ``CANCELED`` or ``TIMEOUT`` plan of a stop while ``where`` (e.g. ``sampling``)."""
        status = self.stop.status()
        reason = "canceled" if status == PlanStatus.CANCELED else f"deadline {self.deadline_s:g} s passed"
        return self.result(status, f"{reason} while {where}")

    # --- the plan -----------------------------------------------------------------------------

    def result(self, status, message="", attempt=None, stage="", selected=-1):
        """The :class:`~difftraj_ros.planning.plan.Plan` of this context; with an accepted ``attempt``, its
        solution, from ``stage``, refined from candidate ``selected``."""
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

    def failed(self):
        """The ``FAILED`` plan with every rejection recorded (``no candidates`` when none was)."""
        return self.result(PlanStatus.FAILED, "; ".join(self.rejections) or "no candidates")

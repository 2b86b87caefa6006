"""What a plan returns and reports: :class:`PlanStatus`, :class:`Plan` and :class:`Progress` (no planning step)."""

import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from difftraj_ros.core import layout as L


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
    """What :meth:`~difftraj_ros.planning.planner.Planner.plan` returns.

    ``trajectory (K, 17)`` and ``t_f`` are set only when ``status.accepted``. ``candidates
    (N, K, 17)`` and ``candidate_risks (N,)`` are the trajectories the plan drew (the last target's
    warm-start samples, the composition's samples and their mean, or the retrieved library trajectories;
    empty when none were drawn); ``scores (N,)`` is how the selection ordered them, lower first (the ranking
    cost of :func:`~difftraj_ros.planning.ranking.candidate_costs`, or, for a diffusion warm start, the
    translational defect); ``selected`` indexes the candidate the accepted plan was refined from (−1: none).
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
    """What :meth:`~difftraj_ros.planning.planner.Planner.plan` reports to its ``progress`` callback.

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

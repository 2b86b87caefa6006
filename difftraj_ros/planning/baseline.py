"""The planner an engineer writes without a learned model, the yardstick of ``bench planner --baseline``: the
``divert`` selection (:mod:`~difftraj_ros.planning.selections.divert`) configured so.

1. An SCvx cold solve with the landing site free inside the landing box (the natural divert).
2. If that fails or its site's risk is above ``risk_threshold``: cold solves with the site fixed at
   the admissible cells (risk at most the threshold, in the landing box, inside the glideslope cone
   from the lander: :func:`~difftraj_ros.planning.sites.targets` of width 0) nearest to the divert's
   site (to the ground point below the lander if the divert has none), nearest first, ``tries`` of them,
   adjacent cells included (no spacing, no reachability screen); an accepted one is an ``OK_COLD_START``
   plan of stage ``cold start``.

Every solve passes the planner's acceptance checks (:func:`~difftraj_ros.planning.attempt.solve_and_check`).
"""

import dataclasses
import time

import numpy as np

from difftraj_ros.planning.config import DivertSelection
from difftraj_ros.planning.context import PlanContext, Reporter, Stop
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.selections.divert import Divert

BASELINE_TRIES = 3


class Baseline(Divert):
    """The divert with its fixed-site cold solves at the adjacent cells, each accepted one a cold start."""

    spacing = 0.0
    target_stage, target_status = "cold start", PlanStatus.OK_COLD_START


def baseline_config(config, tries=BASELINE_TRIES):
    """``config`` (a ``PlannerConfig``) as the baseline's: cold fixed-site targets (width 0, ``warm_start:
    none``), ``tries`` of them, no reachability screen, no fallback and no cold start after them."""
    targets = DivertSelection(target_width=0.0, warm_start="none")
    return dataclasses.replace(config, site_selection="divert", fallback="none", reachability=False,
                               max_refinements=tries, cold_start=False,
                               selection=dataclasses.replace(config.selection, divert=targets))


def baseline_plan(state, risk_map, config, tries=BASELINE_TRIES, deadline_s=None):
    """A :class:`~difftraj_ros.planning.plan.Plan` from ``state (14,)`` (already checked) over ``risk_map``
    with the vehicle, tolerances and threshold of ``config`` (a ``PlannerConfig``); no model."""
    start = time.perf_counter()
    config = baseline_config(config, tries)
    deadline_s = config.deadline_s if deadline_s is None else float(deadline_s)
    state = np.asarray(state, dtype=float)
    context = PlanContext(state, risk_map, config.problem_for(state, (0.0, 0.0)), config, config.seed,
                          Stop(start + deadline_s, None), Reporter(start, None), deadline_s)
    return Baseline(None, config).plan(context, use_model=False) or context.failed()

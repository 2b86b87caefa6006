"""The planner an engineer writes without a learned model: the yardstick of ``bench planner --baseline``.

1. An SCvx cold solve with the landing site free inside the landing box (the natural divert).
2. If that fails or its site's risk is above ``risk_threshold``: cold solves with the site fixed at
   the admissible cells (risk at most the threshold, in the landing box, inside the glideslope cone
   from the lander: :func:`~difftraj_ros.planning.sites.targets` of width 0) nearest to the divert's
   site (to the ground point below the lander if the divert has none), nearest first, ``tries`` of them.

Every solve passes the planner's acceptance checks (:func:`~difftraj_ros.planning.attempt.solve_and_check`).
"""

import time

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.context import PlanContext, Reporter, Stop
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.sites import targets

BASELINE_TRIES = 3


def baseline_plan(state, risk_map, config, tries=BASELINE_TRIES, deadline_s=None):
    """A :class:`~difftraj_ros.planning.planner.Plan` from ``state (14,)`` (already checked) over ``risk_map``
    with the vehicle, tolerances and threshold of ``config`` (a ``PlannerConfig``); no model."""
    start = time.perf_counter()
    deadline_s = config.deadline_s if deadline_s is None else float(deadline_s)
    state = np.asarray(state, dtype=float)
    context = PlanContext(state, risk_map, config.problem_for(state, (0.0, 0.0)), config, config.seed,
                          Stop(start + deadline_s, None), Reporter(start, None), deadline_s)
    divert = context.solve(context.within(tuple(config.landing_box)))
    if divert.accepted:
        return context.result(PlanStatus.OK, "", divert, stage="divert")
    context.rejections.append(f"divert: {divert.rejection}")
    preferred = divert.site if np.all(np.isfinite(divert.site)) else state[L.R_XY]
    for cell in targets(risk_map, context.problem, config.risk_threshold, preferred, 0.0, tries, 0.0):
        if context.stop():
            break
        attempt = context.solve(context.at(cell.anchor))
        if attempt.accepted:
            return context.result(PlanStatus.OK_COLD_START, "", attempt, stage="cold start")
        context.rejections.append(f"cell {np.round(cell.anchor, 2).tolist()}: {attempt.rejection}")
    return context.failed()

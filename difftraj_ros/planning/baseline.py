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
from difftraj_ros.planning.planner import PlanRequest, PlanStatus, Reporter, Stop, Trail, timed_solve
from difftraj_ros.planning.sites import targets

BASELINE_TRIES = 3


def baseline_plan(state, risk_map, config, tries=BASELINE_TRIES, deadline_s=None):
    """A :class:`~difftraj_ros.planning.planner.Plan` from ``state (14,)`` (already checked) over ``risk_map``
    with the vehicle, tolerances and threshold of ``config`` (a ``PlannerConfig``); no model."""
    start = time.perf_counter()
    deadline_s = config.deadline_s if deadline_s is None else float(deadline_s)
    state = np.asarray(state, dtype=float)
    request = PlanRequest(state, risk_map, config.problem_for(state, (0.0, 0.0)), config.seed,
                          Stop(start + deadline_s, None), Reporter(start, None), deadline_s)
    trail = Trail()
    divert = timed_solve(request, trail, config, request.within(tuple(config.landing_box)))
    if divert.accepted:
        return trail.plan(PlanStatus.OK, "", divert, stage="divert")
    trail.rejections.append(f"divert: {divert.rejection}")
    preferred = divert.site if np.all(np.isfinite(divert.site)) else state[L.R_XY]
    for cell in targets(risk_map, request.problem, config.risk_threshold, preferred, 0.0, tries, 0.0):
        if request.stop():
            break
        attempt = timed_solve(request, trail, config, request.at(cell.anchor))
        if attempt.accepted:
            return trail.plan(PlanStatus.OK_COLD_START, "", attempt, stage="cold start")
        trail.rejections.append(f"cell {np.round(cell.anchor, 2).tolist()}: {attempt.rejection}")
    return trail.plan(PlanStatus.FAILED, "; ".join(trail.rejections))

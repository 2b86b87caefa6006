"""The last link of the fallback chain: a cold SCvx solve to the admissible cell nearest below the lander."""

from difftraj_ros.core import layout as L
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.reachability import Reachability
from difftraj_ros.planning.sites import targets

COLD_START_CELLS = 5   # admissible cells nearest below the lander the cold start screens for reachability


def cold_start(context):
    """A cold solve to the admissible cell nearest to the ground point below the lander (of the
    :data:`COLD_START_CELLS` nearest, the first the reachability test passes, with ``reachability``); the
    plan (``OK_COLD_START``, or ``FAILED`` with every rejection of the plan)."""
    config = context.config
    cells = targets(context.risk_map, context.problem, config.risk_threshold, context.state[L.R_XY], 0.0,
                    COLD_START_CELLS, 0.0)
    reach = Reachability(context.problem)
    site = next((t.anchor for t in cells if not config.reachability or context.reachable(reach, t.anchor)), None)
    if site is None:
        reason = (f"no mapped cell with risk <= {config.risk_threshold:g} inside the glideslope cone"
                  + (" that the 3-DoF test can reach" if config.reachability and cells else ""))
    elif context.stop():
        return context.stopped("cold-starting")
    else:
        context.report("cold start", 1, 1)
        attempt = context.solve(context.at(site))
        if attempt.stopped:
            return context.stopped("cold-starting")
        if attempt.accepted:
            return context.result(PlanStatus.OK_COLD_START, "; ".join(context.rejections), attempt, stage="cold start")
        reason = attempt.rejection
    context.rejections.append(f"cold start: {reason}")
    return context.result(PlanStatus.FAILED, "; ".join(context.rejections))

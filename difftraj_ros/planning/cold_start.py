"""The last link of the fallback chain: a cold SCvx solve to the admissible cell nearest the divert's touchdown
(below the lander when no divert ran or it has none).

Why the divert's touchdown: that is where the no-model baseline's first cold target lies
(:mod:`~difftraj_ros.planning.baseline`), so a request the baseline plans at its first target is not lost
because the chain's warm refinements near it stopped early (their short stall test abandons a guess, it does
not prove a site infeasible). Measured on ``evaluate samples --n 48 --seed 8`` (ordinary and hazard maps):
the two requests the baseline planned and the planner did not were both planned at that cell.
"""

from difftraj_ros.core import layout as L
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.reachability import Reachability
from difftraj_ros.planning.sites import targets

COLD_START_CELLS = 5   # admissible cells nearest its aim point the cold start screens for reachability


def cold_start(context):
    """A cold solve to the admissible cell nearest to ``context.divert_site`` (the ground point below the lander
    when None) (of the :data:`COLD_START_CELLS` nearest, the first the reachability test passes, with
    ``reachability``); the plan (``OK_COLD_START``, or ``FAILED`` with every rejection of the plan)."""
    config = context.config
    aim = context.divert_site if context.divert_site is not None else context.state[L.R_XY]
    cells = targets(context.risk_map, context.problem, config.risk_threshold, aim, 0.0, COLD_START_CELLS, 0.0)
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

"""Ranking candidates and refining them in order: the steps the composition and retrieval selections share.

Candidates are ``(N, K, 17)`` trajectories (layout of :mod:`difftraj_ros.core.layout`); each step takes the
plan's :class:`~difftraj_ros.planning.context.PlanContext` and leaves what it found there.
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.ranking import INADMISSIBLE, candidate_costs
from difftraj_ros.planning.sites import safe_box, targets
from difftraj_ros.scvx.solver import estimate_t_f


def site_risks(risk_map, candidates):
    """``(risks (N,), mapped (N,) bool)`` of the sites of ``candidates (N, K, 17)``; a diverged (non-finite)
    site counts as an obstacle, off the map."""
    sites = candidates[:, -1, L.R_XY]
    finite = np.all(np.isfinite(sites), axis=1)
    risks, mapped = np.ones(len(candidates)), np.zeros(len(candidates), dtype=bool)
    risks[finite] = risk_map.lookup(sites[finite])
    mapped[finite] = risk_map.contains(sites[finite])
    return risks, mapped


def rank(context, candidates):
    """The candidates, their site risks and costs (:func:`~difftraj_ros.planning.ranking.candidate_costs`)
    into the context (``samples``, ``sample_risks``, ``scores``)."""
    context.samples = candidates
    context.sample_risks, mapped = site_risks(context.risk_map, candidates)
    context.scores = candidate_costs(candidates, context.sample_risks, context.config, mapped=mapped)


def admissible(context, index):
    """Whether ranked candidate ``index`` may be refined where it lands."""
    return bool(context.scores[index] < INADMISSIBLE)


def target_for(context, index, box_width):
    """Where ranked candidate ``index`` is refined: the safe box (up to ``box_width`` wide) centred near its site
    when that is admissible, else the box of the admissible cell nearest its site, extending away from it
    (None: no admissible cell)."""
    config, site = context.config, context.samples[index, -1, L.R_XY]
    if admissible(context, index):
        return safe_box(context.risk_map, context.problem, config.risk_threshold, site, box_width)
    if not np.all(np.isfinite(site)):
        return None
    nearest = targets(context.risk_map, context.problem, config.risk_threshold, site, box_width, 1, 0.0)
    return nearest[0] if nearest else None


def refine_in_order(context, proposals):
    """Refine ``proposals``, ``(candidate index, target, guess())`` (at most ``max_refinements`` solves in the
    plan), each warm from ``guess()`` with its site free in the target's box; one whose anchor lies within
    ``FAILED_SITE_RADIUS`` of an anchor that failed in this plan is skipped (it poses nearly the same problem).
    ``guess()`` returns None when the plan was stopped. The first accepted is the plan (stage ``candidate``);
    None when none was (the fallback chain goes on)."""
    config, failed = context.config, context.failed_sites
    for index, target, guess in proposals:
        if context.refinements >= config.max_refinements:
            break
        if context.failed_near(target.anchor):
            continue
        if not context.fits():
            return context.out_of_time()
        start = guess()
        if start is None:
            return context.stopped("sampling")
        context.report("refining", context.refinements + 1, config.max_refinements)
        problem = context.at(target.anchor) if target.fixed else context.within(target.box)
        attempt = context.solve(problem, start, estimate_t_f(start))
        if attempt.stopped:
            return context.stopped(f"refining candidate {index}")
        if attempt.accepted:
            return context.result(PlanStatus.OK, "", attempt, stage="candidate", selected=int(index))
        context.rejections.append(f"candidate {index} at {np.round(target.anchor, 2).tolist()}: {attempt.rejection}")
        failed.append(target.anchor)
    if not context.refinements and not failed:
        context.rejections.append(f"no admissible landing site (risk <= {config.risk_threshold:g})")
    return None

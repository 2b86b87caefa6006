"""The ``composition`` site selection, the paper's planner (Algorithm 1 and its refinement), the default.

1. **Sample** ``candidates`` trajectories with the site hidden, conditioned on the state and vehicle, node 0
   and the touchdown inpainted, the glideslope and the risk map composed
   (:meth:`~difftraj_ros.planning.sampling.Sampling.site_hidden`); when replanning, from the previous plan
   noised. The planner's model learned where a state lands (its free-site optimum and fixed sites around it,
   ``difftraj dataset --free-site``), so each sample is a whole descent to one site, and the risk negation
   moves the samples off risky terrain.
2. **Score** every sample and their mean one by one (:func:`~difftraj_ros.planning.refinement.rank`): the
   risk, the landing box and the start's glideslope cone are constraints, the predicted t_f (or fuel) the
   cost, raised by the sample's dynamics defect and glideslope violation (:func:`sample_penalty`). The mean
   is one candidate among the samples (MISO: the learned set plus a default never does worse than the
   default).
3. **Group** the admissible candidates into landing **regions** (:func:`landing_regions`): sites within
   ``selection.composition.site_box_width`` of a better candidate's site share its region. The samples split
   into several where a hazard lies between their sites. With keep-out volumes, candidates that pass a volume
   on different sides (:func:`passage_classes`: left, right, over) are in different regions even when they
   land together.
4. **Refine** the best candidate of the best region warm, its site free in the safe box around it; then the
   best of each other region whose predicted cost could still beat the plan so far (within
   :data:`REGION_MARGIN` of it). With keep-outs the best region of the second-best passage class is refined
   too, whatever its predicted cost (the two best classes: a sample's cost predicts poorly which way around
   a volume is cheaper). The refined plan of least cost wins. A region whose refinement failed is not refined
   again, and no more than ``max_refinements`` solves run in all.
5. With no admissible candidate: the admissible cells nearest the mean's site, screened by the 3-DoF
   reachability test, warm from the mean of samples given each cell.

Nothing accepted: None, and the planner's fallback chain goes on (the divert, then the cold start). A failed
refinement here abandons a sample, not a site (``PlanContext.abandoned_sites``): the divert still tries the
cells there, from its own solution.
"""

import math

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import glideslope_excess
from difftraj_ros.planning.config import FAILED_SITE_RADIUS
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.reachability import Reachability
from difftraj_ros.planning.refinement import admissible, rank, target_for
from difftraj_ros.planning.sampling import Sampling, ensemble_mean
from difftraj_ros.planning.selections import SiteSelection
from difftraj_ros.planning.sites import targets
from difftraj_ros.scvx.detours import passage_class
from difftraj_ros.scvx.solver import estimate_t_f
from difftraj_ros.vehicle.problem import Problem

# Another region is refined when its best predicted cost is within this fraction of the best refined cost so far.
REGION_MARGIN = 0.02
CLASSES_REFINED = 2   # with keep-outs, the best region of this many passage classes is refined whatever its cost


def sample_penalty(candidates, glideslope_deg, gravity):
    """``(N,)`` dimensionless: the translational dynamics defect (max residual,
    :func:`~difftraj_ros.planning.defect.translational_defect`) plus the largest glideslope excess over the
    nodes (0 without a glideslope), each in the problem's length unit. A candidate's ranking cost is its
    predicted cost × (1 + penalty): one that is far from dynamically feasible predicts its t_f poorly."""
    penalty = np.nan_to_num(translational_defect(candidates, gravity), nan=math.inf)
    if glideslope_deg is not None:
        site = np.concatenate([candidates[:, -1, L.R_XY], np.zeros((len(candidates), 1))], axis=1)
        excess = glideslope_excess(candidates[:, :, L.R], site[:, None, :], math.tan(math.radians(glideslope_deg)))
        penalty = penalty + np.maximum(excess[:, :-1].max(axis=1), 0.0)
    return penalty


def passage_classes(problem, candidates):
    """``[(class, ...), ...]``: for each candidate ``(K, 17)`` of ``candidates``, the way it passes each of
    ``problem``'s keep-out volumes (:func:`~difftraj_ros.scvx.detours.passage_class`: left, right, over or
    through); empty tuples without volumes."""
    return [tuple(passage_class(problem, volume, z) for volume in problem.keep_outs) for z in candidates]


def landing_regions(sites, order, radius, classes=None):
    """``[[index, ...], ...]``: the candidates ``order`` (best first) grouped by site ``sites (N, 2)``, each
    region led by its best; a site within ``radius`` of a leader's joins that region if it has the leader's
    passage class (``classes``, one per candidate; None: all alike)."""
    regions = []
    for index in order:
        for region in regions:
            alike = classes is None or classes[index] == classes[region[0]]
            if alike and np.linalg.norm(sites[index] - sites[region[0]]) <= radius:
                region.append(index)
                break
        else:
            regions.append([index])
    return regions


class Composition(SiteSelection):
    """Site-hidden samples scored, grouped by landing region and refined (module docstring); reads
    ``candidates``, ``sampler``, ``steps``, ``projection``, ``risk_threshold``, its own ``selection.composition.*``,
    ``reachability`` and ``max_refinements``."""

    def __init__(self, pipeline, config, library=None):
        super().__init__(pipeline, config, library)
        self.sampling = Sampling(pipeline, config)

    @staticmethod
    def uses_model(config):
        return True

    @staticmethod
    def describe(config):
        return (f"composition, {config.candidates} diffusion samples ({config.sampler} {config.steps} steps) and "
                f"their mean scored one by one under risk <= {config.risk_threshold:g}, the best of each landing "
                f"region refined (up to {config.max_refinements} solves), the cheapest refined plan kept")

    def plan(self, context, use_model):
        if not use_model:   # outside the model's range: nothing to sample
            return None
        init = context.previous.trajectory if context.previous is not None else None
        samples = self.sampling.site_hidden(context, init)
        if samples is None:
            return context.stopped("sampling")
        candidates, regions, classes = self.ranked(context, samples)
        if regions:
            return self.refine_regions(context, candidates, regions, classes)
        return self.nearest_cells(context, candidates[-1])

    def ranked(self, context, samples):
        """``(candidates (N + 1, K, 17), regions, classes)``: the samples with their mean last, scored into the
        context (module docstring, step 2), the admissible ones grouped by landing region, best first, and their
        :func:`passage_classes` (None without keep-outs)."""
        context.report("ranking", 1, 1)
        with context.timing("ranking"):
            candidates = np.concatenate([samples, ensemble_mean(samples)[None]])
            rank(context, candidates)
            fine = np.array([admissible(context, i) for i in range(len(candidates))])
            penalty = sample_penalty(candidates, self.config.glideslope_deg, context.problem.g)
            context.scores = np.where(fine, context.scores * (1.0 + penalty), context.scores)
            order = [int(i) for i in np.argsort(context.scores, kind="stable") if fine[i]]
            box_width = self.config.selection.composition.site_box_width
            classes = passage_classes(context.problem, candidates) if context.problem.keep_outs else None
            regions = landing_regions(candidates[:, -1, L.R_XY], order, box_width, classes)
        best = order[0] if order else len(samples)   # none admissible: the mean, whose nearest cells come next
        context.report.best = (best, float(context.scores[best]))
        return candidates, regions, classes

    def refine_regions(self, context, candidates, regions, classes=None):
        """Step 4 of the module docstring: the plan of least refined cost, or None."""
        best, tried = None, []   # tried: the passage classes refined so far
        for region in regions:
            leader = region[0]
            passage = classes[leader] if classes is not None else None
            new_class = passage is not None and passage not in tried and len(tried) < CLASSES_REFINED
            beaten = best is not None and context.scores[leader] > self.cost(best) * (1.0 + REGION_MARGIN)
            if beaten and not new_class:
                continue   # ranked best first: only another passage class may still beat the plan so far
            site = candidates[leader, -1, L.R_XY]
            if context.refinements >= self.config.max_refinements or context.failed_near(site, abandoned=True):
                continue
            if not context.fits():
                return best or context.out_of_time()
            target = target_for(context, leader, self.config.selection.composition.site_box_width)
            context.report("refining", context.refinements + 1, self.config.max_refinements)
            problem = context.at(target.anchor) if target.fixed else context.within(target.box)
            attempt = context.solve(problem, candidates[leader], estimate_t_f(candidates[leader]))
            if passage not in tried:
                tried.append(passage)
            if attempt.stopped:
                return best or context.stopped(f"refining candidate {leader}")
            if attempt.accepted:
                plan = context.result(PlanStatus.OK, "", attempt, stage="candidate", selected=leader)
                best = plan if best is None or self.cost(plan) < self.cost(best) else best
            else:
                context.rejections.append(f"candidate {leader} at {np.round(target.anchor, 2).tolist()}: "
                                          f"{attempt.rejection}")
                context.abandoned_sites.append(target.anchor)
        return best

    def cost(self, plan):
        """The refined cost an accepted plan is chosen by, in the units of the ranking's: t_f, or the fuel."""
        return plan.fuel if self.config.vehicle.get("objective", Problem.objective) == "fuel" else plan.t_f

    def nearest_cells(self, context, mean):
        """Step 5 of the module docstring: no sample landed on admissible ground."""
        config = self.config
        cells = targets(context.risk_map, context.problem, config.risk_threshold, mean[-1, L.R_XY],
                        config.selection.composition.site_box_width, config.max_refinements, FAILED_SITE_RADIUS)
        if not cells:
            context.rejections.append(f"no admissible landing site (risk <= {config.risk_threshold:g})")
        reach = Reachability(context.problem)
        for target in cells:
            if context.refinements >= config.max_refinements or context.failed_near(target.anchor, abandoned=True):
                continue
            if config.reachability and not context.reachable(reach, target.anchor):
                context.rejections.append(f"cell {np.round(target.anchor, 2).tolist()}: unreachable (3-DoF)")
                context.failed_sites.append(target.anchor)
                continue
            if not context.fits():
                return context.out_of_time()
            guess = self.sampling.site_given_mean(context, target.anchor)
            if guess is None:
                return context.stopped("sampling")
            context.report("refining", context.refinements + 1, config.max_refinements)
            problem = context.at(target.anchor) if target.fixed else context.within(target.box)
            attempt = context.solve(problem, guess, estimate_t_f(guess))
            if attempt.stopped:
                return context.stopped("refining the mean's nearest cells")
            if attempt.accepted:
                mean = len(context.samples) - 1
                return context.result(PlanStatus.OK, "", attempt, stage="candidate", selected=mean)
            context.rejections.append(f"cell {np.round(target.anchor, 2).tolist()}: {attempt.rejection}")
            context.abandoned_sites.append(target.anchor)
        return None


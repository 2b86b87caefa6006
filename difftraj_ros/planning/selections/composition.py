"""The ``composition`` site selection, the paper's planner (Algorithm 1 and its refinement), the default.

1. **Sample** ``candidates`` trajectories with the site hidden, conditioned on the state and vehicle, node 0
   and the touchdown inpainted, the glideslope and the risk map composed
   (:meth:`~difftraj_ros.planning.sampling.Sampling.site_hidden`); when replanning, from the previous plan
   noised. The planner's model learned the free-site optimum of each state (``difftraj dataset
   --free-site``), so a sample predicts the divert, its site and its trajectory, and the risk negation moves
   it off risky terrain.
2. **Rank** them and their mean (:func:`~difftraj_ros.planning.refinement.rank`): the risk is a constraint,
   the predicted t_f (or fuel) the cost; the mean first, then the admissible samples by cost.
3. **Refine** them in that order (:func:`~difftraj_ros.planning.refinement.refine_in_order`), each warm with
   its site free in the safe box around it (up to ``site_box_width`` wide); one on risky ground in the box of
   the admissible cell nearest its site, warm from the mean of samples given that cell; then the admissible
   cells nearest the mean's site the same way (``max_refinements`` solves in all).

Nothing accepted: None, and the planner's fallback chain goes on (the divert, then the cold start).
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import FAILED_SITE_RADIUS
from difftraj_ros.planning.refinement import admissible, rank, refine_in_order, target_for
from difftraj_ros.planning.sampling import Sampling, ensemble_mean
from difftraj_ros.planning.selections import SiteSelection
from difftraj_ros.planning.sites import targets


class Composition(SiteSelection):
    """Site-hidden samples ranked and refined (module docstring); reads ``candidates``, ``sampler``, ``steps``,
    ``projection``, ``risk_threshold``, ``site_box_width`` and ``max_refinements``."""

    def __init__(self, pipeline, config, library=None):
        super().__init__(pipeline, config, library)
        self.sampling = Sampling(pipeline, config)

    @staticmethod
    def uses_model(config):
        return True

    @staticmethod
    def describe(config):
        return (f"composition, {config.candidates} diffusion samples ({config.sampler} {config.steps} steps) "
                f"ranked by predicted cost under risk <= {config.risk_threshold:g}, up to {config.max_refinements} "
                f"refined in safe boxes")

    def plan(self, context, use_model):
        if not use_model:   # outside the model's range: nothing to sample
            return None
        init = context.previous.trajectory if context.previous is not None else None
        samples = self.sampling.site_hidden(context, init)
        if samples is None:
            return context.stopped("sampling")
        candidates, order = self.ranked(context, samples)
        return refine_in_order(context, self.proposals(context, candidates, order))

    @staticmethod
    def ranked(context, samples):
        """``(candidates (N + 1, K, 17), order)``: the samples with their mean last, ranked into the context, and
        the indices to refine: the mean first, then the admissible samples by cost."""
        context.report("ranking", 1, 1)
        with context.timing("ranking"):
            candidates = np.concatenate([samples, ensemble_mean(samples)[None]])
            rank(context, candidates)
            mean = len(samples)
            by_cost = np.argsort(context.scores[:mean], kind="stable")
            order = [mean] + [int(i) for i in by_cost if admissible(context, i)]
        context.report.best = (mean, float(context.scores[mean]))
        return candidates, order

    def proposals(self, context, candidates, order):
        """``(index, target, guess())`` to refine: each candidate of ``order`` in its target's box (warm from
        itself, or from the samples given the target's cell when it lands on risky ground), then the admissible
        cells nearest the mean's site, warm from the samples given each."""
        config, mean = context.config, len(candidates) - 1
        for index in order:
            target = target_for(context, index)
            if target is None:
                continue
            if admissible(context, index):
                yield index, target, lambda i=index: candidates[i]
            else:
                yield index, target, self.site_given(context, target)
        nearest = targets(context.risk_map, context.problem, config.risk_threshold, candidates[mean, -1, L.R_XY],
                          config.site_box_width, config.max_refinements, FAILED_SITE_RADIUS)
        for target in nearest:   # the cells nearest the predicted divert site, as the divert's targets
            yield mean, target, self.site_given(context, target)

    def site_given(self, context, target):
        """The guess ``()`` → the model's estimate of the optimum to ``target``'s cell (None: stopped)."""
        return lambda: self.sampling.site_given_mean(context, target.anchor)

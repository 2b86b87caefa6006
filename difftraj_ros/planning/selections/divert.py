"""The ``divert`` site selection (the plan without a model, and every selection's fallback) and its warm starts.

1. **Replan** (with a previous plan near the state): the previous plan's problem again (its landing-site
   region: the landing box for a divert, a target's box, a cold start's site) from its rest, or, with a
   warm start that samples (``selection.divert.warm_start: diffusion``), from the best of ``candidates`` samples whose
   reverse process starts from the previous plan noised; accepted, it is the plan (stage ``replan``).
2. **Divert**: an SCvx solve with the landing site free inside the landing box, the cheapest landing for this
   state (:func:`~difftraj_ros.planning.attempt.solve_and_check`); accepted when its site is admissible
   (risk at most ``risk_threshold``).
3. **Targets**: otherwise the admissible cells nearest to the divert's site, each with a safe box that
   extends from it away from the divert site, up to ``selection.divert.target_width`` wide
   (:mod:`~difftraj_ros.planning.sites`), screened by the 3-DoF reachability test (``reachability``), refined
   with the site free inside the box, warm-started by ``selection.divert.warm_start``
   (:data:`~difftraj_ros.planning.selections.WARM_STARTS`): from the divert solution, from the best by defect
   of ``candidates`` diffusion samples conditioned on the state, vehicle and the cell (node 0 and touchdown
   inpainted), or cold.

Nothing accepted: None, and the fallback chain goes on (the cold start).
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import FAILED_SITE_RADIUS
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.reachability import Reachability, grid_near
from difftraj_ros.planning.sampling import Sampling
from difftraj_ros.planning.selections import WARM_STARTS, SiteSelection, load
from difftraj_ros.planning.sites import targets
from difftraj_ros.scvx.solver import estimate_t_f


class Divert(SiteSelection):
    """A free-site SCvx solve, then the targets nearest its site (module docstring); reads its own
    ``selection.divert.*``, ``reachability``, ``risk_threshold`` and ``max_refinements``.

    ``spacing``: targets lie at least this far apart (m), and a target this near a site that failed earlier in
    the plan is skipped (it poses nearly the same problem); ``target_stage``/``target_status``: what an
    accepted target's plan says it is (the no-model baseline, :mod:`~difftraj_ros.planning.baseline`, sets
    these)."""

    spacing = FAILED_SITE_RADIUS
    target_stage, target_status = "target", PlanStatus.OK

    def __init__(self, pipeline, config, library=None):
        super().__init__(pipeline, config, library)
        self.sampling = Sampling(pipeline, config)
        self.warm_start = load(WARM_STARTS, config.selection.divert.warm_start)()

    @staticmethod
    def uses_model(config):
        return load(WARM_STARTS, config.selection.divert.warm_start).samples

    @staticmethod
    def describe(config):
        start = load(WARM_STARTS, config.selection.divert.warm_start).describe(config)
        return f"divert (free-site SCvx), then up to {config.max_refinements} targets warm-started from {start}"

    def plan(self, context, use_model):
        if context.previous is not None:
            plan = self.replan(context, use_model)
            if plan is not None:
                return plan
        context.report("divert", 1, 1)
        divert = context.solve(context.within(tuple(self.config.landing_box)))
        if divert.stopped:
            return context.stopped("diverting")
        if np.all(np.isfinite(divert.site)):
            context.divert_site = divert.site
        if divert.accepted:
            return context.result(PlanStatus.OK, "", divert, stage="divert")
        context.rejections.append(f"divert: {divert.rejection}")
        return self.targets(context, divert, use_model)

    def replan(self, context, use_model):
        """The previous plan's problem solved from its rest (or from samples started at it, with a sampling warm
        start); None when not accepted (plan fresh)."""
        previous = context.previous
        guess, t_f_guess, selected = previous.trajectory, previous.t_f, -1
        if self.warm_start.samples and use_model:
            sampled, selected = best_sample(context, self.sampling, previous.site, init=previous.trajectory)
            if context.stop():
                return context.stopped("sampling")
            if sampled is not None:
                guess, t_f_guess = sampled, estimate_t_f(sampled)
        context.report("replan", 1, 1)
        attempt = context.solve(context.in_region(previous.region), guess, t_f_guess)
        if attempt.stopped:
            return context.stopped("replanning")
        if attempt.accepted:
            return context.result(PlanStatus.OK, "", attempt, stage="replan", selected=selected)
        context.rejections.append(f"replan: {attempt.rejection}")
        context.replan += "; not accepted: planned fresh"
        return None

    def targets(self, context, divert, use_model):
        """The admissible cells nearest the ``divert`` attempt's site (or below the lander), refined in turn."""
        config = self.config
        preferred = divert.site if np.all(np.isfinite(divert.site)) else context.state[L.R_XY]
        chosen = targets(context.risk_map, context.problem, config.risk_threshold, preferred,
                         config.selection.divert.target_width, config.max_refinements, self.spacing)
        if not chosen:
            context.rejections.append(f"no admissible landing site (risk <= {config.risk_threshold:g})")
        reach = Reachability(context.problem, t_f_grid=grid_near(divert.solution.t_f if divert.converged else None))
        for number, target in enumerate(chosen, start=1):
            if self.spacing and context.failed_near(target.anchor):   # a step before this one failed there
                continue
            if config.reachability and not context.reachable(reach, target.anchor):
                context.rejections.append(f"target {np.round(target.anchor, 2).tolist()}: unreachable (3-DoF)")
                continue
            if not context.fits():
                return context.out_of_time()
            guess, selected = self.warm_start.guess(context, self.sampling, target.anchor, divert, use_model)
            if context.stop():
                return context.stopped("sampling")
            context.report("refining", number, len(chosen))
            problem = context.at(target.anchor) if target.fixed else context.within(target.box)
            attempt = context.solve(problem, guess, estimate_t_f(guess) if guess is not None else None)
            if attempt.stopped:
                return context.stopped("refining")
            if attempt.accepted:
                return context.result(self.target_status, "", attempt, stage=self.target_stage, selected=selected)
            context.rejections.append(f"target {np.round(target.anchor, 2).tolist()}: {attempt.rejection}")
            context.failed_sites.append(target.anchor)
        return None


def best_sample(context, sampling, site, init=None):
    """``(guess (K, 17) or None, selected sample)``: the best by defect of the samples given ``site (2,)``
    (:meth:`~difftraj_ros.planning.sampling.Sampling.site_given`, from ``init`` noised when given), which with
    their site risks and defects go into the context."""
    samples = sampling.site_given(context, site, init)
    if samples is None:
        return None, -1
    context.samples = samples
    context.sample_risks = context.risk_map.lookup(samples[:, -1, L.R_XY])
    context.scores = translational_defect(samples, context.problem.g)
    best = int(np.argmin(np.where(np.isfinite(context.scores), context.scores, np.inf)))   # closest to feasible
    return samples[best], best


class FromSamples:
    """The best by defect of ``candidates`` samples conditioned on the state, vehicle and target cell."""

    samples = True

    @staticmethod
    def describe(config):
        return f"{config.candidates} diffusion samples ({config.sampler} {config.steps} steps)"

    @staticmethod
    def guess(context, sampling, site, divert, use_model):
        return best_sample(context, sampling, site) if use_model else (None, -1)


class FromDivert:
    """The divert's solution (its trajectory, landing elsewhere) as every target's guess."""

    samples = False

    @staticmethod
    def describe(config):
        return "the divert"

    @staticmethod
    def guess(context, sampling, site, divert, use_model):
        return (divert.solution.trajectory, -1) if divert.solution is not None else (None, -1)


class Cold:
    """No guess: SCvx's straight line."""

    samples = False

    @staticmethod
    def describe(config):
        return "a straight line (cold)"

    @staticmethod
    def guess(context, sampling, site, divert, use_model):
        return None, -1

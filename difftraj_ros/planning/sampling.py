"""The planner's diffusion samples: the one sampler factory, the site-hidden and site-given samplings, their mean.

:func:`planner_sampler` is how every planner sampling is set up (the composition's candidates, the divert's
diffusion warm start, the replan's samples from the previous plan): the composed model of
``config.composition``, the glideslope projected onto each denoised estimate (``projection``) or composed by
negation, the risk map composed by negation where given, the inpainted entries exact.
:class:`Sampling` draws ``candidates`` samples of one plan through it, reporting each step and timing it.
"""

import numpy as np

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.keep_out_projection import KeepOutProjection
from difftraj_ros.composition.projection import DenoisedProjection, SafeSiteSteering
from difftraj_ros.core import layout as L
from difftraj_ros.planning.inpainting import problem_inpainting
from difftraj_ros.planning.ranking import reachable_cells
from difftraj_ros.planning.warm_start import problem_condition


def planner_sampler(pipeline, config, problem, site_given, risk_map=None):
    """``(sampler, options)``: the :class:`~difftraj_ros.composition.composed.ComposedSampler` of a planner
    sampling and the ``condition`` and ``use_site`` keywords of its ``sample``.

    ``config``: a ``PlannerConfig``; ``problem``: the plan's problem: its initial state and touchdown are
    inpainted exactly (:func:`~difftraj_ros.planning.inpainting.problem_inpainting`), its thrust bounds bound
    the projection, and it is the model's condition; ``site_given``: whether its landing site is given (in
    the condition and the inpainting) or hidden (then the projection also keeps the site in the landing
    box); ``risk_map``: composed by negation (None: not composed). The problem's keep-out volumes, if any, are
    composed zero-shot: every denoised estimate's nodes projected out of them after the other projections
    (:class:`~difftraj_ros.composition.keep_out_projection.KeepOutProjection`)."""
    projection = None
    if config.projection:   # the denoised estimate projected onto the glideslope, thrust bounds and box
        projection = DenoisedProjection(pipeline, config.glideslope_deg, (problem.T_min, problem.T_max),
                                        site=not site_given and config.glideslope_deg is not None,
                                        landing_box=tuple(config.landing_box))
    steering = site_steering(pipeline, config, problem, risk_map) if not site_given else None
    if steering is not None:
        projection = steering if projection is None else _chained(projection, steering)
    if problem.keep_outs:
        projection = KeepOutProjection(pipeline, problem.keep_outs, inner=projection)
    sampler = ComposedSampler(pipeline, config.composition,
                              glideslope_deg=None if config.projection else config.glideslope_deg, risk_map=risk_map,
                              inpainting=problem_inpainting(problem, pipeline.horizon, site_given),
                              projection=projection)
    return sampler, {"condition": problem_condition(pipeline, problem), "use_site": site_given}


def site_steering(pipeline, config, problem, risk_map):
    """The :class:`~difftraj_ros.composition.projection.SafeSiteSteering` of a site-hidden sampling over
    ``risk_map``: towards the admissible cells (risk at most ``risk_threshold``, in the landing box, under a
    reachable cone), ``selection.composition.site_steering_step`` per reverse step; None without a map, with a
    step of 0 or with no admissible cell (the risk negation alone then)."""
    step = config.selection.composition.site_steering_step
    if risk_map is None or not step:
        return None
    _, reachable = reachable_cells(risk_map, problem)
    safe = reachable & (risk_map.risk <= config.risk_threshold)
    if not safe.any():
        return None
    return SafeSiteSteering(pipeline, safe, risk_map.origin, risk_map.resolution, step)


def _chained(first, second):
    return lambda x0: second(first(x0))


def ensemble_mean(samples):
    """The mean ``(K, 17)`` of ``samples (N, K, 17)``, quaternions renormalized: the estimate of the optimum
    that averages the model's per-sample errors out; entries equal in every sample (the inpainted ones)
    stay exact. Measured with the bundled planner model (16 requests, 16 samples, 4 steps): its site lies
    0.13 from the free-site optimum (median) where the sample of least predicted t_f lies 0.33 away, and a
    warm solve from it in a 1 m box takes a median 4 SCvx iterations instead of 5 (docs/measurements.md)."""
    mean = np.where(np.all(samples == samples[0], axis=0), samples[0], np.mean(samples, axis=0))
    mean[:, L.Q] /= np.maximum(np.linalg.norm(mean[:, L.Q], axis=1, keepdims=True), 1e-9)
    return mean


class Sampling:
    """``candidates`` samples of one plan (a :class:`~difftraj_ros.planning.context.PlanContext`) from
    ``pipeline`` (a :class:`~difftraj_ros.diffusion.pipeline.TrajectoryPipeline`) with ``config``'s sampler,
    steps and seed; every method returns None when the plan was stopped."""

    def __init__(self, pipeline, config):
        self.pipeline, self.config = pipeline, config

    def site_hidden(self, context, init=None):
        """Samples ``(candidates, K, 17)`` conditioned on the state and vehicle with the site hidden, node 0 and
        the touchdown (site x, y free) inpainted, the risk map composed (the composition's candidates)."""
        return self.sample(context, context.problem, site_given=False, risk_map=context.risk_map, init=init)

    def site_given(self, context, site, init=None):
        """Samples ``(candidates, K, 17)`` conditioned on the state, vehicle and ``site (2,)``, node 0 and the
        touchdown inpainted (from ``init`` noised, see :meth:`sample`)."""
        return self.sample(context, context.at(site), site_given=True, init=init)

    def site_given_mean(self, context, site):
        """The :func:`ensemble_mean` of the :meth:`site_given` samples: the model's estimate of the optimum to
        ``site (2,)``."""
        samples = self.site_given(context, site)
        return None if samples is None else ensemble_mean(samples)

    def sample(self, context, problem, site_given, risk_map=None, init=None):
        """Samples ``(candidates, K, 17)`` of :func:`planner_sampler` for ``problem``; with ``init (K, 17)`` the
        reverse process runs its last ``replan_steps`` (at most ``steps``) steps from ``init`` noised."""
        config = self.config
        skip = 0 if init is None else config.steps - min(config.replan_steps, config.steps)
        count = config.steps - skip
        visited = iter(range(1, count + 2))

        def each_step(t, x):
            if t >= 0:
                context.report("sampling", min(next(visited), count), count)

        with context.timing("sampling"):
            sampler, options = planner_sampler(self.pipeline, config, problem, site_given, risk_map)
            return sampler.sample(config.candidates, sampler=config.sampler, steps=config.steps, seed=context.seed,
                                  callback=each_step, should_stop=context.stop, init=init, skip=skip, **options)

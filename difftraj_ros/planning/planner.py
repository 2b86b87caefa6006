"""The landing planner used by the ROS node: input checks, the site selection by name, and the fallback chain.

One call of :meth:`Planner.plan` turns a lander state ``(14,)`` (layout of :mod:`difftraj_ros.core.layout`) and a
:class:`~difftraj_ros.core.risk_map.RiskMap` into a :class:`~difftraj_ros.planning.plan.Plan`. The inputs are
checked once and become a :class:`~difftraj_ros.planning.context.PlanContext` (the state, the map, the problem
built once, the stop function, and what the steps leave behind). Then the **fallback chain** runs
(``PlannerConfig.fallback_chain``, printed in the node's startup line):

1. the site selection named by ``site_selection`` (:mod:`~difftraj_ros.planning.selections`: ``composition``,
   the paper's, the default; ``divert``; ``retrieval``), each one module;
2. if it accepts nothing, the ``fallback`` selection (``divert`` by default), planned without the model, so
   the plan is never worse than the planner without one (skipped when it is the selection, or ``none``);
3. with ``cold_start``, a **cold start** to the admissible cell nearest the divert's touchdown (below the
   lander when no divert ran) (:mod:`~difftraj_ros.planning.cold_start`); then failure.

A link that finds no refinement fits the deadline any more goes straight to the cold start, which keeps a
reserve of :data:`~difftraj_ros.planning.config.COLD_START_RESERVE_S`.

**Replanning.** ``plan(..., previous=plan)`` with the last accepted plan: when the state lies near
it (:func:`~difftraj_ros.planning.replan.locate`, within ``replan_tolerance``), the rest of it
(shifted in time: from the nearest time on, re-interpolated onto K nodes, t_f less the time flown)
is the start: the composition samples from it noised, the divert solves the previous plan's problem from it
first (:mod:`~difftraj_ros.planning.selections.divert`). A state far from the previous plan (or a plan nearly
flown) is planned fresh: :attr:`Plan.replan` says which, and why.

A deadline bounds the call: it is checked at every sampling step and before every SCvx iteration
(``TIMEOUT``); before each refinement the planner also checks that the previous one's duration, plus the
cold start's reserve, still fits. A caller's ``should_stop()`` is checked at the same points (``CANCELED``);
``progress(Progress)`` reports each stage. Terrain off the risk map is unknown and never a landing site. No
ROS import: :mod:`difftraj_ros.ros.planner_node` adapts messages.
"""

import dataclasses
import math
import time

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.timeline import remaining
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.cold_start import cold_start
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.context import PlanContext, Previous, Reporter, Stop
from difftraj_ros.planning.keep_out_request import keep_out_problems, mask_footprints, with_keep_outs
from difftraj_ros.planning.plan import Plan, PlanStatus, Progress
from difftraj_ros.planning.ranking import (
    condition_quantities,
    model_ranges,
    reachable_cells,
    state_quantities,
    training_ranges,
)
from difftraj_ros.planning.replan import locate
from difftraj_ros.planning.sampling import planner_sampler
from difftraj_ros.planning.selections import SITE_SELECTIONS, load
from difftraj_ros.planning.sites import landing_view
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.problem import Problem

__all__ = ["Plan", "PlanStatus", "Planner", "Progress"]


class Planner:
    """Plans landings with a :class:`~difftraj_ros.diffusion.pipeline.TrajectoryPipeline` and a
    :class:`~difftraj_ros.planning.config.PlannerConfig`; ``library``: the retrieval selection's
    :class:`~difftraj_ros.planning.retrieval.TrajectoryLibrary` (None: the bundled one, on first use)."""

    def __init__(self, pipeline, config=None, library=None):
        self.pipeline = pipeline
        self.config = config or PlannerConfig()
        self.horizon = pipeline.horizon
        self.training_ranges = model_ranges(pipeline.condition_scaler, self.config.range_margin) \
            or training_ranges(ProblemDistribution(), self.config.range_margin)
        self.selections = {name: load(SITE_SELECTIONS, name)(pipeline, self.config, library)
                           for name in self.config.fallback_chain}

    def warm_up(self):
        """Build the SCvx sub-problems (once per thread) and run the planner's sampler once."""
        problem = self.config.problem_for(Problem().x0, (0.0, 0.0), self.horizon)
        once = dataclasses.replace(self.config.scvx, max_iterations=1)
        for structure in (problem, problem.replace(landing_site=None)):
            solve(structure, settings=once)
        sampler, options = planner_sampler(self.pipeline, self.config, problem, site_given=False)
        sampler.sample(1, sampler=self.config.sampler, steps=2, seed=0, **options)

    # --- input checks -------------------------------------------------------------------------

    def check_state(self, state):
        """Reasons ``state (14,)`` cannot be planned from (empty list: fine)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (L.STATE_DIM,):
            return [f"state must have {L.STATE_DIM} entries, got shape {state.shape}"]
        if not np.all(np.isfinite(state)):
            return ["state has non-finite entries"]
        problems = []
        if abs(np.linalg.norm(state[L.Q]) - 1.0) > 1e-6:
            problems.append(f"attitude quaternion norm {np.linalg.norm(state[L.Q]):.6g} is not 1")
        m_dry = self.config.vehicle.get("m_dry", Problem.m_dry)
        if state[L.M] <= m_dry:
            problems.append(f"mass {state[L.M]:.6g} is not above the dry mass {m_dry:.6g}")
        if state[L.R_Z] <= 0.0:
            problems.append(f"altitude {state[L.R_Z]:.6g} is not above the ground")
        return problems

    def out_of_range(self, state):
        """Names of the state quantities outside the (widened) training range, with their values: the
        model's own (its training conditions' state entries) where its file records them, else Table 2's."""
        values = state_quantities(state) | condition_quantities(state)
        return [f"{name} = {values[name]:.3g} not in [{low:.3g}, {high:.3g}]"
                for name, (low, high) in self.training_ranges.items() if not low <= values[name] <= high]

    def uncovered(self, problem, risk_map):
        """Why ``risk_map`` holds no landing site reachable in ``problem`` (None: it does): no mapped
        cell lies in the landing box and, with a glideslope, under the start's cone."""
        cells, ok = reachable_cells(risk_map, problem)
        if ok.any():
            return None
        x_min, x_max, y_min, y_max = risk_map.extent
        mapped = f"risk map [{x_min:.4g}, {x_max:.4g}] x [{y_min:.4g}, {y_max:.4g}] m"
        box = self.config.landing_box
        if self.config.glideslope_deg and problem.box.contains(cells).any():   # the map covers the box: the cone
            x, y, altitude = (float(c) for c in problem.r0)
            radius = altitude / math.tan(math.radians(self.config.glideslope_deg))
            return (f"no cell centre of the {mapped} in the landing box lies under the {self.config.glideslope_deg:g} "
                    f"deg glideslope from the state: at altitude {altitude:.3g} a site must lie within about "
                    f"{radius:.3g} m of ({x:.3g}, {y:.3g})")
        return (f"{mapped} does not cover the reachable landing area (landing box [{box.x_min:g}, {box.x_max:g}] x "
                f"[{box.y_min:g}, {box.y_max:g}])")

    # --- the plan -----------------------------------------------------------------------------

    def plan(self, state, risk_map, seed=None, deadline_s=None, should_stop=None, progress=None, previous=None,
             keep_outs=None):
        """A :class:`Plan` from ``state (14,)`` over ``risk_map``; never raises on bad input.

        ``deadline_s``: wall-clock budget (s; None: ``config.deadline_s``); ``should_stop()``: asked
        at every sampling step and SCvx iteration, true ends the plan ``CANCELED``;
        ``progress(Progress)``: called at each stage; ``previous``: the last accepted :class:`Plan`
        (None: plan fresh), used only when ``state`` lies near it (module docstring); ``keep_outs``:
        :class:`~difftraj_ros.vehicle.problem.KeepOut` volumes the plan stays outside (None or empty: none;
        :mod:`~difftraj_ros.planning.keep_out_request`).
        """
        start = time.perf_counter()
        config = self.config
        deadline_s = config.deadline_s if deadline_s is None else float(deadline_s)
        keep_outs = tuple(keep_outs or ())
        problems = self.check_state(state) or keep_out_problems(state, keep_outs)
        if problems:
            return Plan(PlanStatus.INVALID_INPUT, "; ".join(problems))
        state = np.asarray(state, dtype=float)
        risk_map = landing_view(risk_map, config.landing_box)   # a map coarser than the box: resampled on it
        risk_map = mask_footprints(risk_map, keep_outs)   # no site inside a volume
        try:
            problem = with_keep_outs(config.problem_for(state, (0.0, 0.0), self.horizon), keep_outs)
        except ConfigError as exc:   # the whole landing box under the volumes
            return Plan(PlanStatus.INVALID_INPUT, f"keep-outs: {exc}")
        uncovered = self.uncovered(problem, risk_map)
        if uncovered:
            return Plan(PlanStatus.FAILED, uncovered)
        outside = self.out_of_range(state) if config.uses_model else []   # no model, no training range
        note = "state outside the model's training range (" + "; ".join(outside) + ")" if outside else ""
        if outside and config.out_of_range == "reject":
            return Plan(PlanStatus.INVALID_INPUT, note)
        rest, verdict = self._previous(previous, state, risk_map)
        context = PlanContext(state, risk_map, problem, config, config.seed if seed is None else int(seed),
                              Stop(start + deadline_s, should_stop), Reporter(start, progress), deadline_s,
                              rest, verdict)
        plan = self._run_chain(context, use_model=not outside)
        if note:
            plan.message = f"{plan.message}; {note}" if plan.message else note
        return plan

    def _run_chain(self, context, use_model):
        """The fallback chain (module docstring): the selection, the fallback without the model, the cold start."""
        for number, name in enumerate(self.config.fallback_chain):
            plan = self.selections[name].plan(context, use_model=use_model and number == 0)
            if plan is not None:
                return plan
            if context.exhausted:   # no refinement fits any more: the cold start's reserve is left
                break
        return cold_start(context) if self.config.cold_start else context.failed()

    def _previous(self, previous, state, risk_map):
        """``(rest, verdict)``: the :class:`~difftraj_ros.planning.context.Previous` rest of the plan ``previous``
        when ``state`` lies near it and its site is still admissible on ``risk_map``, else None; the verdict
        says which ('' without a previous plan)."""
        if previous is None:
            return None, ""
        tolerance = self.config.replan_tolerance
        if not previous.status.accepted or previous.trajectory is None:
            return None, "fresh: the previous plan was not accepted"
        if tolerance <= 0.0:
            return None, "fresh: replanning from the previous plan is off (replan_tolerance 0)"
        site = previous.trajectory[-1, L.R_XY]
        if not risk_map.contains(site) or risk_map.lookup(site) > self.config.risk_threshold:
            return None, "fresh: the previous plan's landing site is off the map or no longer admissible"
        location = locate(previous.trajectory, previous.t_f, state, tolerance)
        if not location.near:
            return None, location.describe(tolerance)
        guess, t_f = remaining(previous.trajectory, previous.t_f, location.elapsed, self.horizon)
        region = previous.site_region or (site[0], site[0], site[1], site[1])
        return Previous(guess, t_f, tuple(float(b) for b in region)), location.describe(tolerance)

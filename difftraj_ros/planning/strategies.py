"""The planner's strategies by name, as nav2 loads its planners: one table each, no string chains.

A **site selection** decides where a fresh plan lands and how it gets there; ``PlannerConfig.site_selection``
names one of :data:`SITE_SELECTIONS`. A **warm start** gives the ``divert`` selection's target
refinements their initial guess; ``PlannerConfig.warm_start`` names one of :data:`WARM_STARTS`. Each
class says which settings it reads and what it does (:meth:`describe`, the node's startup line); the
work is the :class:`~difftraj_ros.planning.planner.Planner`'s steps, called by name (this module
imports no planning step, so the configuration can validate against these tables).
"""


class Composition:
    """The paper's planner (the default): ``candidates`` diffusion samples with the site hidden, conditioned
    on the state and vehicle, the glideslope and the risk map composed by negation (``steps`` of
    ``sampler``, ``projection``), ranked with the risk as a constraint (``risk_threshold``) and the
    predicted t_f (or fuel) as the cost, the best refined warm with its site free in a safe box up to
    ``site_box_width`` wide (at most ``max_refinements``); then the no-model plan (``divert``)."""

    name = "composition"

    def uses_model(self, config):
        return True

    def describe(self, config):
        return (f"planning: composition, {config.candidates} diffusion samples ({config.sampler} {config.steps} "
                f"steps) ranked by predicted cost under risk <= {config.risk_threshold:g}, up to "
                f"{config.max_refinements} refined in safe boxes, then the divert")

    def plan(self, planner, request, trail, use_model):
        if not use_model:   # outside the model's range: the no-model plan, which needs no samples
            return planner.divert_and_targets(request, trail, use_model=False)
        return planner.compose_and_refine(request, trail)


class Retrieval:
    """The simple learned baseline: the ``candidates`` trajectories of the bundled library
    (:mod:`~difftraj_ros.planning.retrieval`) nearest in condition, refined nearest first as ``composition``
    refines its samples; then the no-model plan."""

    name = "retrieval"

    def uses_model(self, config):
        return False

    def describe(self, config):
        return (f"planning: retrieval, the {config.candidates} nearest dataset trajectories refined in safe boxes "
                f"(up to {config.max_refinements}), then the divert")

    def plan(self, planner, request, trail, use_model):
        return planner.retrieve_and_refine(request, trail)


class Divert:
    """A free-site SCvx solve first (the divert), then the admissible cells nearest to its site in safe
    boxes up to ``target_width`` wide, warm-started by ``warm_start`` (at most ``max_refinements``)."""

    name = "divert"

    def uses_model(self, config):
        return WARM_STARTS[config.warm_start].samples

    def describe(self, config):
        start = WARM_STARTS[config.warm_start].describe(config)
        return (f"planning: divert (free-site SCvx), then up to {config.max_refinements} targets warm-started "
                f"from {start}")

    def plan(self, planner, request, trail, use_model):
        return planner.divert_and_targets(request, trail, use_model)


class FromDivert:
    """The divert's solution (its trajectory, landing elsewhere) as every target's guess."""

    name = "divert"
    samples = False

    def describe(self, config):
        return "the divert"

    def guess(self, planner, request, trail, site, divert, use_model):
        return (divert.solution.trajectory, -1) if divert.solution is not None else (None, -1)


class FromSamples:
    """The best by defect of ``candidates`` samples conditioned on the state, vehicle and target cell."""

    name = "diffusion"
    samples = True

    def describe(self, config):
        return f"{config.candidates} diffusion samples ({config.sampler} {config.steps} steps)"

    def guess(self, planner, request, trail, site, divert, use_model):
        return planner.diffusion_guess(request, trail, site) if use_model else (None, -1)


class Cold:
    """No guess: SCvx's straight line."""

    name = "none"
    samples = False

    def describe(self, config):
        return "a straight line (cold)"

    def guess(self, planner, request, trail, site, divert, use_model):
        return None, -1


SITE_SELECTIONS = {cls.name: cls() for cls in (Composition, Divert, Retrieval)}
WARM_STARTS = {cls.name: cls() for cls in (FromSamples, FromDivert, Cold)}

"""The ``retrieval`` site selection, the simple learned baseline: the ``selection.retrieval.neighbours``
library trajectories nearest in condition (:mod:`~difftraj_ros.planning.retrieval`), ranked, and refined
nearest first as the composition refines its samples (one on risky ground in the box of the admissible cell
nearest its site). Nothing accepted: None, and the fallback chain goes on."""

from difftraj_ros.planning.refinement import rank, refine_in_order, target_for
from difftraj_ros.planning.retrieval import TrajectoryLibrary
from difftraj_ros.planning.selections import SiteSelection


class Retrieval(SiteSelection):
    """The nearest dataset trajectories refined in safe boxes; reads its own ``selection.retrieval.*``,
    ``risk_threshold`` and ``max_refinements``. The library is the planner's, else the bundled one (read on
    first use)."""

    @staticmethod
    def uses_model(config):
        return False

    @staticmethod
    def describe(config):
        return (f"retrieval, the {config.selection.retrieval.neighbours} nearest dataset trajectories refined in "
                f"safe boxes (up to {config.max_refinements})")

    def plan(self, context, use_model):
        with context.timing("sampling"):
            if self.library is None:
                self.library = TrajectoryLibrary.from_file()
            candidates = self.library.nearest(context.problem, self.config.selection.retrieval.neighbours)
        context.report("ranking", 1, 1)
        with context.timing("ranking"):
            rank(context, candidates)
        box_width = self.config.selection.retrieval.site_box_width
        placed = ((index, target_for(context, index, box_width)) for index in range(len(candidates)))
        return refine_in_order(context, ((index, target, lambda i=index: candidates[i])
                                         for index, target in placed if target is not None))

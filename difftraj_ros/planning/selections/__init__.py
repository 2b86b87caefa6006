"""Site selections by name, as nav2 loads a planner plugin: a name → ``("module:Class", summary)`` table, loaded
on use.

A **site selection** decides where a fresh plan lands and how it gets there (``PlannerConfig.site_selection``
names one of :data:`SITE_SELECTIONS`); a **warm start** gives the ``divert`` selection's target refinements
their initial guess (``selection.divert.warm_start``, one of :data:`WARM_STARTS`). The configuration validates
names against these tables without importing any algorithm, and its parameter descriptions are the
summaries (:func:`choices_text`); :func:`load` imports a class when a planner needs it. A new selection is
one module with a :class:`SiteSelection` subclass and one line in the table.
"""

import importlib
from typing import NamedTuple


class Entry(NamedTuple):
    """Where a named class lives (``"module:Class"``) and what it does, in a few words (the parameter help)."""

    target: str
    summary: str


SITE_SELECTIONS = {
    "composition": Entry("difftraj_ros.planning.selections.composition:Composition",
                         "the paper's: site-hidden samples scored one by one, the best of each landing region "
                         "refined in a safe box"),
    "divert": Entry("difftraj_ros.planning.selections.divert:Divert",
                    "free-site SCvx first, then safe boxes nearest its site"),
    "retrieval": Entry("difftraj_ros.planning.selections.retrieval:Retrieval",
                       "the nearest dataset trajectories refined in safe boxes"),
}
WARM_STARTS = {
    "diffusion": Entry("difftraj_ros.planning.selections.divert:FromSamples", "samples given the target"),
    "divert": Entry("difftraj_ros.planning.selections.divert:FromDivert", "the free-site solution"),
    "none": Entry("difftraj_ros.planning.selections.divert:Cold", "a straight line"),
}


def load(table, name):
    """The class that ``table`` (:data:`SITE_SELECTIONS` or :data:`WARM_STARTS`) names ``name``."""
    module, _, attribute = table[name].target.partition(":")
    return getattr(importlib.import_module(module), attribute)


def choices_text(table):
    """``name (summary), …`` of every entry of ``table``: a parameter's description of its choices."""
    return ", ".join(f"{name} ({entry.summary})" for name, entry in table.items())


class SiteSelection:
    """One site selection: built once per planner from its ``pipeline`` (a
    :class:`~difftraj_ros.diffusion.pipeline.TrajectoryPipeline`) and ``config`` (a ``PlannerConfig``);
    ``library``: the retrieval library where the planner was given one (None: the bundled one, on first use).

    A subclass says which settings it reads and what it does (:meth:`describe`, part of the node's startup
    line), whether it samples the model (:meth:`uses_model`) and plans (:meth:`plan`)."""

    def __init__(self, pipeline, config, library=None):
        self.pipeline, self.config, self.library = pipeline, config, library

    @staticmethod
    def uses_model(config):
        """Whether this selection samples the diffusion model with ``config``."""
        raise NotImplementedError

    @staticmethod
    def describe(config):
        """What this selection does with ``config``, in a few words."""
        raise NotImplementedError

    def plan(self, context, use_model):
        """The plan from ``context`` (a :class:`~difftraj_ros.planning.context.PlanContext`), sampling the model
        only if ``use_model``; None when nothing was accepted (the planner's fallback chain goes on)."""
        raise NotImplementedError

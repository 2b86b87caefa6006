"""Site selections as plugins (difftraj_ros.planning.selections): the name table, loading by name, a new
selection in one class and one table line, and the planner's explicit fallback chain."""

import subprocess
import sys

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.core.validation import ConfigError, flat_settings
from difftraj_ros.planning.config import DivertSelection, PlannerConfig
from difftraj_ros.planning.plan import PlanStatus
from difftraj_ros.planning.planner import Planner
from difftraj_ros.planning.selections import SITE_SELECTIONS, WARM_STARTS, Entry, SiteSelection, load
from difftraj_ros.planning.sites import targets
from difftraj_ros.ros.parameters import from_parameters
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem

RISKY = RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1)   # no admissible cell anywhere
SAFE = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
FAST = dict(candidates=4, max_refinements=2, deadline_s=120.0)


class NearestCell(SiteSelection):
    """A selection written as a contributor would: the admissible cell nearest below the lander, solved cold."""

    @staticmethod
    def uses_model(config):
        return False

    @staticmethod
    def describe(config):
        return "nearest cell, cold"

    def plan(self, context, use_model):
        cells = targets(context.risk_map, context.problem, self.config.risk_threshold, context.state[L.R_XY],
                        0.0, 1, 0.0)
        if not cells:
            return None
        attempt = context.solve(context.at(cells[0].anchor))
        return context.result(PlanStatus.OK, "", attempt, stage="nearest cell") if attempt.accepted else None


def test_every_table_entry_loads_a_class_of_its_kind():
    for name in SITE_SELECTIONS:
        assert issubclass(load(SITE_SELECTIONS, name), SiteSelection), name
    for name in WARM_STARTS:
        start = load(WARM_STARTS, name)
        assert isinstance(start.samples, bool) and start.describe(PlannerConfig()), name
    assert set(SITE_SELECTIONS) == {"composition", "divert", "retrieval"}
    assert set(WARM_STARTS) == {"diffusion", "divert", "none"}


def test_the_parameter_help_is_the_tables_summaries():
    declared = flat_settings(PlannerConfig())
    for name, table in (("site_selection", SITE_SELECTIONS), ("selection.divert.warm_start", WARM_STARTS)):
        text = declared[name][0].text
        assert all(f"{choice} ({entry.summary})" in text for choice, entry in table.items()), text


def test_the_configuration_validates_names_without_importing_a_selection():
    code = ("import sys; from difftraj_ros.planning.config import PlannerConfig; "
            "PlannerConfig(site_selection='divert'); "
            "print(sorted(m for m in sys.modules if m.startswith('difftraj_ros.planning.selections.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    with pytest.raises(ConfigError, match="site_selection"):
        PlannerConfig(site_selection="nearest")
    with pytest.raises(ConfigError, match="fallback"):
        PlannerConfig(fallback="cold")


def test_a_new_selection_is_one_class_and_one_table_line(planner_pipeline, monkeypatch):
    monkeypatch.setitem(SITE_SELECTIONS, "retrieval", Entry(f"{__name__}:NearestCell", "nearest cell"))   # the line
    config = PlannerConfig(**FAST, site_selection="retrieval", cold_start=False)
    plan = Planner(planner_pipeline, config).plan(Problem().x0, SAFE)
    assert plan.status == PlanStatus.OK and plan.stage == "nearest cell", plan.message
    problem = config.problem_for(Problem().x0, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= config.propagation_tolerance
    assert config.describe().startswith("planning: nearest cell, cold; fallback chain: retrieval -> divert")


@pytest.mark.parametrize("changes, chain", [
    ({}, "composition -> divert -> cold start"),
    ({"fallback": "none"}, "composition -> cold start"),
    ({"site_selection": "divert"}, "divert -> cold start"),
    ({"site_selection": "retrieval", "cold_start": False}, "retrieval -> divert;"),
    ({"fallback": "retrieval"}, "composition -> retrieval -> cold start"),
])
def test_the_fallback_chain_is_printed_in_the_startup_line(changes, chain):
    assert f"fallback chain: {chain}" in PlannerConfig(**changes).describe()


@pytest.mark.parametrize("fallback, cold_start, steps", [
    ("divert", True, ["composition", "divert", "divert's targets", "cold start"]),
    ("none", True, ["composition", "cold start"]),
    ("none", False, ["composition"]),
])
def test_the_plan_runs_the_configured_chain_in_order(planner_pipeline, fallback, cold_start, steps):
    config = PlannerConfig(**FAST, fallback=fallback, cold_start=cold_start)
    plan = Planner(planner_pipeline, config).plan(Problem().x0, RISKY)
    assert plan.status == PlanStatus.FAILED and len(plan.candidates) == 5   # the composition sampled first
    verdicts = {"composition": "no admissible landing site", "divert": "divert: landing risk 1",
                "divert's targets": "no admissible landing site", "cold start": "cold start: no mapped cell"}
    reasons = plan.message.split("; ")
    assert len(reasons) == len(steps) and all(r.startswith(verdicts[s]) for r, s in zip(reasons, steps)), plan.message


# --- settings per selection, and the old flat names ------------------------------------------------

def test_each_selection_reads_its_own_section():
    config = PlannerConfig(selection={"divert": {"target_width": 0.5}, "retrieval": {"neighbours": 3}})
    assert config.selection.divert.target_width == 0.5 and config.selection.divert.warm_start == "divert"
    assert config.selection.retrieval.neighbours == 3 and config.candidates == 16   # two meanings, two names
    assert config.selection.composition.site_box_width == config.selection.retrieval.site_box_width == 1.0
    assert "the 3 nearest" in PlannerConfig(site_selection="retrieval", selection=config.selection).describe()
    with pytest.raises(ConfigError, match="selection.divert.warm_start"):
        PlannerConfig(selection={"divert": {"warm_start": "noise"}})
    with pytest.raises(ConfigError, match="selection.bogus"):
        PlannerConfig(selection={"bogus": {}})


@pytest.mark.parametrize("old, value, new", [
    ("target_width", 0.5, {"divert": {"target_width": 0.5}}),
    ("warm_start", "diffusion", {"divert": {"warm_start": "diffusion"}}),
    ("site_box_width", 2.0, {"composition": {"site_box_width": 2.0}, "retrieval": {"site_box_width": 2.0}}),
])
def test_the_old_flat_names_still_work_with_a_deprecation_line(old, value, new):
    with pytest.warns(FutureWarning, match=f"'{old}' is deprecated: use 'selection"):
        aliased = PlannerConfig.from_mapping({old: value})
    assert aliased == PlannerConfig(selection=new) != PlannerConfig()


def test_a_new_name_given_beside_its_old_name_wins_and_ros_parameters_take_the_old_names():
    with pytest.warns(FutureWarning):
        both = PlannerConfig.from_mapping({"target_width": 0.5, "selection": {"divert": {"target_width": 0.1}}})
    assert both.selection.divert.target_width == 0.1
    with pytest.warns(FutureWarning, match="'warm_start' is deprecated"):
        _, config = from_parameters({"warm_start": "none", "selection.divert.target_width": 0.2})
    assert config.selection.divert == DivertSelection(target_width=0.2, warm_start="none")

"""The retrieval baseline (difftraj_ros.planning.retrieval): nearest dataset trajectories as warm starts."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.planning.retrieval import TrajectoryLibrary
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem


def library_of(problems):
    trajectories = np.stack([np.full((20, L.CHANNELS), float(i)) for i in range(len(problems))])
    return TrajectoryLibrary.from_solves(problems, trajectories)


def test_the_nearest_condition_comes_first_and_the_site_is_ignored(tmp_path):
    problems = [Problem(r0=(x, 0.0, 3.0), landing_site=None) for x in (-2.0, 0.0, 1.0, 2.0)]
    library = library_of(problems)
    query = Problem(r0=(0.9, 0.0, 3.0), landing_site=(3.0, -3.0))
    nearest = library.nearest(query, 3)
    assert nearest.shape == (3, 20, L.CHANNELS) and nearest.dtype == np.float64
    assert [row[0, 0] for row in nearest] == [2.0, 1.0, 3.0]   # x = 1, then 0, then 2
    again = TrajectoryLibrary.from_file(library.save(tmp_path / "lib.npz"))
    np.testing.assert_array_equal(again.nearest(query, 3), nearest)


def test_a_file_that_is_not_a_library_is_refused(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="not a trajectory library"):
        TrajectoryLibrary.from_file(tmp_path / "x.npz")


def test_the_retrieval_selection_plans_a_feasible_landing(planner_pipeline, obstacle_map):
    config = PlannerConfig(site_selection="retrieval", selection={"retrieval": {"neighbours": 4}}, deadline_s=120.0,
                           risk_threshold=0.2)
    plan = Planner(planner_pipeline, config).plan(Problem().x0, obstacle_map)
    assert plan.status.accepted, plan.message
    assert plan.candidates.shape == (4, 20, L.CHANNELS)   # the bundled library's nearest
    problem = config.problem_for(Problem().x0, plan.landing_site)
    assert final_error(problem, plan.trajectory, plan.t_f) <= config.propagation_tolerance
    assert obstacle_map.lookup(plan.landing_site) <= config.risk_threshold

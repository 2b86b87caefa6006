"""The planner's keep-out study (difftraj_ros.studies.keep_out_planner): its map, one request's methods, the report."""

import numpy as np
import pytest

from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.studies import keep_out_planner as study


def test_the_map_is_safe_only_around_the_touchdown():
    risk_map = study.site_map(np.array([1.0, -2.0]))
    assert risk_map.lookup(np.array([[1.0, -2.0]]))[0] == 0.0
    assert risk_map.lookup(np.array([[1.0 + 1.5 * study.SAFE_RADIUS, -2.0]]))[0] == 1.0


@pytest.fixture(scope="module")
def row(planner_pipeline):
    config = PlannerConfig(deadline_s=120.0)
    planner = Planner(planner_pipeline, config)
    (request,) = study.keep_out_requests(1, 3, config, "dome")
    state, touchdown, volume, problem = request
    assert problem.keep_outs == (volume,) and np.allclose(problem.landing_site, touchdown)
    row = study.evaluate_request(planner, *request, config.scvx)
    assert planner.selections["composition"].sampling.site_hidden.__name__ == "site_hidden"   # the control undone
    return row


def test_every_method_answers_and_the_control_samples_copies_of_one_trajectory(row):
    assert set(row["methods"]) == set(study.PLANNER_METHODS)
    planner, mean = row["methods"]["planner"], row["methods"]["mean"]
    assert sum(planner["sample_classes"].values()) == sum(mean["sample_classes"].values()) > 0
    assert max(mean["sample_classes"].values()) == sum(mean["sample_classes"].values())   # copies: one class
    for run in row["methods"].values():
        assert run["accepted"] == (run["t_f"] is not None)
    text = study.format_planner_report({"n": 1, "seed": 3, "shape": "dome", "rows": [row], "wall_s": 1.0})
    assert all(method in text for method in study.PLANNER_METHODS)

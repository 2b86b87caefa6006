"""The planner's samples judged one by one (difftraj_ros.studies.samples)."""

import json

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.studies.reporting import json_safe
from difftraj_ros.studies.samples import evaluate_samples, format_report, requests, roughness, write_figure


def test_roughness_is_the_sum_of_squared_second_differences():
    line = np.zeros((1, 20, 17))
    line[0, :, L.R] = np.linspace(0.0, 1.0, 20)[:, None] * np.array([1.0, -2.0, 3.0])
    bent = line.copy()
    bent[0, 10, 0] += 0.1   # one node off the line: second differences 0.1, -0.2, 0.1
    np.testing.assert_allclose(roughness(np.concatenate([line, bent])), [0.0, 0.06], atol=1e-12)


def test_hazard_requests_put_the_hazard_on_the_divert_touchdown():
    config = PlannerConfig()
    state, risk_map = requests(1, seed=3, config=config, hazard=True)[0]
    (plain_state, _), = requests(1, seed=3, config=config)
    np.testing.assert_array_equal(state, plain_state)
    assert risk_map.risk.max() == 1.0 and risk_map.lookup(np.asarray([state[L.R_XY]])).shape == (1,)


def test_the_study_judges_every_sample_against_the_refined_plan(planner_pipeline, tmp_path):
    planner = Planner(planner_pipeline, PlannerConfig())
    report = evaluate_samples(planner, n=1, seed=0)
    row, summary = report["rows"][0], report["summary"]
    assert row["baseline"]["status"] and summary["accepted"] + (not row["accepted"]) == 1
    if row["accepted"]:
        assert len(row["roughness_ratio"]) == len(row["samples"]) == planner.config.candidates
        assert 0.0 <= summary["risky_share"] <= 1.0 and summary["roughness_ratio_median"] > 0.0
    assert "requests" in format_report(report)
    assert write_figure(report, tmp_path / "samples.png", planner.config.risk_threshold).stat().st_size > 0
    for entry in report["rows"]:
        entry["risk_map"] = None
    json.dumps(json_safe(report))

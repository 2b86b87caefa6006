"""``difftraj mcap replan`` (difftraj_ros.ros.log_replan): a planner's log re-planned with the same code
and configuration reproduces its plans; a changed parameter shows up in the comparison."""

import array
import json

import numpy as np
import pytest
import torch
from planner_harness import Harness

from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros.log_replan import logged_attempts, replan, run
from difftraj_ros.ros.plan_log import configuration_msg
from difftraj_ros.vehicle.problem import Problem


@pytest.fixture
def planner_log(executor, ros_context, planner_pipeline, tmp_path, obstacle_map):
    """A planner's closed log of three attempts from states along a descent (the later ones replan from
    the previous plan) and one attempt without inputs; ``(path, the node's plans)``."""
    threads = torch.get_num_threads()
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path / "log", state_timeout_s=0.0)
    plans = [harness.planner.plan_now()]   # no inputs yet: NO_INPUT, nothing logged to re-plan
    harness.send_map(obstacle_map)
    for step in range(3):
        state = Problem().x0.copy()
        state[2] -= 0.05 * step
        harness.send_state(state)
        harness.settle()
        plans.append(harness.planner.plan_now())
    harness.planner.close_log()
    [path] = (tmp_path / "log").glob("*.mcap")
    yield path, plans
    torch.set_num_threads(threads)


def test_a_log_replanned_with_the_same_code_and_configuration_reproduces_its_plans(planner_log):
    path, plans = planner_log
    assert plans[0].status == PlanStatus.NO_INPUT and all(plan.status.accepted for plan in plans[1:])
    attempts = logged_attempts(path)
    assert [attempt.plan_id for attempt in attempts] == [2, 3, 4] and attempts[0].values["candidates"] == 16
    rows, paths, configured = replan(path)
    assert configured and [row["status"] for row in rows] == [row["status_logged"] for row in rows] == ["OK"] * 3
    for row, plan in zip(rows, plans[1:]):
        np.testing.assert_allclose(row["site"], plan.landing_site, atol=1e-9)
        assert row["site_difference"] <= 1e-9 and row["t_f_difference"] <= 1e-6, row
        assert row["trajectory_difference"] <= 1e-6 and row["t_f_logged"] == pytest.approx(plan.t_f, abs=1e-12)


def test_a_changed_parameter_shows_in_the_comparison_and_the_report_is_written(planner_log, tmp_path):
    path, _ = planner_log
    text = run(path, {"candidates": 4, "risk_threshold": 0.05}, tmp_path / "out")
    report = json.loads((tmp_path / "out" / "replan.json").read_text())
    assert report["overrides"] == {"candidates": 4, "risk_threshold": 0.05} and report["summary"]["attempts"] == 3
    assert max(row["trajectory_difference"] for row in report["attempts"]) > 1e-4
    assert (tmp_path / "out" / "replan.png").stat().st_size > 1000
    assert "| plan | logged | now |" in text and (tmp_path / "out" / "replan.md").read_text().startswith(str(path))


def test_the_logged_configuration_holds_rclpys_array_values_as_lists():
    """rclpy hands array parameters set through the service back as ``array.array``: logged as JSON lists."""
    values = {"composition.risk.nodes": array.array("q", [16, 17, 18]), "landing_box": array.array("d", [-4.0, 4.0]),
              "frame_id": "map"}
    assert json.loads(configuration_msg(values).data) == {"composition.risk.nodes": [16, 17, 18],
                                                          "landing_box": [-4.0, 4.0], "frame_id": "map"}

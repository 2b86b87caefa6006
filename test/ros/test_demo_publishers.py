"""The demo publishers (risk map and lander state): in-process with the ros_support fixtures, and
their ``main`` in a subprocess (exit codes, SIGTERM)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from difftraj_msgs.msg import LanderState
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_support import spin_until

from difftraj_ros.core.risk_map import RiskMap, load_obstacles, random_obstacle_field
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.ros.conversions import risk_map_from_msg, state_from_msg
from difftraj_ros.ros.interfaces import MAP_QOS, RISK_MAP
from difftraj_ros.ros.lander_state_publisher import LanderStatePublisher
from difftraj_ros.ros.risk_map_publisher import RiskMapPublisher
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

ROOT = Path(__file__).resolve().parents[2]
OBSTACLES = ROOT / "config" / "obstacles.json"
DEFAULT_PROBLEM = ROOT / "config" / "default_problem.json"


def parameters(**values):
    return [Parameter(name, value=value) for name, value in values.items()]


def subscribe(executor, message_type, topic, qos=10):
    """A listener node on ``executor``; returns the list its callback appends messages to."""
    node = Node("listener", context=executor.context)
    received = []
    node.create_subscription(message_type, topic, received.append, qos)
    executor.add_node(node)
    return received


def test_obstacles_file_is_a_valid_field():
    obstacles = load_obstacles(OBSTACLES)
    assert 3 <= len(obstacles) <= 4
    assert all(-4.0 <= o.h <= 4.0 and -4.0 <= o.k <= 4.0 for o in obstacles)
    risk = RiskMap.from_obstacles(obstacles)
    assert risk.lookup([0.0, 0.0]) < 0.05 and (risk.risk < 0.05).mean() > 0.3


def test_risk_map_reaches_a_late_subscriber(ros_context, executor):
    publisher = RiskMapPublisher(context=ros_context,
                                 parameter_overrides=parameters(obstacles_file=str(OBSTACLES)))
    executor.add_node(publisher)
    expected = RiskMap.from_obstacles(load_obstacles(OBSTACLES))
    early = subscribe(executor, OccupancyGrid, RISK_MAP, MAP_QOS)
    assert spin_until(executor, lambda: early)
    late = subscribe(executor, OccupancyGrid, RISK_MAP, MAP_QOS)
    assert spin_until(executor, lambda: late)
    for msg in (early[0], late[0]):
        assert msg.header.frame_id == "map"
        received = risk_map_from_msg(msg)
        np.testing.assert_allclose(received.origin, expected.origin)
        np.testing.assert_allclose(received.risk, expected.risk, atol=0.005)
    assert len(early) == 1  # period_s 0: published once


def test_risk_map_built_in_field_and_period(ros_context, executor):
    publisher = RiskMapPublisher(context=ros_context, parameter_overrides=parameters(seed=3, period_s=0.05,
                                                                                      frame_id="world"))
    executor.add_node(publisher)
    expected = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng(3)))
    np.testing.assert_array_equal(publisher.risk_map.risk, expected.risk)
    received = subscribe(executor, OccupancyGrid, RISK_MAP, MAP_QOS)
    assert spin_until(executor, lambda: len(received) >= 3)
    assert received[-1].header.frame_id == "world"


def test_risk_map_file_overrides_obstacles(ros_context, tmp_path):
    grid = RiskMap(np.linspace(0.0, 1.0, 12).reshape(3, 4), (1.0, 2.0), 0.5)
    grid.save(tmp_path / "map.npz")
    publisher = RiskMapPublisher(context=ros_context, parameter_overrides=parameters(
        risk_map_file=str(tmp_path / "map.npz"), obstacles_file=str(OBSTACLES)))
    np.testing.assert_array_equal(publisher.risk_map.risk, grid.risk)
    publisher.destroy_node()


@pytest.mark.parametrize("values, reason", [
    ({"obstacles_file": "/nonexistent/obstacles.json"}, "cannot read file"),
    ({"risk_map_file": "map.png"}, "unknown risk-map file type"),
    ({"period_s": -1.0}, "period_s: must lie in"),
    ({"seed": -1}, "seed: must be >= 0"),
])
def test_risk_map_bad_parameters(ros_context, values, reason):
    with pytest.raises(ConfigError, match=reason):
        RiskMapPublisher(context=ros_context, parameter_overrides=parameters(**values))


def test_risk_map_malformed_obstacles_file(ros_context, tmp_path):
    (tmp_path / "bad.json").write_text('[{"a": 1, "b": 1, "h": 0, "k": 0}]')
    with pytest.raises(ConfigError, match=r"bad.json\[0\]: missing required key 'alpha_deg'"):
        RiskMapPublisher(context=ros_context,
                         parameter_overrides=parameters(obstacles_file=str(tmp_path / "bad.json")))


def sampled_state(seed, index):
    """A Table 2 draw's initial state with the default vehicle's wet mass (what the stand-in publishes)."""
    x0 = ProblemDistribution().sample(problem_rng(seed, index)).x0
    x0[-1] = Problem.m_wet
    return x0


def test_sampled_states_are_ones_the_default_planner_accepts(ros_context, bundled_pipeline):
    # sample_seed 6 once published masses below the default dry mass (6.5 % of Table 2 draws), refused
    planner = Planner(bundled_pipeline, PlannerConfig())
    light = [i for i in range(200) if ProblemDistribution().sample(problem_rng(6, i)).m_wet <= Problem.m_dry]
    assert light   # the draws that were refused
    for index in light[:3]:
        publisher = LanderStatePublisher(context=ros_context, parameter_overrides=parameters(
            sample_seed=6, sample_index=index))
        assert planner.check_state(publisher.x0) == [], index
        publisher.destroy_node()


@pytest.mark.parametrize("values, expected", [
    ({}, Problem().x0),
    ({"problem_file": str(DEFAULT_PROBLEM)}, Problem.from_json(DEFAULT_PROBLEM).x0),
    ({"sample_seed": 7, "sample_index": 2}, sampled_state(7, 2)),
], ids=["default", "problem_file", "sampled"])
def test_lander_state_messages_convert_back(ros_context, executor, values, expected):
    publisher = LanderStatePublisher(context=ros_context, parameter_overrides=parameters(
        rate_hz=50.0, count=3, frame_id="world", **values))
    executor.add_node(publisher)
    np.testing.assert_array_equal(publisher.x0, expected)
    received = subscribe(executor, LanderState, "lander/state")
    assert spin_until(executor, lambda: len(received) >= 3)
    for msg in received:
        assert msg.header.frame_id == "world"
        np.testing.assert_allclose(state_from_msg(msg), expected, atol=1e-12)
    end = time.monotonic() + 0.2   # count 3: nothing more arrives
    spin_until(executor, lambda: time.monotonic() > end)
    assert len(received) == 3


@pytest.mark.parametrize("values, reason", [
    ({"rate_hz": 0.0}, "rate_hz: must lie in"),
    ({"count": -1}, "count: must be >= 0"),
    ({"sample_seed": -2}, "sample_seed: must be -1"),
    ({"sample_index": -1}, "sample_index: must be >= 0"),
    ({"sample_seed": 1, "problem_file": str(DEFAULT_PROBLEM)}, "not both"),
    ({"problem_file": "/nonexistent/problem.json"}, "cannot read file"),
])
def test_lander_state_bad_parameters(ros_context, values, reason):
    with pytest.raises(ConfigError, match=reason):
        LanderStatePublisher(context=ros_context, parameter_overrides=parameters(**values))


def run_main(module, *ros_args, signal_after=None, signum=signal.SIGTERM):
    """``python -m difftraj_ros.<module> --ros-args ...``: ``(exit code, output)``.

    ``signal_after``: seconds after the node's start-up log line to send ``signum`` (None: let it exit).
    """
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF", AMENT_PREFIX_PATH=sys.prefix, PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, "-m", f"difftraj_ros.ros.{module}", "--ros-args", *ros_args],
                               cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        first_line = ""
        if signal_after is not None:
            first_line = process.stdout.readline()   # the start-up log line
            time.sleep(signal_after)
            process.send_signal(signum)
        output, _ = process.communicate(timeout=30)
        return process.returncode, first_line + output
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.parametrize("module, ros_args, signum", [
    ("lander_state_publisher", ("-p", "rate_hz:=20.0"), signal.SIGTERM),
    ("risk_map_publisher", ("-p", f"obstacles_file:={OBSTACLES}"), signal.SIGTERM),   # no timer: an idle wait
    ("risk_map_publisher", ("-p", "period_s:=0.5"), signal.SIGINT),
], ids=["lander_state-SIGTERM", "risk_map-SIGTERM", "risk_map-SIGINT"])
def test_main_exits_cleanly_on_signal(module, ros_args, signum):
    code, output = run_main(module, *ros_args, signal_after=0.5, signum=signum)
    assert code == 0, output
    assert "publishing" in output


@pytest.mark.parametrize("module, ros_args, reason", [
    ("lander_state_publisher", ("-p", "rate_hz:=-2.0"), "rate_hz: must lie in"),
    ("risk_map_publisher", ("-p", "period_s:=1"), "expecting type 'DOUBLE'"),
])
def test_main_bad_parameter_exits_2(module, ros_args, reason):
    code, output = run_main(module, *ros_args)
    assert code == 2 and reason in output, output

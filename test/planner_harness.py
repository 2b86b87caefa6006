"""The planner node under test with a feeder/recorder node on one executor (shared by test/ros)."""

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from difftraj_msgs.msg import LanderState, Trajectory
from difftraj_msgs.msg import PlanStatus as PlanStatusMsg
from log_readers import read_everywhere
from nav_msgs.msg import OccupancyGrid
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_support import spin_until
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.interfaces import (
    CANDIDATE_MARKERS,
    DIAGNOSTICS,
    LANDER_STATE,
    MAP_QOS,
    PATH,
    PLAN_SERVICE,
    PLAN_STATUS,
    RISK_MAP,
    TRAJECTORY,
)
from difftraj_ros.ros.mcap_reader import has_footer
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.vehicle.problem import Problem

FAST = {"candidates": 16, "max_refinements": 3, "deadline_s": 120.0, "replan_rate_hz": 0.0,
        "site_selection": "composition", "risk_threshold": 0.2}   # the model picks the site: every stage runs


class Harness:
    """A PlannerNode plus a test node that feeds it and records what it publishes."""

    def __init__(self, executor, context, pipeline, tmp_path, **parameters):
        overrides = [Parameter(k, value=v) for k, v in {**FAST, "mcap_dir": str(tmp_path), **parameters}.items()]
        self.executor = executor
        self.planner = PlannerNode(pipeline=pipeline, context=context, parameter_overrides=overrides)
        self.node = Node("planner_test", context=context)
        self.received = {name: [] for name in ("trajectory", "status", "path", "markers", "diagnostics")}
        self.subscriptions = [
            self.node.create_subscription(msg_type, topic, self.received[name].append, 10)
            for name, msg_type, topic in (
                ("trajectory", Trajectory, TRAJECTORY), ("status", PlanStatusMsg, PLAN_STATUS), ("path", PathMsg, PATH),
                ("markers", MarkerArray, CANDIDATE_MARKERS), ("diagnostics", DiagnosticArray, DIAGNOSTICS))]
        self.state_pub = self.node.create_publisher(LanderState, LANDER_STATE, 10)
        self.map_pub = self.node.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
        self.client = self.node.create_client(Trigger, PLAN_SERVICE)
        executor.add_node(self.planner)
        executor.add_node(self.node)
        if self.planner.activated:
            self.wait_for_matching()

    def wait_for_matching(self, timeout=20.0):
        """Wait until every topic between the two nodes is matched: on a loaded machine matching takes
        seconds, and a volatile message sent before it is lost."""
        deadline = time.monotonic() + timeout
        while not (all(s.get_publisher_count() for s in self.subscriptions)
                   and self.state_pub.get_subscription_count() and self.map_pub.get_subscription_count()):
            assert time.monotonic() < deadline, "the planner and the test node did not match"
            time.sleep(0.01)

    def now(self):
        return self.node.get_clock().now().to_msg()

    def send_state(self, state=None, frame_id="map", stamp=None):
        msg = state if isinstance(state, LanderState) else messages.state_to_msg(
            Problem().x0 if state is None else state, stamp or self.now(), frame_id)
        self.state_pub.publish(msg)
        return msg

    def send_map(self, risk_map_or_msg):
        msg = risk_map_or_msg if isinstance(risk_map_or_msg, OccupancyGrid) else messages.risk_map_to_msg(
            risk_map_or_msg, self.now(), "map")
        self.map_pub.publish(msg)

    def settle(self, seconds=0.3):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def request_plan(self):
        assert self.client.wait_for_service(timeout_sec=5.0)
        future = self.client.call_async(Trigger.Request())
        assert spin_until(self.executor, future.done, timeout=300.0)
        self.settle(0.2)
        return future.result()

    def statuses(self):
        return [(PlanStatus(s.status), s.status_message) for s in self.received["status"]]


@pytest.fixture
def harness(executor, ros_context, planner_pipeline, tmp_path):
    """A planner node (the bundled model, FAST parameters, its log in tmp_path) with a feeder node.

    Afterwards every complete log the planner wrote must open in rosbags and in mcap.
    """
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path)
    yield harness
    harness.planner.close_log()
    for log in tmp_path.glob("*.mcap"):
        if has_footer(log):   # a file given up after a write fault is recovered, not read
            read_everywhere(log)

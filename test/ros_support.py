"""In-process rclpy test support: an isolated Context per test and spinning until a condition.

Isolation: discovery is OFF (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``: nodes of one process still
talk to each other) and every Context gets a domain id that ``domain_coordinator`` reserves
machine-wide, so parallel test processes never cross-talk.
"""

import os
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
os.environ.setdefault("AMENT_PREFIX_PATH", os.environ.get("VIRTUAL_ENV", ""))

import domain_coordinator  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402


@pytest.fixture
def ros_context():
    """An initialised ``rclpy.Context`` on a reserved domain id, shut down after the test."""
    with domain_coordinator.domain_id() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            yield context
        finally:
            context.try_shutdown()


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on ``ros_context``; nodes added to it are destroyed afterwards."""
    executor = SingleThreadedExecutor(context=ros_context)
    yield executor
    for node in executor.get_nodes():
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()


def spin_until(executor, condition, timeout=10.0):
    """Spin ``executor`` until ``condition()`` is true; returns it (False on timeout)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True

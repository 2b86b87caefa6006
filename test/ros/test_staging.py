"""Configuration staging (difftraj_ros.ros.staging, no ROS): sets staged at once, built on one planner
thread once per burst, in force between plans; a plan waits for every set staged before it; a failed
build with nothing newer is reported with the configuration in force."""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from difftraj_ros.ros.staging import Staging


class Node:
    """What a node keeps for the staging: the configuration in force, its builds and its failures."""

    def __init__(self, build_s=0.05, failing=()):
        self.worker = ThreadPoolExecutor(max_workers=1)
        self.plan_lock = threading.Lock()
        self.in_force, self.builds, self.failures, self.logged = ("initial", "planner of initial"), [], [], []
        self.build_s, self.failing = build_s, failing
        self.staging = Staging(self.worker.submit, lambda: self.in_force, self.put, self.plan_lock,
                               self.failures.append, self.logged.append, build=self.build)

    def build(self, configuration, base):
        time.sleep(self.build_s)   # a planner's warm-up takes this long
        self.builds.append(configuration)
        if configuration in self.failing:
            raise MemoryError("out of memory")
        return f"planner of {configuration}"

    def put(self, configuration, planner):
        self.in_force = (configuration, planner)

    def plan(self):
        """What a plan does first: the configuration it plans with."""
        with self.plan_lock:
            self.staging.await_sets()
            return self.in_force[0]


@pytest.fixture
def node():
    node = Node()
    yield node
    node.worker.shutdown(wait=True)


def test_a_burst_of_sets_is_built_at_most_twice_and_the_next_plan_uses_the_newest(node):
    for number in range(10):
        node.staging.stage(f"set {number}")   # returns at once: the services answer
    assert node.plan() == "set 9"
    assert len(node.builds) <= 2 and node.builds[-1] == "set 9"   # the one in progress, then the newest


def test_a_plan_waits_for_the_sets_staged_before_it_not_for_later_ones(node):
    node.build_s = 0.3
    node.staging.stage("before")
    with node.plan_lock:
        wanted = threading.Thread(target=node.staging.await_sets)
        wanted.start()
        time.sleep(0.05)
        node.staging.stage("after")   # staged while the plan waits
        wanted.join()
        assert node.in_force[0] == "before"   # this plan waited for "before" only
    assert node.plan() == "after"


def test_a_failed_build_with_nothing_newer_reports_the_configuration_in_force(node):
    node.failing, node.build_s = ("too big",), 0.3
    node.staging.stage("too big")
    assert node.plan() == "initial" and node.failures == ["initial"]
    assert node.logged and "MemoryError" in node.logged[0]
    node.staging.stage("too big")
    node.staging.stage("fine")   # staged during the failing build: its build decides, nothing is put back
    assert node.plan() == "fine" and node.failures == ["initial"]


def test_after_stop_a_build_in_progress_puts_nothing_in_force(node):
    node.build_s = 0.2
    node.staging.stage("late")
    node.staging.stop()
    node.worker.shutdown(wait=True)
    time.sleep(0.05)
    assert node.in_force[0] == "initial"


def test_the_planner_thread_runs_calls_in_order_and_hands_errors_back():
    from difftraj_ros.ros.staging import PlannerThread

    thread, seen = PlannerThread(), []
    futures = [thread.submit(seen.append, number) for number in range(5)]
    failing = thread.submit(lambda: 1 / 0)
    assert [future.result(timeout=5) for future in futures] == [None] * 5 and seen == list(range(5))
    with pytest.raises(ZeroDivisionError):
        failing.result(timeout=5)
    slow = thread.submit(time.sleep, 2.0)   # a build that cannot be interrupted
    begin = time.monotonic()
    thread.shutdown(0.1)   # returns: the daemon thread does not hold up the end of the process
    assert time.monotonic() - begin < 1.0 and not slow.done()


def test_configure_builds_on_the_planner_thread_and_puts_in_force_under_the_plan_lock(node):
    node.in_force = None   # unconfigured
    seen = []
    node.put = lambda configuration, planner: seen.append((configuration, planner, node.plan_lock.locked()))
    node.staging = Staging(node.worker.submit, lambda: node.in_force, node.put, node.plan_lock,
                           node.failures.append, node.logged.append, build=node.build)
    node.staging.put_in_force_now("configured")
    assert seen == [("configured", "planner of configured", True)] and node.builds == ["configured"]
    node.failing = ("broken",)
    with pytest.raises(MemoryError):   # configure fails with the build's own error
        node.staging.put_in_force_now("broken")

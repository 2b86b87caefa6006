"""The planner node's plan gate (difftraj_ros.ros.plan_gate, no ROS): one plan at a time, a waiting request
that must stop gives up, and the closing reason is one string, '' while the node takes requests."""

import threading
import time

from difftraj_ros.ros.plan_gate import LOCK_POLL_S, PlanGate


def test_one_plan_at_a_time_and_a_busy_request_without_wait_is_refused_at_once():
    gate = PlanGate()
    assert gate.idle() and gate.enter(wait=False)
    assert not gate.idle() and not gate.enter(wait=False)
    gate.leave()
    assert gate.idle() and gate.lock.acquire(blocking=False)   # the lock the staging shares
    gate.lock.release()


def test_a_waiting_request_gives_up_when_it_must_stop_and_enters_when_the_plan_ends():
    gate, stop = PlanGate(), threading.Event()
    assert gate.enter(wait=True)
    begin = time.monotonic()
    threading.Timer(0.1, stop.set).start()
    assert not gate.enter(wait=True, should_stop=stop.is_set)
    assert 0.1 <= time.monotonic() - begin < 0.1 + 20 * LOCK_POLL_S
    threading.Timer(0.1, gate.leave).start()
    assert gate.enter(wait=True, should_stop=lambda: False)   # the plan in progress ended
    gate.close("the node is deactivating")
    assert not gate.enter(wait=True)   # closing: a waiting request gives up too
    gate.leave()


def test_the_closing_reason_stops_requests_and_prefixes_their_message():
    gate = PlanGate()
    assert gate.closing == "" and not gate.stopped() and not gate.stopped(lambda: False)
    assert gate.stopped(lambda: True) and gate.stop_message("canceled") == "canceled"
    gate.close("the node is shutting down")
    assert gate.stopped() and gate.stopped(lambda: False)
    assert gate.stop_message("canceled") == "aborted: the node is shutting down (canceled)"
    gate.reopen()
    assert gate.closing == "" and not gate.stopped()

"""The ``planner/plan_landing`` action (difftraj_msgs/action/PlanLanding) of the planner node.

A goal plans once, from the goal's state (``use_state``: checked exactly as a ``lander/state``
message — frame, finiteness, quaternion, mass — and refused with the reason as INVALID_INPUT;
its stamp is not judged for staleness) or the latest ``lander/state``, within the goal's ``deadline_s`` (0: the
node's parameter); a negative or non-finite ``deadline_s`` is refused. Feedback follows the planner's stages
(sampling step k of n, ranking, refining k of n, cold start) with the elapsed time and the best
admissible candidate so far. The result is the plan's Trajectory (status and reason always set;
nodes only when accepted) and the planning time.

Goal queue ("queue up to N"): at most ``goal_queue`` goals are accepted and unfinished at a time
(the one planning included); one more is rejected at once (logged with the reason, at most once
a second). Accepted goals wait in order (status ACCEPTED) and execute one at a time: a goal's
execute callback starts the next one when it returns, so a burst holds at most one executor
thread and the goal, cancel and result services keep being served (their DDS queues hold
:data:`~difftraj_ros.ros.interfaces.ACTION_SERVICE_QOS`'s depth of requests).

Cancel is honoured within one sampling step or one SCvx iteration (the planner's
``should_stop``); a goal canceled while it waits ends canceled without planning. The cancel request
must be processed while a goal executes, so the action server has its own callback group and the
node runs on a multi-threaded executor (the ``planner`` console script does).

:meth:`PlanLandingServer.close` (deactivate, cleanup, shutdown) refuses new goals, stops the one
planning and aborts the waiting ones with a status (``CANCELED``, "aborted: <why>");
:meth:`PlanLandingServer.settled` says when every accepted goal's execute callback has returned
(its result is with the action server, which sends it to the client), so the node destroys the
server only then: :meth:`PlanLandingServer.retire` destroys it once the results are sent.
"""

import collections
import math
import threading
import time

from builtin_interfaces.msg import Duration
from difftraj_msgs.action import PlanLanding
from difftraj_msgs.msg import Trajectory
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType

from difftraj_ros.core.validation import bounded
from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros.interfaces import ACTION_SERVICE_QOS, PLAN_ACTION, own
from difftraj_ros.ros.plan_request import ExecuteRequest

REJECTION_LOG_PERIOD_S = 1.0   # rejected goals are logged at most once per period (a burst: one line)
RESULT_SEND_S = 0.2            # a result response this recent may still be in flight: the server stays that long
RETIRE_CHECK_S = 0.02          # how often a retiring server checks whether its results are sent


def duration_msg(seconds):
    """``builtin_interfaces/Duration`` of ``seconds`` (≥ 0)."""
    nanoseconds = max(int(round(seconds * 1e9)), 0)
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


class PlanLandingServer:
    """The action server on ``node``, which plans through ``node.execute(ExecuteRequest)`` (and nothing else).

    ``queue_limit()`` returns the node's ``goal_queue`` setting in force (read at each goal).
    """

    def __init__(self, node, queue_limit):
        self._node, self._queue_limit = node, queue_limit
        self._lock = threading.Lock()
        self._waiting = collections.deque()   # accepted goal handles, not yet executing, in order
        self._executing = False               # a goal's execute callback runs (or is scheduled)
        self._unfinished = 0                  # accepted goals whose execute callback has not returned
        self._closing = None                  # why goals are refused and stopped (close()), None while open
        self.last_result_at = -math.inf       # time.monotonic() when an execute callback last returned
        self._retire_timer = None             # retire(): the steady timer that destroys the server
        self.server = ActionServer(
            node, PlanLanding, own(PLAN_ACTION), execute_callback=self._execute, goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted, cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=MutuallyExclusiveCallbackGroup(), goal_service_qos_profile=ACTION_SERVICE_QOS,
            result_service_qos_profile=ACTION_SERVICE_QOS, cancel_service_qos_profile=ACTION_SERVICE_QOS)

    def close(self, reason):
        """Refuse new goals, stop the one planning and abort the waiting ones (``reason`` in their status)."""
        with self._lock:
            self._closing = reason
            waiting, self._waiting = list(self._waiting), collections.deque()
        for goal_handle in waiting:
            goal_handle.execute()   # each callback sees the closing reason and aborts at once

    def settled(self):
        """Whether every accepted goal's execute callback has returned (its result is with the server)."""
        with self._lock:
            return self._unfinished == 0

    def sent(self):
        """Whether every accepted goal's result is with the server and the last one has had
        :data:`RESULT_SEND_S` to leave."""
        return self.settled() and time.monotonic() >= self.last_result_at + RESULT_SEND_S

    def retire(self, reason, timeout_s, retired):
        """Destroy the server once every accepted goal's result is with it and :meth:`sent`, then call
        ``retired()``. On a single-threaded executor (the node composed into another process) the aborted
        goals' callbacks run only after the transition that closed the server returns: a steady timer
        destroys it then (within a few spins), or after ``timeout_s`` with a warning that their results
        are lost. :meth:`destroy` before that ends the wait."""
        deadline = time.monotonic() + timeout_s

        def check():
            if not self.sent() and time.monotonic() < deadline:
                return
            if not self.settled():
                self._node.get_logger().warning(f"{reason}: plan_landing goals still running after {timeout_s:g} s; "
                                                "their results are lost")
            self.destroy()
            retired()

        if self.sent():
            return check()
        self._retire_timer = self._node.create_timer(RETIRE_CHECK_S, check,
                                                     clock=Clock(clock_type=ClockType.STEADY_TIME))

    def destroy_when_sent(self):
        """Destroy the server once the last result has had :data:`RESULT_SEND_S` to leave (blocks that long
        at most: destroy_node, after shutdown settled the goals)."""
        time.sleep(max(self.last_result_at + RESULT_SEND_S - time.monotonic(), 0.0))
        self.destroy()

    def destroy(self):
        if self._retire_timer is not None:
            self._node.destroy_timer(self._retire_timer)
            self._retire_timer = None
        self.server.destroy()

    # --- the server's callbacks ----------------------------------------------------------------------

    def _on_goal(self, goal):
        with self._lock:
            if self._closing is not None:
                return self._reject(self._closing)
            if not (math.isfinite(goal.deadline_s) and goal.deadline_s >= 0.0):
                return self._reject(f"deadline_s {goal.deadline_s} is not >= 0")
            limit = self._queue_limit()
            if self._unfinished >= limit:
                return self._reject(f"busy: {self._unfinished} goals accepted and unfinished (goal_queue {limit})")
            self._unfinished += 1   # counted from acceptance: a burst cannot overfill the queue
            return GoalResponse.ACCEPT

    def _reject(self, reason):
        self._node.get_logger().warning(bounded(f"plan_landing goal refused: {reason}"),
                                        throttle_duration_sec=REJECTION_LOG_PERIOD_S)
        return GoalResponse.REJECT

    def _on_accepted(self, goal_handle):
        with self._lock:
            start_now = not self._executing or self._closing is not None
            if not start_now:
                self._waiting.append(goal_handle)
            elif self._closing is None:
                self._executing = True
        if start_now:
            goal_handle.execute()

    def _execute(self, goal_handle):
        start = time.perf_counter()
        try:
            if self._closing is not None:
                return self._unplanned(goal_handle, PlanStatus.CANCELED, f"aborted: {self._closing}", start)
            if goal_handle.is_cancel_requested:
                return self._unplanned(goal_handle, PlanStatus.CANCELED, "canceled before it planned", start)
            return self._plan(goal_handle, start)
        finally:
            with self._lock:
                self._unfinished -= 1
                self.last_result_at = time.monotonic()
                following = self._waiting.popleft() if self._waiting else None
                self._executing = following is not None
            if following is not None:
                following.execute()

    def _plan(self, goal_handle, start):
        goal = goal_handle.request

        def feedback(progress):
            goal_handle.publish_feedback(PlanLanding.Feedback(
                stage=progress.stage, step=progress.step, steps=progress.steps,
                elapsed=duration_msg(progress.elapsed_s), best_candidate=progress.best_candidate,
                best_score=progress.best_score))

        attempt = self._node.execute(ExecuteRequest(
            state_msg=goal.state if goal.use_state else None, deadline_s=goal.deadline_s or None,
            should_stop=lambda: goal_handle.is_cancel_requested, progress=feedback))
        self._finish(goal_handle, attempt.plan.status)
        return PlanLanding.Result(trajectory=attempt.trajectory,
                                  planning_time=duration_msg(time.perf_counter() - start))

    def _unplanned(self, goal_handle, status, message, start):
        trajectory = Trajectory(status=int(status), status_message=bounded(message))
        trajectory.header.stamp = self._node.get_clock().now().to_msg()
        self._finish(goal_handle, status)
        return PlanLanding.Result(trajectory=trajectory, planning_time=duration_msg(time.perf_counter() - start))

    def _finish(self, goal_handle, status):
        """The goal's terminal state: canceled on request, succeeded when accepted, else aborted."""
        if status == PlanStatus.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif status.accepted:
            goal_handle.succeed()
        else:
            goal_handle.abort()


class Retiring:
    """The action server of the node's last deactivate (:attr:`server`, None: none), until its goals' results
    are sent (:meth:`PlanLandingServer.retire`)."""

    def __init__(self):
        self.server = None

    def begin(self, server, reason, timeout_s):
        """Retire ``server`` (closed by ``reason``): destroyed once its results are sent, at most ``timeout_s``."""
        def retired():
            if self.server is server:
                self.server = None

        self.server = server
        server.retire(reason, timeout_s, retired)

    def settled(self):
        """Whether every goal the retiring server accepted has its result (True without one)."""
        return self.server is None or self.server.settled()

    def destroy(self, when_sent=False):
        """Destroy the retiring server now (activate: its results are sent by now or lost), or ``when_sent``
        (destroy_node, after shutdown settled its goals: the last response leaves first)."""
        server, self.server = self.server, None
        if server is not None and when_sent:
            server.destroy_when_sent()
        elif server is not None:
            server.destroy()

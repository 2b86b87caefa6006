"""The ``planner/plan_landing`` action (difftraj_msgs/action/PlanLanding) of the planner node.

A goal plans once, from the goal's state (``use_state``: checked exactly as a ``lander/state``
message — frame, finiteness, quaternion, mass — and refused with the reason as INVALID_INPUT;
its stamp is not judged for staleness) or the latest ``lander/state``, within the goal's ``deadline_s`` (0: the
node's parameter); a negative or non-finite ``deadline_s`` is refused. Feedback follows the planner's stages
(sampling step k of n, ranking, refining k of n, cold start) with the elapsed time and the best
admissible candidate so far. The result is the plan's Trajectory (status and reason always set;
nodes only when accepted) and the planning time.

Cancel is honoured within one sampling step or one SCvx iteration (the planner's
``should_stop``). The cancel request itself must be processed while the goal executes, so the
action server has its own callback group and the node runs on a multi-threaded executor (the
``planner`` console script does); on a single-threaded executor a cancel is seen only after the
plan. One plan runs at a time: a goal waits for a timer or service plan in progress.
"""

import math
import time

from builtin_interfaces.msg import Duration
from difftraj_msgs.action import PlanLanding
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros.interfaces import PLAN_ACTION
from difftraj_ros.ros.plan_request import ExecuteRequest


def duration_msg(seconds):
    """``builtin_interfaces/Duration`` of ``seconds`` (≥ 0)."""
    nanoseconds = max(int(round(seconds * 1e9)), 0)
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


class PlanLandingServer:
    """The action server on ``node``, which plans through ``node.execute(ExecuteRequest)`` (and nothing else)."""

    def __init__(self, node):
        self._node = node
        self.server = ActionServer(node, PlanLanding, PLAN_ACTION, execute_callback=self._execute,
                                   goal_callback=self._on_goal, cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=MutuallyExclusiveCallbackGroup())

    def destroy(self):
        self.server.destroy()

    def _on_goal(self, goal):
        if not (math.isfinite(goal.deadline_s) and goal.deadline_s >= 0.0):
            self._node.get_logger().warning(f"plan_landing goal refused: deadline_s {goal.deadline_s} is not >= 0")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle):
        goal = goal_handle.request
        start = time.perf_counter()

        def feedback(progress):
            goal_handle.publish_feedback(PlanLanding.Feedback(
                stage=progress.stage, step=progress.step, steps=progress.steps,
                elapsed=duration_msg(progress.elapsed_s), best_candidate=progress.best_candidate,
                best_score=progress.best_score))

        attempt = self._node.execute(ExecuteRequest(
            state_msg=goal.state if goal.use_state else None, deadline_s=goal.deadline_s or None,
            should_stop=lambda: goal_handle.is_cancel_requested, progress=feedback))
        if attempt.plan.status == PlanStatus.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif attempt.plan.status.accepted:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return PlanLanding.Result(trajectory=attempt.trajectory,
                                  planning_time=duration_msg(time.perf_counter() - start))

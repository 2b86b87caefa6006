"""A request to the planner node's one execute path, and what it did (no ROS import)."""

from dataclasses import dataclass
from typing import Callable, Optional

from difftraj_ros.planning.planner import Plan


@dataclass(frozen=True)
class ExecuteRequest:
    """One planning attempt: ``state_msg`` (a goal's own LanderState; None: the latest ``lander/state``),
    ``deadline_s`` (None: the parameter), ``should_stop()`` and ``progress(Progress)`` callbacks."""

    state_msg: object = None
    deadline_s: Optional[float] = None
    should_stop: Optional[Callable[[], bool]] = None
    progress: Optional[Callable[[object], None]] = None


@dataclass(frozen=True)
class ExecuteResult:
    """What :meth:`PlannerNode.execute` did: the plan, its Trajectory message and id (0: not run)."""

    plan: Plan
    trajectory: object
    plan_id: int

    def summary(self):
        """``plan <id>: <STATUS>`` and the plan's message, if any (the ``planner/plan`` service's reply)."""
        return f"plan {self.plan_id}: {self.plan.status.name}" + (f": {self.plan.message}" if self.plan.message else "")

"""The planner node's inputs: polled keep-last subscriptions, validation on take, staleness.

Flood-proof by construction: the two input subscriptions belong to a :class:`PolledGroup`, so
the executor never waits on them and never runs Python for a message; DDS keeps the newest
messages (state: the last :data:`STATE_DEPTH`, best effort; map: the last one, transient local)
and :meth:`InputCache.take` reads them when a plan starts and on the node's poll timer. A 1 kHz
``lander/state`` stream therefore costs the planning thread nothing but the DDS threads' work,
and a plan always judges the newest valid state.

Taken messages are judged newest first (:func:`check_state`, :func:`check_risk_map`): the first
valid one replaces the input's value; each invalid one newer than it is counted
(:mod:`rejections`) and remembered, so "no valid risk map" can say why. The same
:func:`check_state` judges an action goal's state. Times are node-clock nanoseconds; stamps are
judged against the node clock.
"""

import threading
from dataclasses import dataclass

from difftraj_msgs.msg import LanderState
from nav_msgs.msg import OccupancyGrid
from rclpy.callback_groups import CallbackGroup
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from difftraj_ros.core.validation import bounded, quoted
from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros import conversions
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros.rejections import RejectionCounter

STATE = "lander state"
RISK_MAP = "risk map"
# A state stream may run at IMU rate: keep only the last few messages (best effort, as sensor data),
# so a take finds the newest valid one even when the stream interleaves invalid messages.
STATE_DEPTH = 10
STATE_QOS = QoSProfile(depth=STATE_DEPTH, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)


class PolledGroup(CallbackGroup):
    """A callback group the executor never runs: its subscriptions are read with ``take``."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


def check_state(msg, frame_id):
    """State ``(14,)`` of LanderState ``msg`` in ``frame_id``; raises InvalidMessage (frame, finiteness,
    quaternion, mass) with the reason."""
    _check_frame(STATE, msg, frame_id)
    return conversions.state_from_msg(msg)


def check_risk_map(msg, frame_id, unknown_risk, max_cells=None):
    """RiskMap of OccupancyGrid ``msg`` in ``frame_id``; raises InvalidMessage with the reason.

    A map of more than ``max_cells`` cells (None: any size) is refused before it is converted: the
    planner's time and memory grow with the map (docs/planner_node.md, "Bounded inputs").
    """
    _check_frame(RISK_MAP, msg, frame_id)
    cells = msg.info.width * msg.info.height
    if max_cells is not None and cells > max_cells:
        raise conversions.InvalidMessage("OccupancyGrid.info", f"{msg.info.width} x {msg.info.height} = {cells} "
                                                               f"cells is more than max_risk_map_cells {max_cells}: "
                                                               "send a coarser map")
    return conversions.risk_map_from_msg(msg, unknown_risk=unknown_risk)


def _check_frame(what, msg, frame_id):
    if msg.header.frame_id != frame_id:
        raise conversions.InvalidMessage("header.frame_id", f"{what} is in frame {quoted(msg.header.frame_id)}, "
                                                            f"expected {frame_id!r}")


@dataclass(frozen=True)
class Taken:
    """A valid input: the message, its converted value and its arrival time (node clock ns; DDS's
    reception time, so a message that waited in the queue keeps the time it came)."""

    msg: object
    value: object
    arrival_ns: int


class InputCache:
    """The newest valid lander state and risk map of ``node``, taken from polled subscriptions.

    ``settings()`` returns the node's NodeSettings in force (frame, unknown risk, staleness
    limits); ``report(rejections)`` is told each rate-limited rejection report. Thread-safe.
    """

    def __init__(self, node, settings, report):
        self._node, self._settings, self._report = node, settings, report
        self._lock = threading.Lock()
        group = PolledGroup()
        self.subscriptions = {
            STATE: node.create_subscription(LanderState, names.LANDER_STATE, _never, STATE_QOS,
                                            callback_group=group),
            RISK_MAP: node.create_subscription(OccupancyGrid, names.RISK_MAP, _never, names.MAP_QOS,
                                               callback_group=group)}
        self.rejections = RejectionCounter(period_s=1.0)
        self._taken = {}      # what -> Taken (the newest valid)
        self._rejected = {}   # what -> reason the newest message was rejected (cleared by a valid one)

    def destroy(self):
        for subscription in self.subscriptions.values():
            self._node.destroy_subscription(subscription)
        self.subscriptions = {}

    def latest(self, what):
        """The :class:`Taken` newest valid ``what`` (STATE or RISK_MAP), or None."""
        return self._taken.get(what)

    def holds(self, *what):
        """Whether a valid input of each of ``what`` (default: both) has been taken."""
        return all(self._taken.get(one) is not None for one in what or (STATE, RISK_MAP))

    def take_for_attempt(self, goal_state_msg=None):
        """Take the newest inputs for one planning attempt: ``(state, None)`` with the :class:`Taken` state to
        plan from, or ``(None, (PlanStatus, reason))`` when the attempt cannot plan. The state is an action
        goal's own ``goal_state_msg`` when given (judged as a ``lander/state`` message, arrived now), else the
        newest valid one; with ``use_sim_time`` nothing plans before the first ``/clock``."""
        self.take()
        clock = self._node.get_clock()
        if clock.ros_time_is_active and clock.now().nanoseconds == 0:
            return None, (PlanStatus.NO_INPUT, "use_sim_time is true and no /clock has arrived yet")
        blocked = self.blocked(goal_state=goal_state_msg is not None)
        if blocked is not None:
            return None, blocked
        if goal_state_msg is None:
            return self._taken[STATE], None
        try:
            state = check_state(goal_state_msg, self._settings().frame_id)
        except conversions.InvalidMessage as exc:
            return None, (PlanStatus.INVALID_INPUT, f"goal state rejected: {exc}")
        return Taken(goal_state_msg, state, clock.now().nanoseconds), None

    def records(self, state, risk_map):
        """The log records ``(topic, msg, transient_local, arrival ns)`` of an attempt's inputs: the
        :class:`Taken` ``risk_map`` and ``state`` it plans from."""
        return [(self.subscriptions[RISK_MAP].topic_name, risk_map.msg, True, risk_map.arrival_ns),
                (self.subscriptions[STATE].topic_name, state.msg, False, state.arrival_ns)]

    def take(self):
        """Read the messages queued on each input and keep the newest valid one.

        Messages are judged newest first: each invalid one newer than the newest valid one is a
        counted rejection; messages older than a valid one are superseded, never judged.
        """
        reports = []
        with self._lock:
            for what, subscription in self.subscriptions.items():
                queued = []
                while len(queued) < STATE_DEPTH:
                    with subscription.handle:
                        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                    if taken is None:
                        break
                    queued.append(taken)
                for msg, info in reversed(queued):
                    accepted, report = self._accept(what, msg, self._arrival_ns(info))
                    if report is not None:
                        reports.append(report)
                    if accepted:
                        break
        for report in reports:
            self._report(report)

    def _arrival_ns(self, info):
        """When a message arrived, node clock ns: DDS's reception time (system clock) unless the node
        follows /clock, then the node's now."""
        clock = self._node.get_clock()
        received = info.get("received_timestamp") or 0
        return received if received and not clock.ros_time_is_active else clock.now().nanoseconds

    def revalidate_map(self):
        """Convert the current map again (after ``unknown_risk`` changed)."""
        with self._lock:
            current = self._taken.get(RISK_MAP)
            if current is not None:
                self._accept(RISK_MAP, current.msg, current.arrival_ns)   # a rejection is counted and reported later

    def due_reports(self):
        """Rejection reports whose period has passed (for the node's timer)."""
        return self.rejections.due()

    def _accept(self, what, msg, arrival_ns):
        """Judge one message: ``(accepted, rejection report to publish now or None)``."""
        settings = self._settings()
        try:
            if what == STATE:
                value = check_state(msg, settings.frame_id)
            else:
                value = check_risk_map(msg, settings.frame_id, settings.unknown_risk, settings.max_risk_map_cells)
        except conversions.InvalidMessage as exc:
            self._rejected[what] = bounded(exc)
            return False, self.rejections.reject(what, bounded(exc))
        self._taken[what] = Taken(msg, value, arrival_ns)
        self._rejected.pop(what, None)
        return True, None

    def blocked(self, goal_state=False):
        """Why the inputs cannot be planned from now: ``(PlanStatus, reason)``, or None.

        ``goal_state``: the state comes with the request (an action goal), so only the map is
        required and judged for staleness.
        """
        missing = [what for what in ((RISK_MAP,) if goal_state else (STATE, RISK_MAP)) if what not in self._taken]
        if missing:
            never = [what for what in missing if what not in self._rejected]
            reasons = ["no " + " and no ".join(never) + " received yet"] if never else []
            reasons += [f"no valid {what}: the last one received was rejected ({self._rejected[what]})"
                        for what in missing if what in self._rejected]
            return PlanStatus.NO_INPUT, "; ".join(reasons)
        settings = self._settings()
        now = self._node.get_clock().now().nanoseconds * 1e-9
        judged = [(RISK_MAP, settings.risk_map_timeout_s)]
        if not goal_state:   # a goal's own state is planned from as given
            judged.insert(0, (STATE, settings.state_timeout_s))
        for what, limit in judged:
            age = now - conversions.stamp_to_seconds(self._taken[what].msg.header.stamp)
            if limit > 0 and age > limit:
                return PlanStatus.STALE_INPUT, f"{what} stamp is {age:.3g} s old (limit {limit:g} s)"
            if limit > 0 and age < -limit:   # a clock off between the sender and this node, or a bad stamp
                return PlanStatus.STALE_INPUT, (f"{what} stamp is {-age:.3g} s in the future of the node clock "
                                                f"(limit {limit:g} s): the sender's clock or stamp is wrong")
        return None


def _never(msg):
    """The callback of a polled subscription (the executor never calls it)."""
    raise AssertionError("a polled subscription's callback ran")

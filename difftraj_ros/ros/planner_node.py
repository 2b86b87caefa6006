"""The ``planner`` ROS 2 lifecycle node: a planner server around :class:`planner.Planner`.

Lifecycle (``planner/get_state``, ``planner/change_state``; ``autostart`` (default true) runs
configure and activate at construction, so the console script just works):

- **configure** validates every parameter, loads the model (refusing non-finite weights or a
  horizon the composition does not fit), builds and warms up the planner, opens the MCAP log;
- **activate** creates the subscriptions, publishers, ``planner/plan`` service (std_srvs/Trigger),
  ``planner/plan_landing`` action (:mod:`planner_action`) and the replan timer;
- **deactivate** and **cleanup** undo them in reverse order; cleanup closes the log.

Interfaces (:mod:`interfaces`): subscribes ``lander/state`` and ``landing/risk_map``;
publishes ``planner/trajectory`` (accepted plans), ``planner/status`` (every attempt and input
rejection), ``planner/path``, ``planner/candidates``, ``planner/plan_candidates`` and
``/diagnostics``. Every attempt is logged (inputs and outputs, under their resolved names) to
one MCAP file per run (:mod:`plan_log`). A bad message, a failing plan or a failing log never
stops the node: it publishes a status instead. Rejected inputs are rate-limited (:mod:`rejections`).

Time: everything (replan timer, staleness, stamps, log times) uses the node clock, so with
``use_sim_time:=true`` the node follows ``/clock`` (``replay --clock``); while no ``/clock`` has
arrived, plans report ``NO_INPUT`` and ``/diagnostics`` says so. Before judging freshness a plan
takes every queued input message, so a long plan never makes the next one see an old state.
"""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from difftraj_msgs.msg import LanderState, PlanCandidates, Trajectory
from difftraj_msgs.msg import PlanStatus as PlanStatusMsg
from nav_msgs.msg import OccupancyGrid
from nav_msgs.msg import Path as PathMsg
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.checkpoint import ModelFileError
from difftraj_ros.planning.planner import Plan, Planner, PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros import plan_messages
from difftraj_ros.ros.parameter_handler import ParameterHandler, check_arguments
from difftraj_ros.ros.parameters import default_parameters
from difftraj_ros.ros.plan_log import PlanLog
from difftraj_ros.ros.planner_action import PlanLandingServer
from difftraj_ros.ros.rejections import RejectionCounter
from difftraj_ros.ros.runner import run_node

NODE_NAME = names.PLANNER_NODE
HOUSEKEEPING_PERIOD_S = 1.0   # steady timer: due rejection reports, the /clock watchdog
CONFIGURE_ERRORS = (ConfigError, ModelFileError, ValueError, TypeError, OSError)


class PlannerNode(LifecycleNode):
    """The planner node. ``pipeline`` is used while ``model_path`` is '' (tests share one loaded model).

    With ``autostart`` a configuration error raises at construction (ConfigError / ModelFileError).
    """

    def __init__(self, pipeline=None, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.configuration = None     # parameter_handler.Configuration in force (None: unconfigured)
        self.planner = self.log = None
        self.configure_error = None
        self.plan_lock = threading.Lock()   # one plan at a time (timer, service, action)
        # Every warm-up and plan runs on this one thread: SCvx caches its compiled sub-problem per
        # thread, so a plan from a fresh executor thread would otherwise compile inside its deadline.
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self._inputs = {}                   # what -> (msg, converted value, arrival ns on the node clock)
        self.plan_id = 0
        self.last_plan = None
        self.rejections = RejectionCounter(period_s=1.0)
        self._subs, self._pubs = {}, {}     # what activate creates (by role)
        self._service = self._action = self._housekeeping_timer = self.timer = None
        self._logged_map = None             # (log path, map msg) last written to the log
        self._log_fault_note = ""
        try:
            self.parameters = ParameterHandler(self, lambda: self.configuration, self._apply_configuration, pipeline)
        except ConfigError:
            self.destroy_node()
            raise
        self._autostarting = self.get_parameter("autostart").value
        if self._autostarting:
            self.trigger_configure()
            if self.configuration is None:
                error = self.configure_error
                self.destroy_node()
                raise error
            self.trigger_activate()
            self._autostarting = False

    # --- convenience views ----------------------------------------------------------------

    @property
    def settings(self):
        return self.configuration.settings

    def _latest(self, name, field):
        """Field 0 (message), 1 (converted value) or 2 (arrival, node clock ns) of the latest valid input."""
        entry = self._inputs.get(name)
        return None if entry is None else entry[field]

    @property
    def state_msg(self):
        return self._latest("lander state", 0)

    @property
    def state(self):
        return self._latest("lander state", 1)

    @property
    def state_received_ns(self):
        """Arrival time of the latest valid lander state, node clock ns (None: none yet)."""
        return self._latest("lander state", 2)

    @property
    def risk_map_msg(self):
        return self._latest("risk map", 0)

    @property
    def risk_map(self):
        return self._latest("risk map", 1)

    # --- lifecycle --------------------------------------------------------------------------

    def on_configure(self, state):
        try:
            configuration = self.parameters.configuration(self.parameters.values())
        except CONFIGURE_ERRORS as exc:
            self.configure_error = exc
            if not self._autostarting:   # with autostart the constructor raises it (one line at startup)
                self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.configure_error = None
        self.log = PlanLog(configuration.settings.mcap_dir, self._on_log_event)
        self._apply_configuration(configuration, ())
        config = configuration.config
        self.get_logger().info(
            f"planning with {config.candidates} candidates, {config.sampler} {config.steps} steps, "
            f"replan {configuration.settings.replan_rate_hz:g} Hz; log: {self.log.path or self.log.fault or 'off'}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        group = MutuallyExclusiveCallbackGroup()   # inputs are taken while a timer plan runs
        self._subs = {
            "lander state": self.create_subscription(LanderState, names.LANDER_STATE, self._on_state,
                                                     names.DEPTH, callback_group=group),
            "risk map": self.create_subscription(OccupancyGrid, names.RISK_MAP, self._on_risk_map, names.MAP_QOS,
                                                 callback_group=group)}
        for key, msg_type, topic in (("trajectory", Trajectory, names.TRAJECTORY),
                                     ("status", PlanStatusMsg, names.PLAN_STATUS), ("path", PathMsg, names.PATH),
                                     ("markers", MarkerArray, names.CANDIDATE_MARKERS),
                                     ("candidates", PlanCandidates, names.PLAN_CANDIDATES),
                                     ("diagnostics", DiagnosticArray, names.DIAGNOSTICS)):
            self._pubs[key] = self.create_publisher(msg_type, topic, names.DEPTH)
        self._service = self.create_service(Trigger, names.PLAN_SERVICE, self._on_plan_request)
        self._action = PlanLandingServer(self)
        self._housekeeping_timer = self.create_timer(HOUSEKEEPING_PERIOD_S, self._housekeeping,
                                                     clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._start_timer()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self._deactivate()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._deactivate()
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def _deactivate(self):
        with self.plan_lock:   # a plan in flight finishes (and is logged) first
            for timer in (self.timer, self._housekeeping_timer):
                if timer is not None:
                    self.destroy_timer(timer)
            if self._action is not None:
                self._action.destroy()
            if self._service is not None:
                self.destroy_service(self._service)
            for publisher in self._pubs.values():
                self.destroy_publisher(publisher)
            for subscription in self._subs.values():
                self.destroy_subscription(subscription)
            self._subs, self._pubs = {}, {}
            self._service = self._action = self._housekeeping_timer = self.timer = None

    def _cleanup(self):
        self.close_log()
        self.configuration = self.planner = None
        self._inputs = {}

    @property
    def activated(self):
        """Whether the node is active (its interfaces exist)."""
        return bool(self._pubs)

    # --- parameters -------------------------------------------------------------------------

    def _apply_configuration(self, configuration, changed):
        """Put a validated configuration in force (post-set, or configure): no-op when unconfigured."""
        if self.configuration is None and changed:
            return   # configure reads the parameters
        old = self.configuration
        torch.set_num_threads(configuration.settings.torch_threads)
        planner = self.planner
        if old is None or (configuration.config, configuration.pipeline) != (old.config, old.pipeline):
            planner = Planner(configuration.pipeline, configuration.config)
            # a changed cvxpy structure compiles now, not inside a plan's deadline
            self._worker.submit(planner.warm_up).result()
        with self.plan_lock:
            self.configuration, self.planner = configuration, planner
        if old is None:
            return
        if configuration.settings.mcap_dir != old.settings.mcap_dir:
            self.close_log()
            self.log = PlanLog(configuration.settings.mcap_dir, self._on_log_event)
        if configuration.settings.unknown_risk != old.settings.unknown_risk and self.risk_map_msg is not None:
            self._on_risk_map(self.risk_map_msg)
        if configuration.settings.replan_rate_hz != old.settings.replan_rate_hz and self.activated:
            self._start_timer()

    def _start_timer(self):
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.settings.replan_rate_hz > 0:
            self.timer = self.create_timer(1.0 / self.settings.replan_rate_hz, self._on_timer)

    # --- inputs -----------------------------------------------------------------------------

    def _on_state(self, msg):
        self._take_input("lander state", msg, messages.state_from_msg)

    def _on_risk_map(self, msg):
        unknown_risk = self.settings.unknown_risk
        self._take_input("risk map", msg, lambda m: messages.risk_map_from_msg(m, unknown_risk=unknown_risk))

    def _take_input(self, what, msg, convert):
        try:
            if msg.header.frame_id != self.settings.frame_id:
                raise messages.InvalidMessage("header.frame_id", f"{what} is in frame {msg.header.frame_id!r}, "
                                                                 f"expected {self.settings.frame_id!r}")
            value = convert(msg)
        except messages.InvalidMessage as exc:
            report = self.rejections.reject(what, str(exc))
            if report is not None:
                self._report_rejections(report)
            return
        self._inputs[what] = (msg, value, self.get_clock().now().nanoseconds)

    def _take_queued_inputs(self):
        """Run the callbacks of every input message already queued, so a plan sees the newest."""
        for what, sub in list(self._subs.items()):
            callback = self._on_state if what == "lander state" else self._on_risk_map
            for _ in range(names.DEPTH + 1):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                callback(taken[0])

    def _report_rejections(self, report):
        self.get_logger().warning(report.message)
        self._publish_diagnostics(DiagnosticStatus.WARN, report.message, {"rejected": report.count,
                                                                           "rejected_total": report.total})
        # plan_id 0: an input rejection is not a planning attempt
        status = self._status_msg(Plan(PlanStatus.INVALID_INPUT, report.message), 0.0, plan_id=0)
        self._pubs["status"].publish(status)
        self._log([(self._pubs["status"].topic_name, status, False, None)])

    def _housekeeping(self):
        for report in self.rejections.due():
            self._report_rejections(report)
        if self._waiting_for_clock():
            self._publish_diagnostics(DiagnosticStatus.WARN, "use_sim_time is true and no /clock has arrived: "
                                      "the replan timer and staleness wait for it (replay --clock)", {})

    def _waiting_for_clock(self):
        return self.get_clock().ros_time_is_active and self.get_clock().now().nanoseconds == 0

    def _blocked(self, state_msg):
        """Why the inputs cannot be planned from now (``(status, reason)``), or None."""
        if self._waiting_for_clock():
            return PlanStatus.NO_INPUT, "use_sim_time is true and no /clock has arrived yet"
        missing = [what for what in ("lander state", "risk map") if what not in self._inputs]
        if state_msg is not None and "lander state" in missing:
            missing.remove("lander state")
        if missing:
            return PlanStatus.NO_INPUT, "no " + " and no ".join(missing) + " received yet"
        now = self.get_clock().now().nanoseconds * 1e-9
        judged = [("risk map", self.risk_map_msg, self.settings.risk_map_timeout_s)]
        if state_msg is None:   # a goal's own state is planned from as given
            judged.insert(0, ("lander state", self.state_msg, self.settings.state_timeout_s))
        for what, msg, limit in judged:
            age = now - messages.stamp_to_seconds(msg.header.stamp)
            if limit > 0 and not -limit <= age <= limit:
                return PlanStatus.STALE_INPUT, f"{what} stamp is {age:.3g} s old (limit {limit:g} s)"
        return None

    # --- triggers ---------------------------------------------------------------------------

    def _on_timer(self):
        if self.plan_lock.acquire(blocking=False):   # busy: an action plan runs; this tick is skipped
            try:
                self.plan_locked()
            finally:
                self.plan_lock.release()

    def _on_plan_request(self, request, response):
        if not self.plan_lock.acquire(blocking=False):
            response.success, response.message = False, "busy: a plan is in progress"
            return response
        try:
            plan, _ = self.plan_locked()
        finally:
            self.plan_lock.release()
        response.success = plan.status.accepted
        response.message = f"plan {self.plan_id}: {plan.status.name}" + (f": {plan.message}" if plan.message else "")
        return response

    def plan_now(self, **options):
        """One planning attempt on the latest inputs (waits for a plan in progress); returns the Plan."""
        with self.plan_lock:
            return self.plan_locked(**options)[0]

    def plan_locked(self, state_msg=None, deadline_s=None, should_stop=None, progress=None):
        """One attempt, with :attr:`plan_lock` held by the caller; publishes and logs it.

        ``state_msg``: plan from this LanderState instead of the latest. Returns ``(Plan,
        Trajectory msg)`` (the message carries the status; nodes only when accepted).
        """
        self.plan_id += 1
        start = time.perf_counter()
        self._take_queued_inputs()
        blocked = self._blocked(state_msg)
        state_arrival = None
        if blocked is None and state_msg is not None:
            try:
                state = messages.state_from_msg(state_msg)
                state_arrival = self.get_clock().now().nanoseconds
            except messages.InvalidMessage as exc:
                blocked = PlanStatus.INVALID_INPUT, f"goal state rejected: {exc}"
        elif blocked is None:
            state_msg, state, state_arrival = self._inputs["lander state"]
        if blocked is not None:
            plan = Plan(*blocked)
        else:
            try:
                plan = self._worker.submit(self.planner.plan, state, self.risk_map, deadline_s=deadline_s,
                                           should_stop=should_stop, progress=progress).result()
            except Exception as exc:  # noqa: BLE001 -- the node keeps serving; the reason goes out
                plan = self._internal_error(exc)
        inputs = (state_msg, state_arrival) if blocked is None else (None, None)
        try:
            trajectory = self._publish(plan, start, inputs)
        except Exception as exc:  # noqa: BLE001
            plan = self._internal_error(exc)
            trajectory = self._publish(plan, start, (None, None))
        self.last_plan = plan
        return plan, trajectory

    def _internal_error(self, exc):
        self.get_logger().error(f"plan {self.plan_id} failed: {exc!r}")
        return Plan(PlanStatus.FAILED, f"internal error: {exc!r}")

    # --- outputs ----------------------------------------------------------------------------

    def _publish(self, plan, start, inputs):
        stamp = self.get_clock().now().to_msg()
        frame = self.settings.frame_id
        state_msg, state_arrival = inputs
        records = []
        if state_msg is not None:
            records.append((self._subs["lander state"].topic_name, state_msg, False, state_arrival))
            map_msg, _, map_arrival = self._inputs["risk map"]
            log_path = self.log.path if self.log is not None else None
            if self._logged_map != (log_path, map_msg):   # once per map and file
                records.append((self._subs["risk map"].topic_name, map_msg, True, map_arrival))
                self._logged_map = (log_path, map_msg)
        if len(plan.candidates) and plan.status != PlanStatus.CANCELED:   # a cancel is answered at once
            candidates = self._candidates_msg(plan, stamp)
            self._pubs["candidates"].publish(candidates)
            self._pubs["markers"].publish(messages.candidate_markers(
                np.nan_to_num(plan.candidates), plan.candidate_risks, stamp, frame, selected=plan.selected))
            if self.settings.log_candidates:
                records.append((self._pubs["candidates"].topic_name, candidates, False, None))
        trajectory = self.trajectory_msg(plan, stamp, state_msg)
        if plan.status.accepted:
            path = messages.path_msg(plan.trajectory, stamp, frame)
            self._pubs["trajectory"].publish(trajectory)
            self._pubs["path"].publish(path)
            records += [(self._pubs["trajectory"].topic_name, trajectory, False, None),
                        (self._pubs["path"].topic_name, path, False, None)]
        total = time.perf_counter() - start
        status = self._status_msg(plan, total)
        self._pubs["status"].publish(status)
        records.append((self._pubs["status"].topic_name, status, False, None))
        level = DiagnosticStatus.OK if plan.status.accepted else (
            DiagnosticStatus.WARN if plan.status in (PlanStatus.NO_INPUT, PlanStatus.STALE_INPUT, PlanStatus.CANCELED)
            else DiagnosticStatus.ERROR)
        self._publish_diagnostics(level, f"plan {self.plan_id}: {plan.status.name}"
                                  + (f": {plan.message}" if plan.message else ""),
                                  {"plan_id": self.plan_id, "t_f": plan.t_f, "landing_risk": plan.landing_risk,
                                   "scvx_iterations": plan.scvx_iterations, "time_sampling": plan.time_sampling,
                                   "time_ranking": plan.time_ranking, "time_refining": plan.time_refining,
                                   "time_total": total})
        self._log(records)
        return trajectory

    def trajectory_msg(self, plan, stamp, state_msg):
        """The Trajectory of ``plan`` (:func:`plan_messages.trajectory_msg`)."""
        return plan_messages.trajectory_msg(plan, self.plan_id, stamp, self.settings.frame_id, state_msg)

    def unplanned_trajectory_msg(self, status, message):
        """A Trajectory for an attempt that never planned (``status``, ``message``)."""
        return self.trajectory_msg(Plan(status, message), self.get_clock().now().to_msg(), None)

    def _candidates_msg(self, plan, stamp):
        return plan_messages.candidates_msg(plan, self.plan_id, stamp, self.settings.frame_id)

    def _status_msg(self, plan, total, plan_id=None):
        return plan_messages.status_msg(plan, self.plan_id if plan_id is None else plan_id,
                                        self.get_clock().now().to_msg(), self.settings.frame_id, total,
                                        note=self._log_fault_note)

    def _publish_diagnostics(self, level, message, values, name="planning"):
        publisher = self._pubs.get("diagnostics")
        if publisher is not None:
            stamp = self.get_clock().now().to_msg()
            publisher.publish(messages.plan_diagnostics(f"{NODE_NAME}: {name}", level, message, values, stamp))

    # --- MCAP log -----------------------------------------------------------------------------

    def _log(self, records):
        """Write one attempt's ``(topic, msg, transient_local, log time ns or None: now)`` records."""
        if self.log is not None:
            now = self.get_clock().now().nanoseconds
            self.log.write([(topic, msg, latched, now if t is None else t) for topic, msg, latched, t in records])

    def _on_log_event(self, kind, message):
        if kind == "error":
            self.get_logger().error(f"MCAP log: {message}", throttle_duration_sec=5.0)
            self._log_fault_note = f" [MCAP log: {message}]"
            self._publish_diagnostics(DiagnosticStatus.ERROR, message, {}, name="log")
        else:
            self.get_logger().info(f"MCAP log: {message}")
            self._log_fault_note = ""
            self._publish_diagnostics(DiagnosticStatus.OK, message, {}, name="log")

    def close_log(self):
        if self.log is not None:
            self.log.close()
            self.log = None

    def destroy_node(self):
        if self.activated:
            self._deactivate()
        self.close_log()
        self._worker.shutdown(wait=True)
        return super().destroy_node()


def main(argv=None):
    """Console script ``planner [--ros-args -p name:=value --params-file FILE]``; exit 2 on a bad start."""
    return run_node(PlannerNode, argv, check=lambda args: check_arguments(args, NODE_NAME, default_parameters()),
                    executor_factory=lambda context: MultiThreadedExecutor(num_threads=3, context=context))


if __name__ == "__main__":
    raise SystemExit(main())

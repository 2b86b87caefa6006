"""The ``planner`` ROS 2 lifecycle node: a thin planner server around :class:`planner.Planner` (docs/planner_node.md).

Lifecycle (``planner/change_state``: a transition the state does not offer is answered ``success=false``,
:mod:`lifecycle`; ``autostart``, default true, configures and activates at construction): **configure**
builds a validated configuration (:mod:`configuration`), loads the model, builds and warms up the planner and
opens the MCAP log; **activate** creates the inputs (:mod:`inputs`), outputs (:mod:`plan_outputs`), the
``planner/plan`` service, the ``planner/plan_landing`` action (:mod:`planner_action`) and the timers;
**deactivate** and **cleanup** undo them, after every request in flight has ended (:mod:`plan_gate`: new goals
refused, the plan in progress stopped within one sampling step or SCvx iteration, waiting goals aborted, the
action server destroyed once their results are sent, at most :data:`SETTLE_TIMEOUT_S`). Shutdown does the same
while the executor still spins (:meth:`PlannerNode.begin_shutdown`).

One path plans: the replan timer, the service and the action all call :meth:`PlannerNode.execute` (the plan
lock, the newest inputs judged, the plan on the planner thread of :mod:`staging`, then published and logged by
:mod:`node_log`); a bad message, a failing plan or a failing log never stops the node: it publishes a status.
Time is the node clock throughout (``use_sim_time``: :mod:`clock_watch` says when ``/clock`` is missing).
"""

import functools
import time

import torch
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from std_srvs.srv import Trigger

from difftraj_ros.core.validation import ConfigError, bounded
from difftraj_ros.diffusion.checkpoint import ModelFileError
from difftraj_ros.planning.planner import Plan, PlanStatus
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros.arguments import check_arguments
from difftraj_ros.ros.clock_watch import ClockWatch
from difftraj_ros.ros.inputs import RISK_MAP, InputCache
from difftraj_ros.ros.keep_out_input import MAX_KEEP_OUTS, KeepOutInput
from difftraj_ros.ros.lifecycle import refuse_unavailable_transitions
from difftraj_ros.ros.node_log import NodeLog
from difftraj_ros.ros.parameter_handler import ParameterHandler
from difftraj_ros.ros.parameters import default_parameters, parameter_help
from difftraj_ros.ros.plan_gate import LOCK_POLL_S, PlanGate
from difftraj_ros.ros.plan_log import configuration_msg
from difftraj_ros.ros.plan_outputs import PlanOutputs
from difftraj_ros.ros.plan_request import ExecuteRequest, ExecuteResult
from difftraj_ros.ros.planner_action import PlanLandingServer, Retiring
from difftraj_ros.ros.runner import node_help, refuse_second_node, run_node
from difftraj_ros.ros.staging import PlannerThread, Staging

NODE_NAME = names.PLANNER_NODE
USAGE = ("The planner node: lander/state (difftraj_msgs/LanderState) and landing/risk_map (nav_msgs/OccupancyGrid)\n"
         "in, planner/trajectory, planner/status, planner/path, planner/candidates, /diagnostics out; plans on\n"
         "the planner/plan service, the planner/plan_landing action and the replan timer; logs to MCAP.\n"
         "Lifecycle: planner/change_state. Documentation: docs/planner_node.md.")
POLL_PERIOD_S = 0.1           # steady timer: take the newest inputs, report due rejections
CONFIGURE_ERRORS = (ConfigError, ModelFileError, ValueError, TypeError, OSError)
SETTLE_TIMEOUT_S = 10.0       # deactivate waits this long at most for the goals' results to be with the server
WORKER_JOIN_S = 0.3           # destroy waits this long for the planner thread (a cvxpy build may run seconds)


class PlannerNode(LifecycleNode):
    """The planner node. ``pipeline`` is used while ``model_path`` is '' (tests share one loaded model).

    With ``autostart`` a configuration error raises at construction (ConfigError / ModelFileError).
    ``refuse_duplicate`` (the console script): another node of the same name in the graph, seen
    within :data:`~difftraj_ros.ros.runner.DISCOVERY_S` of construction, before activation, raises
    ConfigError (:func:`~difftraj_ros.ros.runner.refuse_second_node`).
    """

    def __init__(self, pipeline=None, refuse_duplicate=False, **node_options):
        super().__init__(NODE_NAME, **node_options)
        created = time.monotonic()
        refuse_unavailable_transitions(self)   # success=false, not an exception (rclpy 7.1: lifecycle.py)
        self.configuration = None     # configuration.Configuration in force (None: unconfigured)
        self.planner = None
        self._mcap = NodeLog(self, lambda: self.outputs)   # the MCAP log (its PlanLog: self.log)
        self.configure_error = None
        self.gate = PlanGate()        # one plan at a time (timer, service, action), and the closing reason
        self.plan_lock = self.gate.lock
        # Every warm-up, build and plan runs on this one thread: SCvx caches its compiled sub-problem per thread,
        # so a plan from a fresh executor thread would otherwise compile inside its deadline. Parameter sets are
        # staged for it to build, and put in force between plans (staging.py).
        self._worker = PlannerThread()
        self.staging = Staging(self._worker.submit, self._in_force, self._put_in_force, self.plan_lock,
                               self._revert_parameters, lambda message: self.get_logger().error(bounded(message)))
        # The plan triggers' own group: parameter and lifecycle services (the default group) answer while a plan runs.
        self._plan_group = MutuallyExclusiveCallbackGroup()
        self.plan_id = 0
        self.last_plan = None
        self.last_accepted = None   # the last accepted Plan, the next plan's `previous` (Planner.plan)
        self.inputs = self.outputs = self.keep_outs = None   # InputCache, PlanOutputs, KeepOutInput while active
        self._service = self._action = self._poll_timer = self.timer = None
        self._retiring = Retiring()   # the action server of the last deactivate, until its goals' results are sent
        self._destroyed = False       # destroy_node began: a build in progress puts nothing in force
        self._clock_watch = ClockWatch()   # with use_sim_time: a missing or stopped /clock
        try:
            self.parameters = ParameterHandler(self, lambda: self.configuration, self._apply_configuration, pipeline)
        except ConfigError:
            self.destroy_node()
            raise
        if refuse_duplicate:   # before configure, whose log lines would precede the one-line refusal
            refuse_second_node(self, created)
        self._autostarting = self.get_parameter("autostart").value
        if self._autostarting:
            self.trigger_configure()
            if self.configuration is None:
                error = self.configure_error
                self.destroy_node()
                raise error
            self.trigger_activate()
            self._autostarting = False

    @property
    def settings(self):
        return self.configuration.settings

    # --- lifecycle --------------------------------------------------------------------------------

    def on_configure(self, state):
        try:
            configuration = self.parameters.configuration(self.parameters.values())
        except CONFIGURE_ERRORS as exc:
            self.configure_error = exc
            if not self._autostarting:   # with autostart the constructor raises it (one line at startup)
                self.get_logger().error(bounded(f"configure failed: {exc}"))
            return TransitionCallbackReturn.FAILURE
        self.configure_error = None
        self._mcap.open(configuration.settings)
        self._apply_configuration(configuration, ())
        self.get_logger().info(f"{configuration.config.describe()}; replan {self.settings.replan_rate_hz:g} Hz; "
                               f"log: {self.log.path or self.log.fault or 'off'}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self._retiring.destroy()   # the last deactivate's goals: their results are sent by now or lost
        self.inputs = InputCache(self, lambda: self.settings, self._report_rejections)
        self.outputs = PlanOutputs(self, self.settings.frame_id, self.get_fully_qualified_name())
        self.keep_outs = KeepOutInput(self, lambda: (self.settings.frame_id, MAX_KEEP_OUTS), self.get_logger().warning)
        self.gate.reopen()
        self._service = self.create_service(Trigger, names.own(names.PLAN_SERVICE), self._on_plan_request,
                                            callback_group=self._plan_group)
        self._action = PlanLandingServer(self, lambda: self.settings.goal_queue)
        # its own group: on a multi-threaded executor the inputs are polled while a plan runs
        self._poll_timer = self.create_timer(POLL_PERIOD_S, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME),
                                             callback_group=MutuallyExclusiveCallbackGroup())
        self._start_timer()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self._deactivate("the node is deactivating")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._deactivate("the node is shutting down")
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def begin_shutdown(self):
        """Stop every request in flight (as deactivate does) while the executor still spins; returns
        :meth:`settled`, which the caller spins until (then :meth:`destroy_node`)."""
        self._stop_requests("the node is shutting down")
        return self.settled

    def settled(self):
        """Whether no plan runs and every accepted goal's result is with the action server."""
        return self.gate.idle() and (self._action is None or self._action.settled()) and self._retiring.settled()

    def _stop_requests(self, reason):
        """Refuse new goals, stop the plan in progress within one step or iteration, abort waiting goals."""
        self.gate.close(reason)
        if self._action is not None:
            self._action.close(reason)

    def _deactivate(self, reason):
        self._stop_requests(reason)
        if isinstance(self.executor, MultiThreadedExecutor):   # the goals' callbacks run meanwhile
            deadline = time.monotonic() + SETTLE_TIMEOUT_S
            while not self.settled() and time.monotonic() < deadline:
                time.sleep(LOCK_POLL_S)
        with self.plan_lock:   # the plan in flight has stopped (and is logged) first
            for timer in (self.timer, self._poll_timer):
                if timer is not None:
                    self.destroy_timer(timer)
            if self._service is not None:
                self.destroy_service(self._service)
            for part in (self.outputs, self.inputs, self.keep_outs):
                if part is not None:
                    part.destroy()
            action, self._action = self._action, None
            self._service = self._poll_timer = self.timer = None
            self.outputs = self.inputs = self.keep_outs = None
        if action is not None:
            self._retiring.begin(action, reason, SETTLE_TIMEOUT_S)

    def _cleanup(self):
        self.close_log()
        self.staging.clear()
        self.configuration = self.planner = None

    @property
    def activated(self):
        """Whether the node is active (its interfaces exist)."""
        return self.outputs is not None

    # --- parameters -------------------------------------------------------------------------------

    def _apply_configuration(self, configuration, changed):
        """Put a validated configuration in force: at configure now; after a set (post-set, on the
        executor) it is only staged (:class:`~difftraj_ros.ros.staging.Staging`) and the call returns at
        once: the next plan waits for its build."""
        if self.configuration is None:
            if not changed:   # configure (a set while unconfigured: configure reads the parameters)
                self.staging.put_in_force_now(configuration)
            return
        self.staging.stage(configuration)

    def _in_force(self):
        return (self.configuration, self.planner) if self.configuration is not None else None

    def _revert_parameters(self, in_force):
        """After a failed build: the parameters back to ``in_force``, unless a newer set came or the node goes."""
        sets = self.staging.sets
        self.parameters.put_back(in_force, lambda: sets == self.staging.sets and not self._destroyed)

    def settle_configuration(self):
        """Wait until every parameter set so far is in force; returns the :class:`Configuration`."""
        with self.plan_lock:
            self.staging.await_sets()
        return self.configuration

    def _put_in_force(self, configuration, planner):
        """Under the plan lock: ``configuration`` and its planner in force, with their effects on the node."""
        old = self.configuration
        self._configuration_msg = configuration_msg(configuration.values)   # logged with each plan's inputs
        torch.set_num_threads(configuration.settings.torch_threads)
        self.configuration, self.planner = configuration, planner
        if self.outputs is not None:
            self.outputs.frame_id = configuration.settings.frame_id
        if old is None:
            return
        if configuration.settings.log_settings() != old.settings.log_settings():
            self._mcap.open(configuration.settings)
        if configuration.settings.unknown_risk != old.settings.unknown_risk and self.inputs is not None:
            self.inputs.revalidate_map()
        if configuration.settings.replan_rate_hz != old.settings.replan_rate_hz and self.activated:
            self._start_timer()

    def _start_timer(self):
        if self.timer is not None:
            self.destroy_timer(self.timer)
        rate, group = self.settings.replan_rate_hz, self._plan_group
        self.timer = self.create_timer(1.0 / rate, self._on_timer, callback_group=group) if rate > 0 else None

    # --- inputs and housekeeping ------------------------------------------------------------------

    def _poll(self):
        self.inputs.take()
        for report in self.inputs.due_reports():
            self._report_rejections(report)
        self._watch_clock(time.monotonic())

    def _watch_clock(self, now):
        """With ``use_sim_time``: say why nothing is planned (a status with plan_id 0 and a WARN diagnostic)
        while no ``/clock`` has arrived, or while it has stopped and the replan timer waits for it."""
        clock = self.get_clock()
        if not clock.ros_time_is_active:
            return
        message = self._clock_watch.warning(clock.now().nanoseconds, now, self.settings.replan_rate_hz)
        if message is not None:
            self.outputs.publish_diagnostics(DiagnosticStatus.WARN, message, {})
            self._mcap.write([self.outputs.publish_status(Plan(PlanStatus.NO_INPUT, message), 0, 0.0)])

    def _report_rejections(self, report):
        self.get_logger().warning(report.message)   # bounded: Rejections.message
        if self.outputs is not None:
            self._mcap.write([self.outputs.publish_rejections(report, self._mcap.note())])

    # --- triggers: every one goes through execute -------------------------------------------------

    def _on_timer(self):
        self.execute(ExecuteRequest(), wait=False)   # busy (an action plan runs): this tick is skipped

    def _on_plan_request(self, request, response):
        attempt = self.execute(ExecuteRequest(), wait=False)
        if attempt is None:
            response.success, response.message = False, "busy: a plan is in progress"
        else:
            response.success, response.message = attempt.plan.status.accepted, bounded(attempt.summary())
        return response

    def plan_now(self, **request):
        """One planning attempt on the latest inputs (waits for a plan in progress); returns the Plan."""
        return self.execute(ExecuteRequest(**request)).plan

    def execute(self, request, wait=True):
        """One planning attempt for ``request`` (:class:`ExecuteRequest`), published and logged.

        Takes :attr:`plan_lock` itself: ``wait`` false returns None when another plan runs;
        ``wait`` true waits for it, unless ``request.should_stop()`` turns true first (then a
        CANCELED :class:`ExecuteResult` with plan_id 0, neither published nor logged).
        """
        if not self.gate.enter(wait, request.should_stop):
            if not wait:
                return None
            plan = Plan(PlanStatus.CANCELED, self.gate.stop_message("canceled while waiting for the plan in progress"))
            return ExecuteResult(plan, self.outputs.unplanned_trajectory_msg(plan.status, plan.message, 0), 0)
        try:
            return self._attempt(request)
        finally:
            self.gate.leave()

    def _attempt(self, request):
        try:
            self.staging.await_sets()   # every parameter set answered before this plan: built, in force
        except Exception as exc:  # noqa: BLE001 -- the node keeps serving with the configuration in force
            self.get_logger().error(bounded(f"parameters not put in force: {exc!r}"))
        self.plan_id += 1
        plan_id, start = self.plan_id, time.perf_counter()
        self._mcap.start_plan(self.settings.log_plan_limit_mib)
        state, blocked = self.inputs.take_for_attempt(request.state_msg)
        plan = Plan(*blocked) if blocked is not None else self._plan(request, state, plan_id)
        try:
            trajectory = self._publish(plan, plan_id, state.msg if state is not None else None, start)
        except Exception as exc:  # noqa: BLE001
            plan = self._internal_error(plan_id, exc)
            trajectory = self._publish(plan, plan_id, None, start)
        self.last_plan = plan
        if plan.status.accepted:   # the next attempt starts from it when its state lies near it
            self.last_accepted = plan
        return ExecuteResult(plan, trajectory, plan_id)

    def _plan(self, request, state, plan_id):
        """Log the inputs, then plan from ``state`` (:class:`~difftraj_ros.ros.inputs.Taken`) on the planner thread."""
        risk_map = self.inputs.latest(RISK_MAP)
        volumes, keep_out_record = self.keep_outs.current()[0], self.keep_outs.log_record()
        self._mcap.write([(self.resolve_topic_name(names.own(names.CONFIGURATION)), self._configuration_msg, True,
                           None)])   # once per file and configuration: what `difftraj mcap replan` plans with
        self._mcap.write(self.inputs.records(state, risk_map) + ([keep_out_record] if keep_out_record else []),
                         capped=True)
        try:
            plan = self._worker.submit(self.planner.plan, state.value, risk_map.value,
                                       deadline_s=request.deadline_s,
                                       should_stop=lambda: self.gate.stopped(request.should_stop),
                                       progress=request.progress, previous=self.last_accepted,
                                       keep_outs=volumes).result()
        except Exception as exc:  # noqa: BLE001 -- the node keeps serving; the reason goes out
            plan = self._internal_error(plan_id, exc)
        if plan.status == PlanStatus.CANCELED:
            plan.message = self.gate.stop_message(plan.message)
        return plan

    def _internal_error(self, plan_id, exc):
        self.get_logger().error(bounded(f"plan {plan_id} failed: {exc!r}"))
        return Plan(PlanStatus.FAILED, bounded(f"internal error: {exc!r}"))

    def _publish(self, plan, plan_id, state_msg, start):
        """Publish and log an attempt's outputs; the status last, so it carries this attempt's log fault."""
        trajectory, records = self.outputs.publish_plan(plan, plan_id, state_msg, self.settings.log_candidates)
        self._mcap.write(records, capped=True)
        total = time.perf_counter() - start
        note = self._mcap.note(self.settings.log_plan_limit_mib)
        self._mcap.write([self.outputs.publish_status(plan, plan_id, total, note)])
        self.outputs.publish_outcome(plan, plan_id, total)
        return trajectory

    # --- MCAP log ---------------------------------------------------------------------------------

    @property
    def log(self):
        """The :class:`~difftraj_ros.ros.plan_log.PlanLog` in use (None: unconfigured)."""
        return self._mcap.plan_log

    def close_log(self):
        self._mcap.close()

    def destroy_node(self):
        self._destroyed = True
        self.staging.stop()
        if self.activated:
            self._deactivate("the node is shutting down")
        self._retiring.destroy(when_sent=True)   # shutdown settled its goals first: their last response leaves
        self.close_log()
        self._worker.shutdown(WORKER_JOIN_S)
        return super().destroy_node()


def main(argv=None):
    """Console script ``planner [--ros-args -p name:=value --params-file FILE]``; exit 2 on a bad start."""
    return run_node(functools.partial(PlannerNode, refuse_duplicate=True), argv,
                    check=lambda args: check_arguments(args, NODE_NAME, default_parameters()),
                    executor_factory=lambda context: MultiThreadedExecutor(num_threads=3, context=context),
                    help_text=lambda: node_help(NODE_NAME, USAGE, parameter_help()))


if __name__ == "__main__":
    raise SystemExit(main())

"""The ``planner`` ROS 2 lifecycle node: a thin planner server around :class:`planner.Planner`.

Lifecycle (``planner/get_state``, ``planner/change_state``; ``autostart`` (default true) runs
configure and activate at construction, so the console script just works). A transition, by id
or label, that the current state does not offer is answered ``success=false``:

- **configure** validates every parameter, loads the model (refusing non-finite weights or a
  horizon the composition does not fit), builds and warms up the planner, opens the MCAP log;
- **activate** creates the inputs (:mod:`inputs`), outputs (:mod:`plan_outputs`), the
  ``planner/plan`` service (std_srvs/Trigger), the ``planner/plan_landing`` action
  (:mod:`planner_action`), the input poll timer and the replan timer;
- **deactivate** and **cleanup** undo them in reverse order; cleanup closes the log. First every
  request in flight ends: new goals are refused, the plan in progress stops within one sampling
  step or SCvx iteration (``CANCELED``, "aborted: the node is deactivating"), waiting goals are
  aborted with that status, and the action server is destroyed only once every accepted goal's
  result is with it (at most :data:`SETTLE_TIMEOUT_S`). Shutdown (SIGINT/SIGTERM in
  :func:`~difftraj_ros.ros.runner.run_node`) does the same while the executor still spins
  (:meth:`PlannerNode.begin_shutdown`).

One path plans: the replan timer, the service and the action all call :meth:`PlannerNode.execute`
with a :class:`~difftraj_ros.ros.plan_request.ExecuteRequest`; it takes the plan lock, takes the
newest inputs, judges them, plans on the planner thread, publishes, and logs (inputs at the
start, outputs after, the status last so it carries this attempt's log fault). A bad message, a
failing plan or a failing log never stops the node: it publishes a status instead.

Time: everything (replan timer, staleness, stamps, log times) uses the node clock, so with
``use_sim_time:=true`` the node follows ``/clock`` (``replay --clock``); while no ``/clock`` has
arrived, plans report ``NO_INPUT`` and ``/diagnostics`` says so.
"""

import functools
import threading
import time

import torch
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from difftraj_ros.core.validation import ConfigError, bounded
from difftraj_ros.diffusion.checkpoint import ModelFileError
from difftraj_ros.planning.planner import Plan, PlanStatus
from difftraj_ros.ros import conversions
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros.arguments import check_arguments
from difftraj_ros.ros.inputs import RISK_MAP, STATE, InputCache, check_state
from difftraj_ros.ros.keep_out_input import MAX_KEEP_OUTS, KeepOutInput
from difftraj_ros.ros.parameter_handler import ParameterHandler, parameter_help
from difftraj_ros.ros.parameters import default_parameters
from difftraj_ros.ros.plan_log import PlanLog, configuration_msg
from difftraj_ros.ros.plan_outputs import PlanOutputs
from difftraj_ros.ros.plan_request import ExecuteRequest, ExecuteResult
from difftraj_ros.ros.planner_action import PlanLandingServer
from difftraj_ros.ros.runner import node_help, run_node
from difftraj_ros.ros.staging import PlannerThread, Staging, built

NODE_NAME = names.PLANNER_NODE
USAGE = ("The planner node: lander/state (difftraj_msgs/LanderState) and landing/risk_map (nav_msgs/OccupancyGrid)\n"
         "in, planner/trajectory, planner/status, planner/path, planner/candidates, /diagnostics out; plans on\n"
         "the planner/plan service, the planner/plan_landing action and the replan timer; logs to MCAP.\n"
         "Lifecycle: planner/change_state. Documentation: docs/planner_node.md.")
POLL_PERIOD_S = 0.1           # steady timer: take the newest inputs, report due rejections
CLOCK_WARNING_PERIOD_S = 1.0  # how often the status and /diagnostics say that /clock is missing or stopped
CLOCK_STALL_S = 1.0           # sim time unchanged this long (steady s) with a replan rate: /clock has stopped
CONFIGURE_ERRORS = (ConfigError, ModelFileError, ValueError, TypeError, OSError)
LOCK_POLL_S = 0.02            # how often a request waiting for the plan in progress checks should_stop
SETTLE_TIMEOUT_S = 10.0       # deactivate waits this long at most for the goals' results to be with the server
# The console script looks this long (from construction, before configure: its log lines would precede the
# one-line refusal) for a node of its own name: on the loaded 2 cores another process's node took 2-3 s to
# appear in the graph.
DISCOVERY_S = 3.0
WORKER_JOIN_S = 0.3           # destroy waits this long for the planner thread (a cvxpy build may run seconds)
RESULT_SEND_S = 0.2           # a result response this recent may still be in flight: the server stays that long


class PlannerNode(LifecycleNode):
    """The planner node. ``pipeline`` is used while ``model_path`` is '' (tests share one loaded model).

    With ``autostart`` a configuration error raises at construction (ConfigError / ModelFileError).
    ``refuse_duplicate`` (the console script): another node of the same name in the graph, seen
    within :data:`DISCOVERY_S` of construction, before activation, raises ConfigError (as nav2
    refuses to start twice under one name: both would plan every request under one name).
    """

    def __init__(self, pipeline=None, refuse_duplicate=False, **node_options):
        super().__init__(NODE_NAME, **node_options)
        created = time.monotonic()
        # A transition id that is not valid in the current state is answered success=false (rclpy would raise).
        # rclpy has no public hook for it (Jazzy): LifecycleNode creates its change_state service itself and that
        # service's callback raises for a transition the state machine does not offer, so the node wraps it.
        self._rcl_change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state
        self.configuration = None     # parameter_handler.Configuration in force (None: unconfigured)
        self.planner = self.log = None
        self.configure_error = None
        self.plan_lock = threading.Lock()   # one plan at a time (timer, service, action): see execute
        # Every warm-up and plan runs on this one thread: SCvx caches its compiled sub-problem per
        # thread, so a plan from a fresh executor thread would otherwise compile inside its deadline.
        self._worker = PlannerThread()
        # Parameter sets staged for the planner thread to build and put in force between plans (staging.py).
        self.staging = Staging(self._worker.submit, self._in_force, self._put_in_force, self.plan_lock,
                               self._revert_parameters, lambda message: self.get_logger().error(bounded(message)))
        # The plan triggers' own group: parameter and lifecycle services (the default group) are
        # answered while a plan runs.
        self._plan_group = MutuallyExclusiveCallbackGroup()
        self.plan_id = 0
        self.last_plan = None
        self.last_accepted = None   # the last accepted Plan, the next plan's `previous` (Planner.plan)
        self.inputs = self.outputs = None   # InputCache and PlanOutputs while active
        self.keep_outs = None                # KeepOutInput (landing/keep_outs) while active
        self._service = self._action = self._poll_timer = self.timer = None
        self._retiring = None         # the action server of the last deactivate, until its goals' results are sent
        self._closing = None          # why requests in flight are being stopped (deactivate, shutdown), or None
        self._destroyed = False       # destroy_node began: a build in progress puts nothing in force
        self._clock_warned_at = 0.0
        self._clock_seen = (None, 0.0)   # (node clock ns, steady time it first read so): a stopped /clock
        try:
            self.parameters = ParameterHandler(self, lambda: self.configuration, self._apply_configuration, pipeline)
        except ConfigError:
            self.destroy_node()
            raise
        if refuse_duplicate:   # before configure, whose log lines would precede the one-line refusal
            self._refuse_duplicate(created + DISCOVERY_S)
        self._autostarting = self.get_parameter("autostart").value
        if self._autostarting:
            self.trigger_configure()
            if self.configuration is None:
                error = self.configure_error
                self.destroy_node()
                raise error
        if self._autostarting:
            self.trigger_activate()
            self._autostarting = False

    def _refuse_duplicate(self, until):
        """Raise ConfigError (after destroying this node) when another node of this name is in the graph
        (discovery looked until monotonic time ``until``)."""
        me = (self.get_name(), self.get_namespace())
        while True:
            if self.get_node_names_and_namespaces().count(me) > 1:   # the graph lists this node too
                fqn = self.get_fully_qualified_name()
                domain = self.context.get_domain_id()
                self.destroy_node()
                raise ConfigError("node", f"another node named {fqn} is already running in ROS domain {domain}: "
                                          "stop it, or start this one under another name (--ros-args -r __node:=NAME "
                                          "or -r __ns:=/NAMESPACE: its topics, services and action move with it)")
            if time.monotonic() >= until:
                return
            time.sleep(0.05)

    # --- views of the inputs ----------------------------------------------------------------------

    @property
    def settings(self):
        return self.configuration.settings

    def _latest(self, what, field):
        taken = self.inputs.latest(what) if self.inputs is not None else None
        return None if taken is None else getattr(taken, field)

    @property
    def state_msg(self):
        return self._latest(STATE, "msg")

    @property
    def state(self):
        return self._latest(STATE, "value")

    @property
    def state_received_ns(self):
        """When the latest valid lander state arrived, node clock ns (None: none yet)."""
        return self._latest(STATE, "arrival_ns")

    @property
    def risk_map_msg(self):
        return self._latest(RISK_MAP, "msg")

    @property
    def risk_map(self):
        return self._latest(RISK_MAP, "value")

    @property
    def rejections(self):
        """The input rejection counter (:class:`~difftraj_ros.ros.rejections.RejectionCounter`)."""
        return self.inputs.rejections

    # --- lifecycle --------------------------------------------------------------------------------

    def _on_change_state(self, request, response):
        transitions = self._state_machine.available_transitions   # (id, label, start, ..., goal, ...)
        wanted = request.transition
        known = (any(label == wanted.label for _, label, *_ in transitions) if wanted.label
                 else any(transition_id == wanted.id for transition_id, *_ in transitions))
        if not known:
            self.get_logger().warning(
                f"change_state refused: transition {wanted.label or wanted.id} is not available in state "
                f"{self._state_machine.current_state[1]!r} (available: {', '.join(t[1] for t in transitions)})")
            response.success = False
            return response
        return self._rcl_change_state(request, response)

    def on_configure(self, state):
        try:
            configuration = self.parameters.configuration(self.parameters.values())
        except CONFIGURE_ERRORS as exc:
            self.configure_error = exc
            if not self._autostarting:   # with autostart the constructor raises it (one line at startup)
                self.get_logger().error(bounded(f"configure failed: {exc}"))
            return TransitionCallbackReturn.FAILURE
        self.configure_error = None
        self.log = self._open_log(configuration.settings)
        self._apply_configuration(configuration, ())
        config = configuration.config
        self.get_logger().info(
            f"{config.describe()}; replan {configuration.settings.replan_rate_hz:g} Hz; "
            f"log: {self.log.path or self.log.fault or 'off'}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        if self._retiring is not None:   # the last deactivate's goals: their results are sent by now or lost
            self._retiring.destroy()
            self._retiring = None
        self.inputs = InputCache(self, lambda: self.settings, self._report_rejections)
        self.outputs = PlanOutputs(self, self.settings.frame_id, self.get_fully_qualified_name())
        self.keep_outs = KeepOutInput(self, lambda: (self.settings.frame_id, MAX_KEEP_OUTS), self.get_logger().warning)
        self._closing = None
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
        if not self.plan_lock.acquire(blocking=False):
            return False
        self.plan_lock.release()
        return all(action is None or action.settled() for action in (self._action, self._retiring))

    def _stop_requests(self, reason):
        """Refuse new goals, stop the plan in progress within one step or iteration, abort waiting goals."""
        self._closing = reason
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
            self._retire(action, reason)

    def _retire(self, action, reason):
        """Destroy the action server once every accepted goal's result is with it and sent. On a
        single-threaded executor (the node composed into another process) the aborted goals' callbacks
        run only after this transition returns: a steady timer destroys the server then (within a few
        spins), or after :data:`SETTLE_TIMEOUT_S` with a warning that their results are lost."""
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        holder = []

        def sent():
            return action.settled() and time.monotonic() >= action.last_result_at + RESULT_SEND_S

        def check():
            if self._retiring is not action:   # destroyed meanwhile (activate, destroy_node)
                self.destroy_timer(holder[0])
                return
            if not sent() and time.monotonic() < deadline:
                return
            if not action.settled():
                self.get_logger().warning(f"{reason}: plan_landing goals still running after {SETTLE_TIMEOUT_S:g} s; "
                                          "their results are lost")
            if holder:
                self.destroy_timer(holder[0])
            action.destroy()
            self._retiring = None

        self._retiring = action
        if sent():
            return check()
        holder.append(self.create_timer(LOCK_POLL_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME)))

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
                planner = self._worker.submit(built, configuration, None).result()
                with self.plan_lock:
                    self._put_in_force(configuration, planner)
            return
        self.staging.stage(configuration)

    def _in_force(self):
        return (self.configuration, self.planner) if self.configuration is not None else None

    def _revert_parameters(self, in_force):
        """Set every parameter that differs from the ``in_force`` configuration's value back to it, so that
        what is read back is what plans use (the set that failed to build was already answered). On the
        executor (a one-shot steady timer in the default group, as the parameter services), so that the
        put-back never interleaves with a set; not when another set arrived meanwhile (its build decides)."""
        sets = self.staging.sets
        holder = []

        def put_back():
            self.destroy_timer(holder[0])
            back = [Parameter(name, value=value) for name, value in in_force.values.items()
                    if self.get_parameter(name).value != value]
            if back and sets == self.staging.sets and not self._destroyed:
                names = ", ".join(parameter.name for parameter in back)
                self.get_logger().error(f"parameters put back to the values in force: {names}")
                self.set_parameters_atomically(back)

        holder.append(self.create_timer(0.0, put_back, clock=Clock(clock_type=ClockType.STEADY_TIME)))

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
            self.close_log()
            self.log = self._open_log(configuration.settings)
        if configuration.settings.unknown_risk != old.settings.unknown_risk and self.inputs is not None:
            self.inputs.revalidate_map()
        if configuration.settings.replan_rate_hz != old.settings.replan_rate_hz and self.activated:
            self._start_timer()

    def _start_timer(self):
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.settings.replan_rate_hz > 0:
            self.timer = self.create_timer(1.0 / self.settings.replan_rate_hz, self._on_timer,
                                           callback_group=self._plan_group)

    # --- inputs and housekeeping ------------------------------------------------------------------

    def _poll(self):
        self.inputs.take()
        for report in self.inputs.due_reports():
            self._report_rejections(report)
        self._watch_clock(time.monotonic())

    def _watch_clock(self, now):
        """With ``use_sim_time``: say why nothing is planned (a status with plan_id 0 and a WARN diagnostic,
        at most every :data:`CLOCK_WARNING_PERIOD_S`) while no ``/clock`` has arrived, or while it has not
        advanced for :data:`CLOCK_STALL_S` and the replan timer waits for it."""
        clock = self.get_clock()
        if not clock.ros_time_is_active:
            return
        ns = clock.now().nanoseconds
        if ns != self._clock_seen[0]:
            self._clock_seen = (ns, now)
        stalled = now - self._clock_seen[1]
        if now - self._clock_warned_at < CLOCK_WARNING_PERIOD_S:
            return
        if ns == 0:
            message = ("use_sim_time is true and no /clock has arrived: the replan timer and staleness wait for "
                       "it (replay --clock)")
        elif stalled >= CLOCK_STALL_S and self.settings.replan_rate_hz > 0:
            message = (f"use_sim_time is true and /clock has not advanced for {stalled:.3g} s (stopped at "
                       f"{ns * 1e-9:.9g} s): the replan timer waits for it")
        else:
            return
        self._clock_warned_at = now
        self.outputs.publish_diagnostics(DiagnosticStatus.WARN, message, {})
        self._log([self.outputs.publish_status(Plan(PlanStatus.NO_INPUT, message), 0, 0.0)])

    def _report_rejections(self, report):
        self.get_logger().warning(report.message)   # bounded: Rejections.message
        if self.outputs is not None:
            self._log([self.outputs.publish_rejections(report, self._log_fault_note())])

    def _waiting_for_clock(self):
        return self.get_clock().ros_time_is_active and self.get_clock().now().nanoseconds == 0

    def _blocked(self, request):
        """Why ``request`` cannot be planned now: ``(status, reason)``, or None."""
        if self._waiting_for_clock():
            return PlanStatus.NO_INPUT, "use_sim_time is true and no /clock has arrived yet"
        return self.inputs.blocked(goal_state=request.state_msg is not None)

    # --- triggers: every one goes through execute -------------------------------------------------

    def _on_timer(self):
        self.execute(ExecuteRequest(), wait=False)   # busy (an action plan runs): this tick is skipped

    def _on_plan_request(self, request, response):
        attempt = self.execute(ExecuteRequest(), wait=False)
        if attempt is None:
            response.success, response.message = False, "busy: a plan is in progress"
            return response
        plan = attempt.plan
        response.success = plan.status.accepted
        message = f"plan {attempt.plan_id}: {plan.status.name}" + (f": {plan.message}" if plan.message else "")
        response.message = bounded(message)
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
        if not wait:
            if not self.plan_lock.acquire(blocking=False):
                return None
        else:
            while not self.plan_lock.acquire(timeout=LOCK_POLL_S):
                if self._stopped(request):
                    message = self._stop_message("canceled while waiting for the plan in progress")
                    plan = Plan(PlanStatus.CANCELED, message)
                    return ExecuteResult(plan, self.outputs.unplanned_trajectory_msg(plan.status, plan.message, 0), 0)
        try:
            return self._attempt(request)
        finally:
            self.plan_lock.release()

    def _stopped(self, request):
        """Whether ``request`` must end now: its own ``should_stop()``, or the node is deactivating or shutting down."""
        return self._closing is not None or (request.should_stop is not None and bool(request.should_stop()))

    def _stop_message(self, message):
        return f"aborted: {self._closing} ({message})" if self._closing is not None else message

    def _attempt(self, request):
        try:
            self.staging.await_sets()   # every parameter set answered before this plan: built, in force
        except Exception as exc:  # noqa: BLE001 -- the node keeps serving with the configuration in force
            self.get_logger().error(bounded(f"parameters not put in force: {exc!r}"))
        self.plan_id += 1
        plan_id, start = self.plan_id, time.perf_counter()
        if self.log is not None:
            self.log.start_plan(int(self.settings.log_plan_limit_mib * 2**20))
        self.inputs.take()
        blocked = self._blocked(request)
        state_msg = state = None
        if blocked is None and request.state_msg is not None:
            try:
                state_msg, state = request.state_msg, check_state(request.state_msg, self.settings.frame_id)
                arrival = self.get_clock().now().nanoseconds
            except conversions.InvalidMessage as exc:
                blocked = PlanStatus.INVALID_INPUT, f"goal state rejected: {exc}"
                state_msg = None
        elif blocked is None:
            taken = self.inputs.latest(STATE)
            state_msg, state, arrival = taken.msg, taken.value, taken.arrival_ns
        if blocked is not None:
            plan = Plan(*blocked)
        else:
            risk_map = self.inputs.latest(RISK_MAP)
            volumes, keep_out_record = self.keep_outs.current()[0], self.keep_outs.log_record()
            self._log([(self.resolve_topic_name(names.own(names.CONFIGURATION)), self._configuration_msg, True,
                        None)])   # once per file and configuration: what `difftraj mcap replan` plans with
            self._log([(self.inputs.subscriptions[RISK_MAP].topic_name, risk_map.msg, True, risk_map.arrival_ns),
                       (self.inputs.subscriptions[STATE].topic_name, state_msg, False, arrival)]
                      + ([keep_out_record] if keep_out_record else []), capped=True)
            try:
                plan = self._worker.submit(self.planner.plan, state, risk_map.value, deadline_s=request.deadline_s,
                                           should_stop=lambda: self._stopped(request), progress=request.progress,
                                           previous=self.last_accepted, keep_outs=volumes).result()
            except Exception as exc:  # noqa: BLE001 -- the node keeps serving; the reason goes out
                plan = self._internal_error(plan_id, exc)
            if plan.status == PlanStatus.CANCELED:
                plan.message = self._stop_message(plan.message)
        try:
            trajectory = self._publish(plan, plan_id, state_msg, start)
        except Exception as exc:  # noqa: BLE001
            plan = self._internal_error(plan_id, exc)
            trajectory = self._publish(plan, plan_id, None, start)
        self.last_plan = plan
        if plan.status.accepted:   # the next attempt starts from it when its state lies near it
            self.last_accepted = plan
        return ExecuteResult(plan, trajectory, plan_id)

    def _internal_error(self, plan_id, exc):
        self.get_logger().error(bounded(f"plan {plan_id} failed: {exc!r}"))
        return Plan(PlanStatus.FAILED, bounded(f"internal error: {exc!r}"))

    def _publish(self, plan, plan_id, state_msg, start):
        """Publish and log an attempt's outputs; the status last, so it carries this attempt's log fault."""
        trajectory, records = self.outputs.publish_plan(plan, plan_id, state_msg, self.settings.log_candidates)
        self._log(records, capped=True)
        total = time.perf_counter() - start
        note = self._log_fault_note() + self._log_dropped_note()
        self._log([self.outputs.publish_status(plan, plan_id, total, note)])
        self.outputs.publish_outcome(plan, plan_id, total)
        return trajectory

    # --- MCAP log ---------------------------------------------------------------------------------

    def _open_log(self, settings):
        return PlanLog(settings.mcap_dir, self._on_log_event, **settings.log_limits())

    def _log(self, records, capped=False):
        """Write ``(topic, msg, transient_local, publish time ns or None)`` records at the node's now
        (``capped``: a plan's inputs and outputs, within ``log_plan_limit_mib``)."""
        if self.log is not None and records:
            self.log.write(records, self.get_clock().now().nanoseconds, capped=capped)

    def _log_dropped_note(self):
        dropped = self.log.dropped if self.log is not None else []
        return (f" [MCAP log: {', '.join(dropped)} not logged: this plan's records would pass log_plan_limit_mib "
                f"{self.settings.log_plan_limit_mib:g}]" if dropped else "")

    def _log_fault_note(self):
        fault = self.log.fault if self.log is not None else None
        return f" [MCAP log: {fault}]" if fault else ""

    def _on_log_event(self, kind, message):
        if kind == "error":
            self.get_logger().error(bounded(f"MCAP log: {message}"), throttle_duration_sec=5.0)
        else:
            self.get_logger().info(bounded(f"MCAP log: {message}"))
        if self.outputs is not None:
            level = DiagnosticStatus.ERROR if kind == "error" else DiagnosticStatus.OK
            self.outputs.publish_diagnostics(level, message, {}, name="log")

    def close_log(self):
        if self.log is not None:
            self.log.close()
            self.log = None

    def destroy_node(self):
        self._destroyed = True
        self.staging.stop()
        if self.activated:
            self._deactivate("the node is shutting down")
        if self._retiring is not None:   # shutdown settled its goals first: their last response leaves
            retiring, self._retiring = self._retiring, None
            time.sleep(max(retiring.last_result_at + RESULT_SEND_S - time.monotonic(), 0.0))
            retiring.destroy()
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

"""The planner as a ROS planner server, in-process: lifecycle, parameters the ROS way, the
``planner/plan_landing`` action (feedback, cancel), time (queued states, sim time), unmapped
terrain and log faults. Real rclpy nodes, one Context per test (ros_support)."""

import collections
import copy
import functools
import math
import resource
import signal
import time

import numpy as np
import pytest
import rclpy.node
import torch
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from difftraj_msgs.action import PlanLanding
from difftraj_msgs.msg import LanderState, Trajectory
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import OccupancyGrid
from planner_harness import FAST, Harness
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from ros_support import spin_until
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.planner import Planner, PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.inputs import RISK_MAP, STATE
from difftraj_ros.ros.interfaces import MAP_QOS, PLAN_ACTION, TRAJECTORY
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.vehicle.problem import Problem


def call(executor, client, request, timeout=30.0):
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(request)
    assert spin_until(executor, future.done, timeout=timeout)
    return future.result()


# --- lifecycle ------------------------------------------------------------------------------------

def test_without_autostart_the_node_waits_unconfigured_and_follows_change_state(
        executor, ros_context, bundled_pipeline, tmp_path):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, autostart=False)
    planner, node = harness.planner, harness.node
    get_state = node.create_client(GetState, "planner/get_state")
    change_state = node.create_client(ChangeState, "planner/change_state")

    def state():
        return call(executor, get_state, GetState.Request()).current_state.id

    def change(transition):
        return call(executor, change_state, ChangeState.Request(transition=Transition(id=transition)),
                    timeout=120.0).success

    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    assert planner.configuration is None and node.count_publishers(TRAJECTORY) == 0
    assert not list(tmp_path.glob("*.mcap"))
    assert change(Transition.TRANSITION_CONFIGURE) and state() == State.PRIMARY_STATE_INACTIVE
    assert planner.planner is not None and len(list(tmp_path.glob("*.mcap"))) == 1
    assert node.count_publishers(TRAJECTORY) == 0                         # nothing published while inactive
    assert change(Transition.TRANSITION_ACTIVATE) and state() == State.PRIMARY_STATE_ACTIVE
    assert node.count_publishers(TRAJECTORY) == 1
    assert harness.request_plan().message.endswith("no lander state and no risk map received yet")
    assert change(Transition.TRANSITION_DEACTIVATE) and state() == State.PRIMARY_STATE_INACTIVE
    assert node.count_publishers(TRAJECTORY) == 0 and node.count_subscribers("lander/state") == 0
    assert change(Transition.TRANSITION_CLEANUP) and state() == State.PRIMARY_STATE_UNCONFIGURED
    [log] = tmp_path.glob("*.mcap")
    assert log.read_bytes().endswith(b"\x89MCAP0\r\n") and planner.log is None   # closed, with its footer


def test_every_transition_id_that_is_not_available_is_answered_false_in_every_state(
        executor, ros_context, bundled_pipeline, tmp_path):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, autostart=False)
    node = harness.node
    get_state = node.create_client(GetState, "planner/get_state")
    change_state = node.create_client(ChangeState, "planner/change_state")
    assert change_state.wait_for_service(timeout_sec=5.0)

    def change(transition, timeout=30.0):
        future = change_state.call_async(ChangeState.Request(transition=transition))
        assert spin_until(executor, future.done, timeout=timeout)
        return future.result().success

    available = {State.PRIMARY_STATE_UNCONFIGURED: {Transition.TRANSITION_CONFIGURE, 5},   # 5: shutdown
                 State.PRIMARY_STATE_INACTIVE: {Transition.TRANSITION_CLEANUP, Transition.TRANSITION_ACTIVATE, 6},
                 State.PRIMARY_STATE_ACTIVE: {Transition.TRANSITION_DEACTIVATE, 7}}
    for state, step in ((State.PRIMARY_STATE_UNCONFIGURED, Transition.TRANSITION_CONFIGURE),
                        (State.PRIMARY_STATE_INACTIVE, Transition.TRANSITION_ACTIVATE),
                        (State.PRIMARY_STATE_ACTIVE, None)):
        answers = [change(Transition(id=i)) for i in range(256) if i not in available[state]]   # one at a time
        assert len(answers) >= 253 and not any(answers)
        assert not change(Transition(label="no_such_transition"))
        assert call(executor, get_state, GetState.Request()).current_state.id == state   # alive, unmoved
        if step is not None:
            assert change(Transition(id=step), timeout=120.0)
    assert harness.request_plan().message.endswith("no lander state and no risk map received yet")


def test_a_failing_configure_is_reported_and_leaves_the_node_unconfigured(executor, ros_context, bundled_pipeline,
                                                                         tmp_path):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, autostart=False,
                      model_path=str(tmp_path / "missing.pt"))
    harness.planner.trigger_configure()
    assert harness.planner.configuration is None and "missing.pt" in str(harness.planner.configure_error)
    assert harness.planner._state_machine.current_state[1] == "unconfigured"


# --- parameters ---------------------------------------------------------------------------------

def test_parameters_have_descriptions_and_ranges(harness):
    [candidates, threshold, use_sim_time] = harness.planner.describe_parameters(
        ["candidates", "risk_threshold", "use_sim_time"])
    assert "samples" in candidates.description and candidates.integer_range[0].from_value == 1
    assert threshold.floating_point_range[0].to_value == 1.0
    [result] = harness.planner.set_parameters([Parameter("risk_threshold", value=1.5)])
    assert not result.successful and "risk_threshold" in result.reason


def test_names_the_node_does_not_own_pass_through_and_changes_apply_after_validation(harness):
    planner = harness.planner
    before = planner.planner
    [result] = planner.set_parameters([Parameter("use_sim_time", value=True)])
    assert result.successful and planner.get_clock().ros_time_is_active          # defect D1
    assert planner.planner is before                                              # nothing rebuilt
    [result] = planner.set_parameters([Parameter("use_sim_time", value=False)])
    assert result.successful
    for name, value, reason in (("composition.risk.nodes", [-5, -4, -3, -2, 25], "outside the model's 20 nodes"),
                                ("composition.mcmc.steps", 0, "mcmc.steps"),
                                ("autostart", False, "read only")):
        [result] = planner.set_parameters([Parameter(name, value=value)])
        assert not result.successful and reason in result.reason, (name, result.reason)
    assert planner.planner is before and planner.get_parameter("composition.mcmc.steps").value == 2
    [result] = planner.set_parameters([Parameter("candidates", value=8)])
    planner.settle_configuration()   # built off the executor
    assert result.successful and planner.planner is not before and planner.planner.config.candidates == 8


SEVERAL = {"scvx.backend": "cvxpy", "scvx.virtual_control_weight": 2345.0, "candidates": 9}   # cvxpy compiles: slow


@pytest.mark.parametrize("service, name", [(SetParameters, "set_parameters"),
                                           (SetParametersAtomically, "set_parameters_atomically")])
def test_several_parameters_answered_success_are_in_force_for_the_very_next_plan(executor, ros_context,
                                                                                   planner_pipeline, tmp_path,
                                                                                   obstacle_map, service, name):
    """issue 34: a set_parameters of three names (one build each, the first slow) was answered success and
    the next plan waited for the first build only, with the old ``candidates``."""
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path, state_timeout_s=0.0)   # the builds take s
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    parameters = [Parameter(key, value=value).to_parameter_msg() for key, value in SEVERAL.items()]
    response = call(executor, harness.node.create_client(service, f"/planner/{name}"),
                    service.Request(parameters=parameters))
    results = response.results if service is SetParameters else [response.result]
    assert all(result.successful for result in results), results
    assert harness.request_plan().message.startswith("plan 1: ")
    plan, scvx = harness.planner.last_plan, harness.planner.planner.config.scvx
    assert len(plan.candidates) == SEVERAL["candidates"] + 1, plan.message   # the samples and their mean
    assert harness.received["status"][-1].candidates_sampled == SEVERAL["candidates"] + 1
    assert (scvx.backend, scvx.virtual_control_weight) == (SEVERAL["scvx.backend"],
                                                           SEVERAL["scvx.virtual_control_weight"])


def test_a_set_while_inactive_is_in_force_after_activate(harness, obstacle_map):
    """A deactivated node still takes parameter sets: built and in force, so the first plan after activate
    uses them (a deactivate once discarded every build that finished while it was inactive)."""
    node = harness.planner
    node.trigger_deactivate()
    [result] = node.set_parameters([Parameter("candidates", value=5)])
    assert result.successful and node.settle_configuration().config.candidates == 5
    node.trigger_activate()
    harness.wait_for_matching()
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    assert harness.request_plan().message.startswith("plan 1: ")
    assert len(node.last_plan.candidates) == 5 + 1   # the samples and their mean


def test_a_set_whose_build_fails_is_put_back_so_the_value_read_back_is_in_force(harness, monkeypatch):
    """A set is answered before its planner is built; a build that fails (out of memory: issue 34 reached
    MemoryError after ~1,240 sets) puts the parameters back to the values plans use."""
    warm_up = Planner.warm_up

    def out_of_memory_at_777(planner):
        if planner.config.scvx.virtual_control_weight == 777.0:
            raise MemoryError("the build of the planner ran out of memory")
        warm_up(planner)

    monkeypatch.setattr(Planner, "warm_up", out_of_memory_at_777)
    node, client = harness.planner, harness.node.create_client(SetParameters, "/planner/set_parameters")
    in_force = node.planner.config.scvx.virtual_control_weight
    request = SetParameters.Request(parameters=[Parameter(key, value=value).to_parameter_msg() for key, value in
                                                (("scvx.virtual_control_weight", 777.0), ("candidates", 7))])
    assert all(result.successful for result in call(harness.executor, client, request).results)
    assert spin_until(harness.executor, lambda: node.get_parameter("scvx.virtual_control_weight").value == in_force)
    configuration = node.settle_configuration()
    assert configuration.config.scvx.virtual_control_weight == in_force
    assert node.get_parameter("candidates").value == configuration.config.candidates == 16
    [result] = node.set_parameters([Parameter("scvx.virtual_control_weight", value=778.0)])
    assert result.successful and node.settle_configuration().config.scvx.virtual_control_weight == 778.0


def test_a_megabyte_frame_id_is_quoted_in_a_few_hundred_characters(harness, obstacle_map):
    harness.send_map(obstacle_map)
    harness.send_state(frame_id="x" * 1_000_000)
    harness.settle()
    response = harness.request_plan()
    assert "NO_INPUT" in response.message and "1000002 characters" in response.message
    assert len(response.message) < 1000
    rejection = next(msg for msg in harness.received["status"] if msg.plan_id == 0)
    assert "frame 'xxx" in rejection.status_message and len(rejection.status_message) < 1000
    assert all(len(status.message) < 2100 for array in harness.received["diagnostics"] for status in array.status)


def test_a_model_with_non_finite_weights_is_refused(executor, ros_context, bundled_pipeline, tmp_path):
    broken = copy.deepcopy(bundled_pipeline)
    with torch.no_grad():
        next(broken.model.parameters()).view(-1)[0] = math.nan
    with pytest.raises(ConfigError, match="non-finite weights"):
        PlannerNode(pipeline=broken, context=ros_context, parameter_overrides=[Parameter("mcap_dir", value="")])


def test_a_wrong_type_or_out_of_range_override_raises_one_clear_error(ros_context, bundled_pipeline):
    for override, match in ((Parameter("candidates", value=0), "candidates"),
                            (Parameter("deadline_s", value=3), "deadline_s")):
        with pytest.raises(ConfigError, match=match) as info:
            PlannerNode(pipeline=bundled_pipeline, context=ros_context, parameter_overrides=[override])
        assert "\n" not in str(info.value)


# --- time ---------------------------------------------------------------------------------------

def test_a_plan_judges_the_newest_queued_state_not_the_one_before_a_long_plan(harness, obstacle_map):
    harness.send_map(obstacle_map)
    harness.settle()
    old = harness.node.get_clock().now().nanoseconds * 1e-9 - 30.0
    harness.send_state(stamp=messages.seconds_to_stamp(old))
    harness.settle()
    fresh = harness.send_state()   # queued: not yet taken when the plan starts
    plan = harness.planner.plan_now()
    assert plan.status.accepted, plan.message
    assert harness.planner.inputs.latest(STATE).msg.header.stamp == fresh.header.stamp


def test_with_sim_time_the_node_follows_clock(executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, use_sim_time=True)
    clock_pub = harness.node.create_publisher(ClockMsg, "/clock", 10)
    plan = harness.planner.plan_now()
    assert plan.status == PlanStatus.NO_INPUT and "/clock" in plan.message
    day_old = Time(sec=1_000, nanosec=0)   # far from the wall clock, as a replayed bag
    clock_pub.publish(ClockMsg(clock=day_old))
    assert spin_until(executor, lambda: harness.planner.get_clock().now().nanoseconds == 1_000 * 10**9)
    harness.send_map(messages.risk_map_to_msg(obstacle_map, day_old, "map"))
    harness.send_state(stamp=day_old)
    harness.settle()
    plan = harness.planner.plan_now()
    assert plan.status.accepted, plan.message
    assert spin_until(executor, lambda: harness.received["trajectory"])
    assert harness.received["trajectory"][-1].header.stamp == day_old   # stamps from the node clock


def test_when_clock_stops_the_status_and_diagnostics_say_why_nothing_is_planned(executor, ros_context,
                                                                                  planner_pipeline, tmp_path,
                                                                                  obstacle_map):
    """issue 34: when /clock stopped, the timer's plans stopped silently (no status, no diagnostic)."""
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path, use_sim_time=True, replan_rate_hz=10.0,
                      state_timeout_s=0.0)
    clock_pub = harness.node.create_publisher(ClockMsg, "/clock", 10)

    def run_clock(start_s, seconds):   # /clock at 20 Hz of sim time in step with the steady clock
        for tick in range(int(seconds * 20)):
            clock_pub.publish(ClockMsg(clock=messages.seconds_to_stamp(start_s + tick / 20)))
            harness.settle(0.05)

    run_clock(1000.0, 0.3)
    harness.send_map(messages.risk_map_to_msg(obstacle_map, messages.seconds_to_stamp(1000.0), "map"))
    harness.send_state(stamp=messages.seconds_to_stamp(1000.0))
    run_clock(1000.3, 2.0)
    assert spin_until(executor, lambda: harness.received["trajectory"], timeout=30.0)   # timer plans
    harness.received["status"].clear()
    harness.settle(2.5)   # /clock stopped
    stopped = [m.status_message for m in harness.received["status"] if m.plan_id == 0]
    assert stopped and "/clock has not advanced for" in stopped[0], [m.status_message for m in
                                                                     harness.received["status"]]
    assert any("/clock has not advanced" in status.message and status.level == b"\x01"
               for array in harness.received["diagnostics"] for status in array.status)
    planned = len(harness.received["trajectory"])
    run_clock(1003.0, 2.0)
    assert spin_until(executor, lambda: len(harness.received["trajectory"]) > planned, timeout=30.0)   # resumed


# --- terrain ------------------------------------------------------------------------------------

def test_a_map_far_from_the_reachable_area_fails_with_the_reason(harness):
    harness.send_map(RiskMap([[0.0] * 80] * 80, (1000.0, 1000.0), 0.1))
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert not response.success and "FAILED" in response.message
    assert "does not cover the reachable landing area" in response.message


def test_a_state_too_low_for_any_cell_under_the_glideslope_says_so(harness, obstacle_map):
    harness.send_map(obstacle_map)   # it covers the landing box: only the glideslope cone misses every cell
    state = Problem().x0.copy()
    state[2] = 1e-6
    harness.send_state(state)
    harness.settle()
    response = harness.request_plan()
    assert not response.success and "does not cover" not in response.message
    assert "under the 30 deg glideslope from the state: at altitude 1e-06 a site must lie within about 1.73e-06 m" \
        in response.message, response.message


@pytest.mark.parametrize("shape, resolution, origin, expected", [
    ((256, 256), 1e-5, (0.5, 0.5), PlanStatus.OK),   # inside the landing box: planned on
    ((256, 256), 1e-6, (0.5, 0.5), PlanStatus.OK),
    ((256, 256), 1e-7, (0.5, 0.5), PlanStatus.NO_INPUT),   # finer than the physical range: refused
    ((256, 256), 1e-9, (0.5, 0.5), PlanStatus.NO_INPUT),
    ((80, 80), 1.4e-45, (0.0, 0.0), PlanStatus.NO_INPUT),
    ((81, 81), 1e9, (-4.0, -4.0), PlanStatus.OK),   # one cell covers the landing box
])
def test_fine_and_coarse_maps_get_a_typed_status(executor, ros_context, planner_pipeline, tmp_path, shape,
                                                 resolution, origin, expected):
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path, deadline_s=3.0)
    grid = messages.risk_map_to_msg(RiskMap(np.zeros((2, 2)), (0.0, 0.0), 0.1), harness.now(), "map")
    grid.info.height, grid.info.width, grid.info.resolution = *shape, resolution
    grid.info.origin.position.x, grid.info.origin.position.y = origin
    grid.data = [0] * (shape[0] * shape[1])
    harness.send_map(grid)
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert response.message.startswith(f"plan 1: {expected.name}"), response.message
    assert "internal error" not in response.message
    if expected == PlanStatus.NO_INPUT:
        assert "outside the physical range [1e-06, 1e+09] m" in response.message


def test_two_renamed_planners_in_one_domain_each_answer_only_their_own_requests(executor, ros_context,
                                                                                  planner_pipeline, tmp_path,
                                                                                  obstacle_map):
    """issue 34: ``-r __node:=NAME`` (the duplicate-name refusal's advice) moved only the parameter and lifecycle
    services; two renamed planners both served /planner/plan and both planned each request."""
    overrides = [Parameter(k, value=v) for k, v in {**FAST, "mcap_dir": str(tmp_path), "state_timeout_s": 0.0}.items()]
    planners = {name: PlannerNode(pipeline=planner_pipeline, context=ros_context, parameter_overrides=overrides,
                                  cli_args=["--ros-args", "-r", f"__node:={name}"])
                for name in ("planner_a", "planner_b")}
    client = rclpy.node.Node("client", context=ros_context)
    for node in (*planners.values(), client):
        executor.add_node(node)
    received = {name: [] for name in planners}
    for name in planners:
        client.create_subscription(Trajectory, f"/{name}/trajectory", received[name].append, 10)
    diagnostics = []
    client.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    state_pub = client.create_publisher(LanderState, "lander/state", 10)
    map_pub = client.create_publisher(OccupancyGrid, "landing/risk_map", MAP_QOS)
    assert spin_until(executor, lambda: state_pub.get_subscription_count() == 2 == map_pub.get_subscription_count())
    map_pub.publish(messages.risk_map_to_msg(obstacle_map, client.get_clock().now().to_msg(), "map"))
    state_pub.publish(messages.state_to_msg(Problem().x0, client.get_clock().now().to_msg(), "map"))
    assert spin_until(executor, lambda: all(p.inputs.take() or p.inputs.holds(STATE) for p in planners.values()))
    assert client.get_service_names_and_types_by_node("planner_a", "/") and "/planner/plan" not in dict(
        client.get_service_names_and_types())
    for name in ("planner_a", "planner_a", "planner_b"):
        response = call(executor, client.create_client(Trigger, f"/{name}/plan"), Trigger.Request(), timeout=300.0)
        assert response.success, response.message
    assert spin_until(executor, lambda: len(received["planner_a"]) == 2 and len(received["planner_b"]) == 1)
    assert [msg.plan_id for msg in received["planner_a"]] == [1, 2] and received["planner_b"][0].plan_id == 1
    assert (planners["planner_a"].plan_id, planners["planner_b"].plan_id) == (2, 1)
    names = {status.name for array in diagnostics for status in array.status}
    assert {"/planner_a: planning", "/planner_b: planning"} <= names, names


# --- the action ---------------------------------------------------------------------------------

@pytest.fixture
def threaded(ros_context):
    """A multi-threaded executor: the action's cancel is processed while a goal plans."""
    executor = MultiThreadedExecutor(num_threads=3, context=ros_context)
    yield executor
    for node in executor.get_nodes():
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()


def test_the_action_plans_from_the_goal_state_with_feedback(threaded, ros_context, bundled_pipeline, tmp_path,
                                                          obstacle_map):
    harness = Harness(threaded, ros_context, bundled_pipeline, tmp_path)
    harness.send_map(obstacle_map)
    assert spin_until(threaded, lambda: harness.planner.inputs.holds(RISK_MAP))
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=5.0)
    feedback = []
    goal = PlanLanding.Goal(state=messages.state_to_msg(Problem().x0, harness.now(), "map"), use_state=True,
                            deadline_s=60.0)
    sent = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    assert spin_until(threaded, sent.done)
    result_future = sent.result().get_result_async()
    assert spin_until(threaded, result_future.done, timeout=120.0)
    result = result_future.result()
    assert result.status == 4, result.result.trajectory.status_message   # GoalStatus.STATUS_SUCCEEDED
    trajectory = result.result.trajectory
    assert trajectory.status == PlanStatus.OK and len(trajectory.positions) == 20
    assert result.result.planning_time.sec + result.result.planning_time.nanosec > 0
    stages = [f.stage for f in feedback]
    assert stages[0] == "sampling" and "ranking" in stages and "refining" in stages
    assert any(f.best_candidate >= 0 for f in feedback if f.stage == "refining")


BAD_GOAL_STATES = {"wrong frame": ("header.frame_id", "odom", "frame"),
                   "nan position": ("position.x", math.nan, "position"),
                   "non-unit quaternion": ("orientation.w", 2.0, "norm"),
                   "zero mass": ("mass", 0.0, "mass")}
MALFORMED_GOALS = 1000


def test_a_goal_state_is_checked_like_the_topic_and_malformed_goals_never_stop_the_node(
        threaded, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    harness = Harness(threaded, ros_context, bundled_pipeline, tmp_path)
    harness.send_map(obstacle_map)
    assert spin_until(threaded, lambda: harness.planner.inputs.holds(RISK_MAP))
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=5.0)

    def result_of(goal):
        sent = client.send_goal_async(goal)
        assert spin_until(threaded, sent.done)
        if not sent.result().accepted:
            return None
        future = sent.result().get_result_async()
        assert spin_until(threaded, future.done, timeout=60.0)
        return future.result()

    def goal_with(field, value):
        goal = PlanLanding.Goal(state=messages.state_to_msg(Problem().x0, harness.now(), "map"), use_state=True)
        *parents, leaf = field.split(".")
        setattr(functools.reduce(getattr, parents, goal.state), leaf, value)
        return goal

    for case, (field, value, reason) in BAD_GOAL_STATES.items():
        result = result_of(goal_with(field, value))
        assert result.status == 6, case   # GoalStatus.STATUS_ABORTED
        trajectory = result.result.trajectory
        assert trajectory.status == PlanStatus.INVALID_INPUT and "goal state rejected" in trajectory.status_message
        assert reason in trajectory.status_message and len(trajectory.positions) == 0, trajectory.status_message
    rng = np.random.default_rng(0)
    malformed = [(field, value) for field in ("position.x", "velocity.z", "angular_velocity.y", "mass")
                 for value in (math.nan, math.inf, -math.inf)] + [
        ("mass", -1.0), ("mass", 0.0), ("orientation.x", 3.0), ("orientation.w", 0.0), ("header.frame_id", "")]
    outcomes = collections.Counter()
    for _ in range(MALFORMED_GOALS):
        goal = goal_with(*malformed[rng.integers(len(malformed))])
        goal.deadline_s = float(rng.choice([0.0, 1.0, -1.0, math.nan]))
        result = result_of(goal)
        outcomes["refused" if result is None else PlanStatus(result.result.trajectory.status).name] += 1
    assert set(outcomes) <= {"refused", "INVALID_INPUT"} and sum(outcomes.values()) == MALFORMED_GOALS, outcomes
    harness.send_state()
    assert spin_until(threaded, lambda: harness.planner.inputs.holds(STATE))
    assert harness.request_plan().success   # still planning


def test_a_canceled_goal_ends_within_a_sampling_step(threaded, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    # 400 candidates and 50 steps: several seconds of sampling on 2 cores, canceled at the 2nd step.
    harness = Harness(threaded, ros_context, bundled_pipeline, tmp_path, candidates=400, steps=50)
    harness.send_map(obstacle_map)
    harness.send_state()
    assert spin_until(threaded, lambda: harness.planner.inputs.holds())
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=5.0)
    feedback = []
    sent = client.send_goal_async(PlanLanding.Goal(use_state=False),
                                  feedback_callback=lambda f: feedback.append(f.feedback))
    assert spin_until(threaded, sent.done)
    handle = sent.result()
    assert spin_until(threaded, lambda: len(feedback) >= 2, timeout=60.0)
    canceled_at = time.monotonic()
    cancel = handle.cancel_goal_async()
    result_future = handle.get_result_async()
    assert spin_until(threaded, lambda: cancel.done() and result_future.done(), timeout=30.0)
    latency = time.monotonic() - canceled_at
    result = result_future.result()
    assert result.status == 5   # GoalStatus.STATUS_CANCELED
    assert result.result.trajectory.status == PlanStatus.CANCELED and len(result.result.trajectory.positions) == 0
    assert feedback[-1].stage == "sampling" and feedback[-1].step < 50
    assert latency < 5.0, latency   # generous on a shared machine; measured figures: README
    assert harness.planner.last_plan.status == PlanStatus.CANCELED


BURST = 50


def test_every_goal_of_a_burst_is_answered_and_every_accepted_goal_gets_a_result(
        threaded, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    # 50 goals sent without spinning in between, each from its own state: rclpy's default depth of 10
    # on the goal and result services lost half of them. The goal queue accepts goal_queue (10) at
    # a time and rejects the rest; every goal is answered, every accepted one gets a terminal result.
    harness = Harness(threaded, ros_context, bundled_pipeline, tmp_path)
    harness.send_map(obstacle_map)
    assert spin_until(threaded, lambda: harness.planner.inputs.holds(RISK_MAP))
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=5.0)
    rng = np.random.default_rng(1)
    sent = []
    for _ in range(BURST):
        state = Problem().x0.copy()
        state[:2] += rng.uniform(-0.3, 0.3, 2)
        sent.append(client.send_goal_async(PlanLanding.Goal(
            state=messages.state_to_msg(state, harness.now(), "map"), use_state=True, deadline_s=0.5)))
    assert spin_until(threaded, lambda: all(s.done() for s in sent), timeout=60.0), \
        f"{sum(not s.done() for s in sent)} of {BURST} goals never answered"
    accepted = [s.result() for s in sent if s.result().accepted]
    assert len(accepted) >= harness.planner.settings.goal_queue
    results = [handle.get_result_async() for handle in accepted]
    assert spin_until(threaded, lambda: all(r.done() for r in results), timeout=180.0), \
        f"{sum(not r.done() for r in results)} of {len(accepted)} accepted goals got no result"
    outcomes = collections.Counter((r.result().status, PlanStatus(r.result().result.trajectory.status).name)
                                   for r in results)
    assert {status for status, _ in outcomes} <= {4, 6}, outcomes   # GoalStatus SUCCEEDED / ABORTED
    assert all(name in ("OK", "OK_COLD_START", "TIMEOUT", "FAILED") for _, name in outcomes), outcomes
    print(f"burst of {BURST}: {len(accepted)} accepted, {BURST - len(accepted)} rejected; results {dict(outcomes)}")


def test_deactivating_during_a_slow_goal_aborts_it_and_the_waiting_one_with_their_results_delivered(
        threaded, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    # 400 candidates and 50 steps: several seconds of sampling; deactivated at the 2nd step.
    harness = Harness(threaded, ros_context, bundled_pipeline, tmp_path, candidates=400, steps=50)
    harness.send_map(obstacle_map)
    harness.send_state()
    assert spin_until(threaded, lambda: harness.planner.inputs.holds())
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    change_state = harness.node.create_client(ChangeState, "planner/change_state")
    assert client.wait_for_server(timeout_sec=5.0)
    feedback = []
    sent = [client.send_goal_async(PlanLanding.Goal(use_state=False), feedback_callback=lambda f: feedback.append(f))
            for _ in range(2)]   # the second one waits for the first
    assert spin_until(threaded, lambda: all(s.done() for s in sent)) and all(s.result().accepted for s in sent)
    results = [s.result().get_result_async() for s in sent]
    assert spin_until(threaded, lambda: len(feedback) >= 2, timeout=60.0)
    deactivated = call(threaded, change_state, ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_DEACTIVATE)), timeout=60.0)
    assert deactivated.success
    assert spin_until(threaded, lambda: all(r.done() for r in results), timeout=10.0), "a goal got no result"
    for result in (r.result() for r in results):
        assert result.status == 6, result.status   # GoalStatus.STATUS_ABORTED
        trajectory = result.result.trajectory
        assert trajectory.status == PlanStatus.CANCELED and "aborted: the node is deactivating" in \
            trajectory.status_message, trajectory.status_message
    assert {f.feedback.stage for f in feedback} == {"sampling"}   # stopped within the sampling
    assert harness.planner.last_plan.status == PlanStatus.CANCELED and not harness.planner.activated


def test_on_a_single_threaded_executor_deactivate_delivers_the_queued_goals_results(executor, ros_context,
                                                                                     planner_pipeline, tmp_path,
                                                                                     obstacle_map):
    """issue 34: composed into a single-threaded executor, deactivate with queued goals waited 10 s (their
    callbacks cannot run while the transition does) and lost their results. Now the transition returns
    and the action server goes once the aborted goals' results are sent. The composing process
    deactivates from its own thread while the executor is between spins, the goals accepted."""
    harness = Harness(executor, ros_context, planner_pipeline, tmp_path, state_timeout_s=0.0)
    harness.send_map(obstacle_map)
    harness.send_state()
    assert spin_until(executor, lambda: harness.planner.inputs.holds())
    client = ActionClient(harness.node, PlanLanding, PLAN_ACTION)
    assert client.wait_for_server(timeout_sec=5.0)
    sent = [client.send_goal_async(PlanLanding.Goal(use_state=False)) for _ in range(4)]
    # rclpy runs a goal's execute task at the next spin: stopped right after the first acceptance, it is
    # accepted and scheduled, not run, as any goal queued behind a plan
    assert spin_until(executor, lambda: harness.planner._action._unfinished >= 1)
    begin = time.monotonic()
    harness.planner.trigger_deactivate()
    returned = time.monotonic() - begin
    assert spin_until(executor, lambda: all(s.done() for s in sent))
    results = [s.result().get_result_async() for s in sent if s.result().accepted]   # later ones refused: closing
    assert spin_until(executor, lambda: all(r.done() for r in results), timeout=5.0), "a queued goal got no result"
    delay = time.monotonic() - begin
    assert results and [r.result().status for r in results] == [6] * len(results)   # GoalStatus.STATUS_ABORTED
    assert all("aborted: the node is deactivating" in r.result().result.trajectory.status_message for r in results)
    assert spin_until(executor, lambda: harness.planner.settled() and harness.planner._retiring.server is None, 5.0)
    print(f"\ndeactivate returned in {returned:.2f} s, {len(results)} goals' results {delay:.2f} s after it began")


# --- log faults ---------------------------------------------------------------------------------

def test_a_log_that_cannot_be_opened_is_reported_and_the_node_plans_without_it(
        executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, mcap_dir=str(blocker / "log"))
    assert harness.planner.log.path is None and "cannot open a log" in harness.planner.log.fault
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert response.success
    assert "MCAP log: cannot open a log" in harness.received["status"][-1].status_message


def test_a_failing_log_write_is_reported_and_logging_resumes_in_a_new_file(
        executor, ros_context, bundled_pipeline, tmp_path, obstacle_map, monkeypatch):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, state_timeout_s=0.0)
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    assert harness.request_plan().success
    first = harness.planner.log.path
    previous = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    # A real write failure: files of this process may not grow past the first plan's log (EFBIG).
    resource.setrlimit(resource.RLIMIT_FSIZE, (first.stat().st_size + 1000, limits[1]))
    try:
        assert harness.request_plan().success
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, previous)
    errors = [s for d in harness.received["diagnostics"] for s in d.status if s.name.endswith("log")]
    assert errors and errors[0].level == b"\x02" and "cannot write" in errors[0].message
    assert harness.planner.log.path is None and "cannot write" in harness.planner.log.fault
    # the status of the very attempt whose write failed says so (not the next one)
    assert "[MCAP log: cannot write" in harness.received["status"][-1].status_message
    monkeypatch.setattr("difftraj_ros.ros.plan_log.RETRY_S", 0.0)
    monkeypatch.setattr(harness.planner.log, "_retry_at", 0.0)
    assert harness.request_plan().success                     # the next write opens a new file
    assert "MCAP log" not in harness.received["status"][-1].status_message
    second = harness.planner.log.path
    assert second is not None and second != first and harness.planner.log.fault is None
    assert any("logging resumed" in s.message for d in harness.received["diagnostics"] for s in d.status)

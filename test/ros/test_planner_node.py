"""The planner node in-process (rclpy, no launch): inputs in, trajectory out, service, parameters,
bad input, MCAP log. One Context per test on a reserved domain with discovery off (ros_support)."""

import re
import threading
import time

import numpy as np
import pytest
from difftraj_msgs.msg import Trajectory
from mcap_ros2.reader import read_ros2_messages
from planner_harness import Harness
from rclpy.parameter import Parameter
from ros_support import spin_until

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.planner import Planner, PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.inputs import RISK_MAP, STATE
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.vehicle.feasibility import constraint_violations, final_error
from difftraj_ros.vehicle.problem import Problem


def test_a_plan_from_state_and_map_is_feasible_low_risk_published_and_logged(harness, obstacle_map, tmp_path):
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert response.success, response.message

    assert len(harness.received["trajectory"]) == 1
    msg = harness.received["trajectory"][0]
    trajectory, t_f = messages.trajectory_from_msg(msg)
    problem = harness.planner.planner.config.problem_for(Problem().x0, (msg.landing_site.x, msg.landing_site.y))
    assert final_error(problem, trajectory, t_f) <= 1e-3                      # nonlinear propagation
    assert max(constraint_violations(problem, trajectory).values()) <= 1e-4
    # The node's map is the OccupancyGrid's whole percents: the float map may read up to half a percent more.
    assert obstacle_map.lookup(trajectory[-1, 0:2]) <= 0.2 + 0.005 and msg.landing_risk <= 0.2
    assert msg.status == Trajectory.STATUS_OK and msg.candidates_sampled == 17 and msg.scvx_iterations >= 1
    assert msg.propagation_error <= 1e-3 and msg.time_sampling > 0 and msg.time_refining > 0
    status = harness.received["status"][-1]
    assert status.accepted and status.plan_id == msg.plan_id and status.time_total >= status.time_refining
    assert len(harness.received["path"][-1].poses) == 20
    assert len(harness.received["markers"][-1].markers) > 16

    harness.planner.close_log()
    [log] = tmp_path.glob("*.mcap")
    with open(log, "rb") as stream:   # an independent decoder: mcap_ros2, from the schemas in the file
        decoded = {m.channel.topic: m.ros_msg for m in read_ros2_messages(stream)}
    assert {"/lander/state", "/landing/risk_map", "/planner/plan_candidates", "/planner/trajectory",
            "/planner/path", "/planner/status"} <= set(decoded)
    logged = decoded["/planner/trajectory"]
    assert [p.x for p in logged.positions] == [p.x for p in msg.positions]
    assert len(decoded["/planner/plan_candidates"].candidates) == 17   # 16 samples and their mean
    assert decoded["/lander/state"].position.z == Problem().x0[2]


def test_the_timer_replans_while_inputs_are_fresh_and_reports_stale_ones(
        executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, replan_rate_hz=20.0, state_timeout_s=1.0)
    harness.send_map(obstacle_map)
    harness.send_state()
    assert spin_until(executor, lambda: harness.received["trajectory"], timeout=120.0)
    assert spin_until(executor, lambda: any(s == PlanStatus.STALE_INPUT for s, _ in harness.statuses()), 10.0)
    assert "old" in next(m for s, m in harness.statuses() if s == PlanStatus.STALE_INPUT)


def test_without_inputs_the_service_reports_what_is_missing(harness):
    response = harness.request_plan()
    assert not response.success
    assert "no lander state and no risk map" in response.message
    assert harness.statuses()[-1][0] == PlanStatus.NO_INPUT


def _with_changes(msg, changes):
    """``msg`` with dotted fields set: ``{"info.width": 79}``."""
    for path, value in changes.items():
        *parents, leaf = path.split(".")
        target = msg
        for name in parents:
            target = getattr(target, name)
        setattr(target, leaf, value)
    return msg


def _state_msg(harness, **changes):
    return _with_changes(messages.state_to_msg(Problem().x0, harness.now(), "map"), changes)


def _map_msg(harness, obstacle_map, **changes):
    return _with_changes(messages.risk_map_to_msg(obstacle_map, harness.now(), "map"), changes)


BAD_STATES = {
    "nan position": ({"position.x": float("nan")}, "position"),
    "infinite velocity": ({"velocity.z": float("inf")}, "velocity"),
    "non-unit quaternion": ({"orientation.w": 2.0}, "norm"),
    "zero mass": ({"mass": 0.0}, "mass"),
    "wrong frame": ({"header.frame_id": "odom"}, "frame"),
}
BAD_MAPS = {
    "wrong size": ({"info.width": 79}, "size"),
    "value above 100": ({"data": [101] * 6400}, "100"),
    "value below -1": ({"data": [-2] * 6400}, "-1"),
    "empty": ({"info.width": 0, "info.height": 0, "data": []}, "empty"),
    "non-finite resolution": ({"info.resolution": float("nan")}, "resolution"),
}


@pytest.mark.parametrize("case", list(BAD_STATES) + list(BAD_MAPS))
def test_a_bad_message_gets_a_status_with_the_reason_and_the_node_plans_on(harness, obstacle_map, case):
    if case in BAD_STATES:
        changes, reason = BAD_STATES[case]
        harness.send_state(_state_msg(harness, **changes))
    else:
        changes, reason = BAD_MAPS[case]
        harness.send_map(_map_msg(harness, obstacle_map, **changes))
    assert spin_until(harness.executor, lambda: harness.statuses(), timeout=5.0)
    status, message = harness.statuses()[-1]
    assert status == PlanStatus.INVALID_INPUT and reason in message, message
    assert not harness.planner.inputs.holds()


def test_stale_and_out_of_range_states_are_reported(executor, ros_context, bundled_pipeline, tmp_path,
                                                    obstacle_map):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, out_of_range="reject")
    harness.send_map(obstacle_map)
    old = harness.node.get_clock().now().nanoseconds * 1e-9 - 30.0
    harness.send_state(stamp=messages.seconds_to_stamp(old))
    harness.settle()
    response = harness.request_plan()
    assert not response.success and "STALE_INPUT" in response.message
    assert re.search(r"stamp is 3\d(\.\d+)? s old", response.message), response.message
    harness.send_state(stamp=messages.seconds_to_stamp(old + 630.0))   # 600 s ahead of the node clock
    harness.settle()
    response = harness.request_plan()
    assert "STALE_INPUT" in response.message and re.search(r"stamp is (59\d|600) s in the future", response.message), \
        response.message   # not "-600 s old"
    state = Problem().x0.copy()
    state[2] = 9.0
    harness.send_state(state)
    harness.settle()
    response = harness.request_plan()
    assert not response.success and "training range" in response.message
    assert harness.statuses()[-1][0] == PlanStatus.INVALID_INPUT


def test_parameters_are_validated_at_startup_and_on_set(executor, ros_context, bundled_pipeline, tmp_path):
    with pytest.raises(ConfigError, match="candidates"):
        PlannerNode(pipeline=bundled_pipeline, context=ros_context,
                    parameter_overrides=[Parameter("candidates", value=0)])
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path)
    [result] = harness.planner.set_parameters([Parameter("sampler", value="euler")])
    assert not result.successful and "sampler" in result.reason
    [result] = harness.planner.set_parameters([Parameter("vehicle.T_min", value=99.0)])
    assert not result.successful and "T_min" in result.reason
    [result] = harness.planner.set_parameters([Parameter("model_path", value=str(tmp_path / "missing.pt"))])
    assert not result.successful and "missing.pt" in result.reason
    assert harness.planner.planner.config.sampler == "ddim"
    results = harness.planner.set_parameters([Parameter("candidates", value=8), Parameter("glideslope_deg", value=0.0)])
    assert all(result.successful for result in results)
    harness.planner.settle_configuration()   # built off the executor
    assert harness.planner.planner.config.candidates == 8 and harness.planner.planner.config.glideslope_deg is None


def _reported(statuses):
    """Rejections the INVALID_INPUT statuses account for (a report counts the ones it summarises)."""
    counts = [re.search(r"\((\d+) rejected since", message) for _, message in statuses]
    return sum(int(c.group(1)) if c else 1 for c in counts)


MALFORMED_PER_INPUT = 1000


def test_a_burst_of_malformed_messages_is_counted_rate_limited_and_the_node_plans_on(harness, obstacle_map):
    rng = np.random.default_rng(0)
    specials = [float("nan"), float("inf"), -float("inf"), 0.0, -1e300, 1e300]

    def number():
        return float(rng.choice(specials)) if rng.random() < 0.5 else float(rng.normal(0, 1e3))

    def malformed_state():
        msg = _state_msg(harness)
        fields = ("position.x", "velocity.y", "orientation.w", "orientation.z", "angular_velocity.x", "mass")
        _with_changes(msg, {field: number() for field in fields if rng.random() < 0.4})
        msg.orientation.x = 3.0   # never a unit quaternion: always malformed
        return msg

    def malformed_map():
        grid = _map_msg(harness, obstacle_map)
        grid.info.width, grid.info.height = int(rng.integers(0, 100)), int(rng.integers(0, 100))
        grid.info.resolution = float(rng.choice([0.1, 0.0, -0.1, float("nan")]))
        size = grid.info.width * grid.info.height + int(rng.choice([-1, 1]))
        grid.data = [int(v) for v in rng.integers(-128, 128, max(size, 0))]
        return grid

    def rejected():
        harness.planner.inputs.take()   # as a plan or the poll timer does: each message is looked at
        return sum(harness.planner.inputs.rejections.totals().values())

    published = []   # every rejection report the planner publishes (on a loaded machine DDS may drop a status)
    publish = harness.planner.outputs.publish_rejections
    harness.planner.outputs.publish_rejections = lambda report, note="": (published.append(report),
                                                                          publish(report, note))[1]
    start = time.monotonic()
    for i in range(2 * MALFORMED_PER_INPUT):   # the input queues keep the newest message: take each one
        harness.send_state(malformed_state()) if i % 2 else harness.send_map(malformed_map())
        assert spin_until(harness.executor, lambda: rejected() == i + 1, timeout=5.0)
    assert harness.planner.inputs.rejections.totals() == {"lander state": MALFORMED_PER_INPUT,
                                                   "risk map": MALFORMED_PER_INPUT}
    # every rejection is accounted for once the last period has passed (the poll timer)
    assert spin_until(harness.executor, lambda: sum(r.count for r in published) == 2 * MALFORMED_PER_INPUT,
                      timeout=10.0), sum(r.count for r in published)
    harness.settle(0.5)
    statuses = harness.statuses()   # what reached the test node: each an INVALID_INPUT report, none overcounted
    assert statuses and all(s == PlanStatus.INVALID_INPUT for s, _ in statuses)
    assert _reported(statuses) <= 2 * MALFORMED_PER_INPUT
    reports_allowed = 2 * (time.monotonic() - start + 2)   # rate-limited: one per second and input kind
    assert len(published) <= reports_allowed, (len(published), reports_allowed)
    assert all(s.plan_id == 0 for s in harness.received["status"])   # not a planning attempt
    assert {r.total for r in published[-2:]} == {MALFORMED_PER_INPUT}
    warnings = [s for d in harness.received["diagnostics"] for s in d.status if "rejected" in s.message]
    assert 2 <= len(warnings) <= reports_allowed
    assert not harness.planner.inputs.holds(STATE) and not harness.planner.inputs.holds(RISK_MAP)

    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    assert harness.request_plan().success


def test_candidates_can_be_left_out_of_the_log(executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, log_candidates=False)
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    assert harness.request_plan().success
    harness.planner.close_log()
    [log] = tmp_path.glob("*.mcap")
    with open(log, "rb") as stream:
        topics = {m.channel.topic for m in read_ros2_messages(stream)}
    assert "/planner/trajectory" in topics and "/planner/plan_candidates" not in topics


def test_a_map_of_more_cells_than_the_limit_is_refused_and_the_previous_one_stays(
        executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, max_risk_map_cells=80 * 80)
    harness.send_state()
    harness.send_map(obstacle_map)
    assert spin_until(executor, lambda: harness.planner.inputs.holds(RISK_MAP))
    fine = RiskMap(np.zeros((81, 80)), obstacle_map.origin, obstacle_map.resolution)   # one row too many
    harness.send_map(fine)
    harness.settle()
    assert harness.planner.inputs.latest(RISK_MAP).value.risk.shape == (80, 80)   # the previous map stays in use
    [(status, message)] = [s for s in harness.statuses() if s[0] == PlanStatus.INVALID_INPUT]
    assert "80 x 81 = 6480 cells is more than max_risk_map_cells 6400" in message, message


def test_a_plans_log_records_past_its_cap_are_left_out_and_the_status_says_which(
        executor, ros_context, bundled_pipeline, tmp_path, obstacle_map):
    # 0.05 MiB: the map (6 KiB), the state and the trajectory fit, the candidates (~190 KiB) do not
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, log_plan_limit_mib=0.05)
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    assert harness.request_plan().success
    status = harness.received["status"][-1].status_message
    assert "/planner/plan_candidates not logged: this plan's records would pass log_plan_limit_mib 0.05" in status
    harness.planner.close_log()
    [log] = tmp_path.glob("*.mcap")
    with open(log, "rb") as stream:
        topics = {m.channel.topic for m in read_ros2_messages(stream)}
    assert {"/planner/trajectory", "/planner/status", "/landing/risk_map"} <= topics
    assert "/planner/plan_candidates" not in topics


def test_a_plan_takes_the_newest_valid_state_of_a_burst_and_counts_only_the_newer_invalid_ones(harness,
                                                                                           obstacle_map):
    harness.send_map(obstacle_map)
    sent = []
    for i in range(30):   # an interleaved stream faster than anything takes it: valid, invalid, valid, ...
        sent.append(harness.send_state(_state_msg(harness, **({"position.x": float("nan")} if i % 2 else {}))))
    time.sleep(0.3)   # DDS delivers them to the queues; without a spin the poll timer takes nothing
    assert not harness.planner.inputs.holds(STATE)
    plan = harness.planner.plan_now()
    assert plan.status.accepted, plan.message
    assert harness.planner.inputs.latest(STATE).msg.header.stamp == sent[-2].header.stamp   # the newest valid one
    assert harness.planner.inputs.rejections.totals() == {"lander state": 1}       # only the invalid one after it


def test_a_rejected_map_is_named_as_the_reason_no_plan_can_start(harness, obstacle_map):
    harness.send_state()
    harness.send_map(_map_msg(harness, obstacle_map, **{"info.width": 79}))
    harness.settle()
    response = harness.request_plan()
    assert not response.success and "NO_INPUT" in response.message
    assert "no valid risk map: the last one received was rejected" in response.message
    assert "received yet" not in response.message and "size" in response.message


def test_the_next_plan_starts_from_the_last_accepted_one_when_the_state_lies_on_it(
        executor, ros_context, bundled_pipeline, tmp_path):
    """The node feeds its last accepted plan to the next request; the planner uses it for a state on it."""
    from difftraj_ros.core.risk_map import RiskMap
    from difftraj_ros.vehicle.feasibility import state_at

    safe = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, site_selection="divert")
    harness.send_map(safe)
    harness.send_state()
    harness.settle()
    first = harness.planner.plan_now()
    assert first.stage == "divert" and first.replan == "" and harness.planner.last_accepted is first
    config = harness.planner.planner.config
    flown = state_at(config.problem_for(Problem().x0, (0.0, 0.0)), first.trajectory, first.t_f, 0.2 * first.t_f)
    harness.send_state(flown)
    harness.settle()
    again = harness.planner.plan_now()
    assert again.stage == "replan" and again.replan.startswith("from the previous plan"), again.replan
    assert again.status.accepted and harness.planner.last_accepted is again
    harness.settle()
    assert "replan: from the previous plan" in harness.received["status"][-1].status_message


def test_sets_during_a_plan_are_answered_at_once_built_once_and_used_by_the_next_plan(harness, obstacle_map,
                                                                                       monkeypatch):
    warm_ups = []
    real_warm_up = Planner.warm_up
    monkeypatch.setattr(Planner, "warm_up", lambda planner: (warm_ups.append(planner.config.candidates),
                                                             real_warm_up(planner)))
    # A plan long enough for the whole burst to arrive while it runs (a default plan takes ~0.1 s).
    [result] = harness.planner.set_parameters([Parameter("steps", value=400)])
    assert result.successful
    harness.planner.settle_configuration()
    warm_ups.clear()
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    plans = []
    running = threading.Thread(target=lambda: plans.append(harness.planner.plan_now()))
    running.start()
    assert spin_until(harness.executor, harness.planner.plan_lock.locked, timeout=10.0)
    for candidates in range(8, 28):   # a burst of sets while the plan runs
        start = time.monotonic()
        [result] = harness.planner.set_parameters([Parameter("candidates", value=candidates)])
        assert result.successful and time.monotonic() - start < 1.0
    running.join(timeout=300.0)
    assert len(plans[0].candidates) == 16 + 1        # the plan in progress kept its configuration (and the mean)
    harness.planner.settle_configuration()
    assert warm_ups == [27]                           # one build for the burst, of its last value
    harness.send_state()
    harness.settle()
    assert len(harness.planner.plan_now().candidates) == 27 + 1

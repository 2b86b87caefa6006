"""The planner node with keep-outs from landing/keep_outs: planned round, logged with the plan, drawn."""

from difftraj_msgs.msg import KeepOutArray
from mcap_ros2.reader import read_ros2_messages
from ros_support import spin_until
from visualization_msgs.msg import MarkerArray

from difftraj_ros.core import layout as L
from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.interfaces import MAP_QOS
from difftraj_ros.ros.keep_out_input import KEEP_OUT_MARKERS, KEEP_OUTS, keep_outs_to_msg
from difftraj_ros.vehicle.feasibility import keep_out_intrusion
from difftraj_ros.vehicle.problem import KeepOut, Problem

TOWER = KeepOut((1.3, 1.5, 0.0), (0.3, 0.3, 8.0))   # beside the default start (2, 2, 4), on its way down


def send_keep_outs(harness, volumes):
    publisher = harness.node.create_publisher(KeepOutArray, KEEP_OUTS, MAP_QOS)
    drawn = []
    harness.node.create_subscription(MarkerArray, KEEP_OUT_MARKERS, drawn.append, MAP_QOS)
    publisher.publish(keep_outs_to_msg(volumes, harness.now(), "map"))
    assert spin_until(harness.executor, lambda: harness.planner.keep_outs.current()[0] == tuple(volumes) and drawn)
    return drawn


def test_the_node_plans_round_the_volumes_it_receives_and_logs_them(harness, obstacle_map, tmp_path):
    drawn = send_keep_outs(harness, [TOWER])
    assert len(drawn[-1].markers) == 2   # DELETEALL, the tower
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert response.success, response.message
    trajectory, t_f = messages.trajectory_from_msg(harness.received["trajectory"][-1])
    problem = harness.planner.planner.config.problem_for(Problem().x0, trajectory[-1, L.R_XY])
    assert keep_out_intrusion(problem.replace(keep_outs=(TOWER,)), trajectory, t_f)[0] == 0.0
    harness.planner.close_log()
    [log] = tmp_path.glob("*.mcap")
    with open(log, "rb") as stream:
        logged = [m.ros_msg for m in read_ros2_messages(stream) if m.channel.topic == "/" + KEEP_OUTS]
    assert len(logged) == 1 and logged[0].volumes[0].semi_axes.z == 8.0


def test_a_state_inside_a_received_volume_is_refused_with_the_reason(harness, obstacle_map):
    send_keep_outs(harness, [KeepOut(tuple(Problem().x0[L.R]), (0.5, 0.5, 0.5))])
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    response = harness.request_plan()
    assert not response.success
    status, message = harness.statuses()[-1]
    assert status == PlanStatus.INVALID_INPUT and "inside keep-out 0" in message, message


def test_the_demo_with_a_tower_plans_round_it_logs_it_and_draws_it(tmp_path):
    from pathlib import Path

    from difftraj_ros.ros.demo import run_demo
    from difftraj_ros.vehicle.problem import load_keep_outs
    tower_file = Path(__file__).resolve().parents[2] / "config" / "keep_outs.json"
    result = run_demo(tmp_path, planner_parameters={"candidates": 8}, keep_outs_file=tower_file)
    plan, (tower,) = result.plan, load_keep_outs(tower_file)
    assert plan.status.accepted, plan.message
    problem = Problem(r0=tuple(plan.trajectory[0, L.R]), landing_site=None, keep_outs=(tower,))
    assert keep_out_intrusion(problem, plan.trajectory, plan.t_f)[0] == 0.0
    with open(result.log_path, "rb") as stream:
        assert any(m.channel.topic == "/" + KEEP_OUTS for m in read_ros2_messages(stream))
    assert result.figure_path.stat().st_size > 0

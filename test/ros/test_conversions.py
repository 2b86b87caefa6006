"""difftraj_ros.ros.conversions: round trips, rejections naming the field, markers, diagnostics, wire format."""

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from difftraj_msgs.msg import LanderState, Trajectory
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker

from difftraj_ros.core import layout
from difftraj_ros.core.risk_map import Ellipse, RiskMap
from difftraj_ros.ros.conversions import (
    InvalidMessage,
    candidate_markers,
    path_msg,
    plan_diagnostics,
    risk_map_from_msg,
    risk_map_to_msg,
    seconds_to_stamp,
    stamp_to_seconds,
    state_from_msg,
    state_to_msg,
    trajectory_from_msg,
    trajectory_to_msg,
)
from difftraj_ros.vehicle.problem import Problem

STAMP = Time(sec=12, nanosec=345_000_000)
K = 20


def trajectory(seed=0, k=K):
    """A random (k, 17) trajectory with unit quaternions and decreasing mass."""
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(k, layout.CHANNELS))
    z[:, layout.Q] /= np.linalg.norm(z[:, layout.Q], axis=1, keepdims=True)
    z[:, layout.M] = np.linspace(3.0, 2.5, k)
    return z


def risk_map():
    return RiskMap.from_obstacles([Ellipse(a=1.0, b=0.5, h=1.0, k=-1.0, alpha=0.3)], resolution=0.1)


def round_trip(msg):
    """``msg`` serialized and deserialized (a malformed message fails here)."""
    return deserialize_message(serialize_message(msg), type(msg))


def test_stamp_round_trip():
    assert stamp_to_seconds(STAMP) == pytest.approx(12.345)
    for t in (0.0, 12.345, 1e9 + 0.5, 2.9999999999, -1.25):
        assert stamp_to_seconds(seconds_to_stamp(t)) == pytest.approx(t, abs=1e-9)
    assert 0 <= seconds_to_stamp(2.9999999999).nanosec < 1_000_000_000
    with pytest.raises(ValueError, match="non-finite"):
        seconds_to_stamp(math.nan)


def test_state_round_trip():
    x0 = Problem(q0=(0.9659258, 0.0, 0.2588190, 0.0), w0=(0.01, -0.02, 0.0)).x0
    msg = round_trip(state_to_msg(x0, STAMP, "map"))
    assert msg.header.frame_id == "map" and msg.header.stamp == STAMP
    assert (msg.orientation.w, msg.orientation.y) == (x0[6], x0[8])
    expected = x0.copy()
    expected[layout.Q] /= np.linalg.norm(x0[layout.Q])
    np.testing.assert_allclose(state_from_msg(msg), expected, atol=1e-15)


def test_state_quaternion_within_tolerance_is_normalised():
    x0 = Problem().x0
    x0[layout.Q] *= 1.0 + 5e-4
    q = state_from_msg(state_to_msg(x0, STAMP, "map"))[layout.Q]
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("change, field, reason", [
    (lambda m: setattr(m.position, "z", math.nan), "LanderState.position", "finite"),
    (lambda m: setattr(m.velocity, "x", math.inf), "LanderState.velocity", "finite"),
    (lambda m: setattr(m.angular_velocity, "y", math.nan), "LanderState.angular_velocity", "finite"),
    (lambda m: setattr(m.orientation, "x", math.nan), "LanderState.orientation", "finite"),
    (lambda m: setattr(m, "mass", math.nan), "LanderState.mass", "finite"),
    (lambda m: setattr(m, "mass", 0.0), "LanderState.mass", "> 0"),
    (lambda m: setattr(m, "mass", -1.0), "LanderState.mass", "> 0"),
    (lambda m: setattr(m.orientation, "w", 1.01), "LanderState.orientation", "norm"),
    (lambda m: setattr(m.orientation, "w", 0.0), "LanderState.orientation", "zero quaternion"),
])
def test_state_rejections(change, field, reason):
    msg = state_to_msg(Problem().x0, STAMP, "map")
    change(msg)
    with pytest.raises(InvalidMessage, match=reason) as info:
        state_from_msg(msg)
    assert info.value.field == field and str(info.value).startswith(field)


def test_state_to_msg_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"state: expected shape \(14\)"):
        state_to_msg(np.zeros(13), STAMP, "map")


def test_risk_map_round_trip():
    original = risk_map()
    msg = round_trip(risk_map_to_msg(original, STAMP, "map"))
    assert msg.header.frame_id == "map" and msg.info.map_load_time == STAMP
    assert (msg.info.width, msg.info.height) == (80, 80)
    assert msg.info.origin.orientation.w == 1.0
    back = risk_map_from_msg(msg)
    assert back.risk.shape == original.risk.shape
    assert back.resolution == pytest.approx(original.resolution, rel=1e-7)  # float32 in the message
    np.testing.assert_allclose(back.origin, original.origin)
    np.testing.assert_allclose(back.risk, original.risk, atol=0.005)


def test_risk_map_unknown_cells_are_risky():
    msg = risk_map_to_msg(RiskMap(np.zeros((2, 3)), (0.0, 0.0), 0.5), STAMP, "map")
    msg.data[4] = -1
    assert risk_map_from_msg(msg).risk[1, 1] == 1.0


def set_data(values):
    def change(msg):
        msg.data = values
    return change


@pytest.mark.parametrize("change, field, reason", [
    (lambda m: setattr(m.info, "width", 0), "OccupancyGrid.info", "empty map"),
    (lambda m: setattr(m.info, "height", 0), "OccupancyGrid.info", "empty map"),
    (set_data([0] * 5), "OccupancyGrid.data", "wrong size"),
    (set_data([0, 0, 0, 0, 0, 101]), "OccupancyGrid.data", r"-1\.\.100"),
    (set_data([0, 0, -2, 0, 0, 0]), "OccupancyGrid.data", r"-1\.\.100"),
    (lambda m: setattr(m.info, "resolution", math.nan), "OccupancyGrid.info.resolution", "finite and > 0"),
    (lambda m: setattr(m.info, "resolution", 0.0), "OccupancyGrid.info.resolution", "finite and > 0"),
    (lambda m: setattr(m.info.origin.position, "x", math.inf), "OccupancyGrid.info.origin.position", "finite"),
    (lambda m: setattr(m.info.origin.orientation, "z", 0.1), "OccupancyGrid.info.origin.orientation",
     "rotated maps are unsupported"),
])
def test_risk_map_rejections(change, field, reason):
    msg = risk_map_to_msg(RiskMap(np.zeros((2, 3)), (0.0, 0.0), 0.5), STAMP, "map")
    change(msg)
    with pytest.raises(InvalidMessage, match=reason) as info:
        risk_map_from_msg(msg)
    assert info.value.field == field


def test_trajectory_round_trip():
    z = trajectory()
    msg = round_trip(trajectory_to_msg(z, 3.5, stamp=STAMP, frame_id="map", plan_id=7, status=Trajectory.STATUS_OK,
                                       input_stamp=Time(sec=11), landing_risk=0.25, scvx_iterations=np.int64(9),
                                       candidates_sampled=16, time_sampling=np.float32(0.5)))
    np.testing.assert_allclose(msg.time_from_start, np.linspace(0.0, 3.5, K))
    assert (msg.landing_site.x, msg.landing_site.y, msg.landing_site.z) == (z[-1, 0], z[-1, 1], 0.0)
    assert msg.fuel == pytest.approx(0.5)
    assert (msg.plan_id, msg.status, msg.input_stamp.sec) == (7, Trajectory.STATUS_OK, 11)
    assert (msg.scvx_iterations, msg.candidates_sampled) == (9, 16)
    assert (msg.landing_risk, msg.time_sampling, msg.t_f) == (0.25, 0.5, 3.5)
    back, t_f = trajectory_from_msg(msg)
    assert t_f == 3.5
    np.testing.assert_array_equal(back, z)


@pytest.mark.parametrize("field", ["positions", "velocities", "orientations", "angular_velocities", "masses",
                                   "thrusts"])
def test_trajectory_inconsistent_lengths_rejected(field):
    msg = trajectory_to_msg(trajectory(), 3.0, stamp=STAMP, frame_id="map", plan_id=0, status=Trajectory.STATUS_OK)
    setattr(msg, field, getattr(msg, field)[:-1])
    with pytest.raises(InvalidMessage, match="19 entries for 20 nodes") as info:
        trajectory_from_msg(msg)
    assert info.value.field == f"Trajectory.{field}"


def test_trajectory_other_rejections():
    def message():
        return trajectory_to_msg(trajectory(), 3.0, stamp=STAMP, frame_id="map", plan_id=0,
                                 status=Trajectory.STATUS_OK)
    with pytest.raises(InvalidMessage, match="empty trajectory"):
        trajectory_from_msg(Trajectory())
    msg = message()
    msg.masses[3] = math.nan
    with pytest.raises(InvalidMessage, match="Trajectory.masses: must be finite"):
        trajectory_from_msg(msg)
    msg = message()
    msg.t_f = 4.0
    with pytest.raises(InvalidMessage, match="Trajectory.time_from_start: nodes are not uniformly spaced"):
        trajectory_from_msg(msg)
    with pytest.raises(ValueError, match=r"trajectory: expected shape \(N, 17\)"):
        trajectory_to_msg(np.zeros((K, 14)), 3.0, stamp=STAMP, frame_id="map", plan_id=0, status=0)


def test_path_msg():
    z = trajectory()
    msg = round_trip(path_msg(z, STAMP, "map"))
    assert len(msg.poses) == K and msg.header.frame_id == "map"
    pose = msg.poses[-1]
    assert pose.header.stamp == STAMP
    assert (pose.pose.position.x, pose.pose.position.z) == (z[-1, 0], z[-1, 2])
    assert (pose.pose.orientation.w, pose.pose.orientation.z) == (z[-1, 6], z[-1, 9])


def test_candidate_markers():
    candidates = np.stack([trajectory(seed) for seed in range(3)])
    msg = round_trip(candidate_markers(candidates, np.array([0.0, 1.0, math.nan]), STAMP, "map", selected=1))
    markers = msg.markers
    assert len(markers) == 1 + 2 * 3
    assert markers[0].action == Marker.DELETEALL
    lines, spheres = markers[1::2], markers[2::2]
    assert [(m.ns, m.id, m.type) for m in lines] == [("candidates", i, Marker.LINE_STRIP) for i in range(3)]
    assert [(m.ns, m.id, m.type) for m in spheres] == [("landing_sites", i, Marker.SPHERE) for i in range(3)]
    assert all(len(m.points) == K for m in lines)
    assert (lines[0].color.r, lines[0].color.g, lines[0].color.a) == (0.0, 1.0, 0.5)   # risk 0: green
    assert (lines[1].color.r, lines[1].color.g, lines[1].color.a) == (1.0, 0.0, 1.0)   # selected, risk 1: red
    assert (lines[2].color.r, lines[2].color.g) == (1.0, 0.0)                          # NaN risk counts as 1
    assert lines[1].scale.x > lines[0].scale.x and spheres[1].scale.x > spheres[0].scale.x
    assert spheres[0].color == lines[0].color
    site = spheres[2].pose.position
    assert (site.x, site.y, site.z) == pytest.approx((candidates[2, -1, 0], candidates[2, -1, 1], 0.0), abs=1e-15)
    with pytest.raises(ValueError, match="selected"):
        candidate_markers(candidates, np.zeros(3), STAMP, "map", selected=3)
    with pytest.raises(ValueError, match="risks"):
        candidate_markers(candidates, np.zeros(2), STAMP, "map")


def test_plan_diagnostics():
    values = {"plan_id": 3, "landing_risk": 0.1, "t_f": np.float64(1 / 3), "accepted": True, "status": "ok"}
    msg = round_trip(plan_diagnostics("planner", DiagnosticStatus.WARN, "slow", values, STAMP))
    assert msg.header.stamp == STAMP and len(msg.status) == 1
    status = msg.status[0]
    assert (status.name, status.level, status.message, status.hardware_id) == ("planner", DiagnosticStatus.WARN,
                                                                              "slow", "difftraj_ros")
    assert {kv.key: kv.value for kv in status.values} == {
        "plan_id": "3", "landing_risk": "0.1", "t_f": repr(1 / 3), "accepted": "True", "status": "ok"}
    with pytest.raises(ValueError, match="level"):
        plan_diagnostics("planner", 1, "", {}, STAMP)


def test_occupancy_grid_default_is_rejected_as_empty():
    with pytest.raises(InvalidMessage, match="empty map"):
        risk_map_from_msg(OccupancyGrid())


def test_lander_state_default_is_rejected():
    """A default LanderState (mass 0) must not pass as a state."""
    with pytest.raises(InvalidMessage, match="mass"):
        state_from_msg(LanderState())


def test_plan_status_is_the_trajectory_message_status_constants():
    from difftraj_msgs.msg import Trajectory

    from difftraj_ros.planning.planner import PlanStatus

    constants = {name[len("STATUS_"):]: getattr(Trajectory, name) for name in dir(Trajectory)
                 if name.startswith("STATUS_")}
    assert constants == {status.name: status.value for status in PlanStatus}

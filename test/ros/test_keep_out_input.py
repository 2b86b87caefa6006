"""The keep-out input (difftraj_ros.ros.keep_out_input): message checks, markers, the subscription in a node."""

import math
from pathlib import Path

import pytest
from difftraj_msgs.msg import KeepOutArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_support import spin_until
from visualization_msgs.msg import Marker, MarkerArray

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros.conversions import InvalidMessage
from difftraj_ros.ros.keep_out_input import (
    KEEP_OUT_MARKERS,
    KEEP_OUTS,
    KeepOutInput,
    keep_out_markers,
    keep_outs_from_msg,
    keep_outs_to_msg,
)
from difftraj_ros.vehicle.problem import KeepOut, load_keep_outs

TOWER = KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0))
ROCK = KeepOut((-2.0, 1.0, 0.0), (0.8, 0.8, 0.8))
KEEP_OUTS_FILE = Path(__file__).resolve().parents[2] / "config" / "keep_outs.json"
TOWER_FILE = KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0))   # what config/keep_outs.json holds


def message(volumes=(TOWER, ROCK), frame_id="map"):
    return keep_outs_to_msg(volumes, stamp=KeepOutArray().header.stamp, frame_id=frame_id)


def test_a_message_round_trips_to_volumes():
    assert keep_outs_from_msg(message(), "map") == (TOWER, ROCK)
    assert keep_outs_from_msg(message(()), "map") == ()


def _with(field, value, index=1):
    msg = message()
    part, axis = field.split(".")
    setattr(getattr(msg.volumes[index], part), axis, value)
    return msg


@pytest.mark.parametrize("msg, field, reason", [
    (message(frame_id="odom"), "header.frame_id", "expected 'map'"),
    (_with("center.y", math.nan), "KeepOutArray.volumes[1].center", "must be finite"),
    (_with("semi_axes.z", math.inf), "KeepOutArray.volumes[1].semi_axes", "must be finite"),
    (_with("semi_axes.x", 0.0), "KeepOutArray.volumes[1].semi_axes", "must be positive"),
    (_with("semi_axes.y", -0.5, index=0), "KeepOutArray.volumes[0].semi_axes", "must be positive"),
    (message((TOWER,) * 5), "KeepOutArray.volumes", "5 volumes is more than max_keep_outs 4"),
])
def test_a_bad_message_is_refused_naming_the_field(msg, field, reason):
    with pytest.raises(InvalidMessage) as info:
        keep_outs_from_msg(msg, "map", max_volumes=4)
    assert info.value.field == field and reason in str(info.value), str(info.value)


def test_markers_draw_each_volume_at_its_size_after_clearing_the_last_set():
    markers = keep_out_markers((TOWER, ROCK), KeepOutArray().header.stamp, "map").markers
    assert markers[0].action == Marker.DELETEALL
    assert [m.id for m in markers[1:]] == [0, 1] and all(m.type == Marker.SPHERE for m in markers[1:])
    tower = markers[1]
    assert (tower.pose.position.x, tower.pose.position.y, tower.pose.position.z) == TOWER.center
    assert (tower.scale.x, tower.scale.y, tower.scale.z) == (0.8, 0.8, 6.0)
    assert tower.header.frame_id == "map" and 0 < tower.color.a < 1


def test_the_input_keeps_the_newest_valid_set_and_publishes_its_markers(ros_context, executor):
    node = Node("planner", context=ros_context)   # the markers are node-relative: planner/keep_outs
    reports = []
    keep_outs = KeepOutInput(node, lambda: ("map", 4), reports.append)
    listener = Node("listener", context=ros_context)
    drawn = []
    listener.create_subscription(MarkerArray, KEEP_OUT_MARKERS, drawn.append, names.MAP_QOS)
    publisher = listener.create_publisher(KeepOutArray, KEEP_OUTS, names.MAP_QOS)
    for n in (node, listener):
        executor.add_node(n)
    assert keep_outs.current() == ((), None) and keep_outs.log_record() is None
    publisher.publish(message())
    assert spin_until(executor, lambda: keep_outs.current()[0] == (TOWER, ROCK) and drawn)
    assert len(drawn[-1].markers) == 3
    topic, msg, latched, arrival_ns = keep_outs.log_record()
    assert topic == "/" + KEEP_OUTS and msg is keep_outs.current()[1] and latched and arrival_ns > 0
    publisher.publish(message(frame_id="odom"))   # refused: the last valid set stays
    assert spin_until(executor, lambda: reports)
    assert "frame 'odom'" in reports[0] and keep_outs.current()[0] == (TOWER, ROCK)
    assert "frame 'odom'" in keep_outs.rejected
    publisher.publish(message(()))                 # an empty list clears the set
    assert spin_until(executor, lambda: keep_outs.current()[0] == ())
    assert keep_outs.rejected is None


def test_the_stand_in_publishes_the_file_to_a_late_subscriber(ros_context, executor):
    from difftraj_ros.ros.keep_out_publisher import KeepOutPublisher
    publisher = KeepOutPublisher(context=ros_context, parameter_overrides=[
        Parameter("keep_outs_file", value=str(KEEP_OUTS_FILE))])
    executor.add_node(publisher)
    listener = Node("late_listener", context=ros_context)
    received = []
    listener.create_subscription(KeepOutArray, KEEP_OUTS, received.append, names.MAP_QOS)
    executor.add_node(listener)
    assert spin_until(executor, lambda: received)
    assert keep_outs_from_msg(received[0], "map") == load_keep_outs(KEEP_OUTS_FILE) == (TOWER_FILE,)


def test_the_stand_in_refuses_a_bad_file(ros_context, tmp_path):
    from difftraj_ros.ros.keep_out_publisher import KeepOutPublisher
    bad = tmp_path / "bad.json"
    bad.write_text('[{"center": [0, 0, 0], "semi_axes": [1, 0, 1]}]')
    with pytest.raises(ConfigError, match=r"keep_outs\[0\]: semi_axes: semi-axes must be positive"):
        KeepOutPublisher(context=ros_context, parameter_overrides=[Parameter("keep_outs_file", value=str(bad))])


def test_the_set_is_logged_to_mcap_and_reads_back_everywhere(ros_context, executor, tmp_path):
    """The record the planner writes with every plan (:meth:`KeepOutInput.log_record`) in a PlanLog file:
    read back by this package (rclpy), rosbags and mcap alike, marked transient local."""
    from log_readers import read_everywhere

    from difftraj_ros.ros.mcap_reader import decode, read_messages
    from difftraj_ros.ros.plan_log import PlanLog
    node = Node("planner", context=ros_context)   # the markers are node-relative: planner/keep_outs
    keep_outs = KeepOutInput(node, lambda: ("map", 4), lambda reason: None)
    listener = Node("perception", context=ros_context)
    publisher = listener.create_publisher(KeepOutArray, KEEP_OUTS, names.MAP_QOS)
    for n in (node, listener):
        executor.add_node(n)
    publisher.publish(message())
    assert spin_until(executor, lambda: keep_outs.log_record() is not None)
    log = PlanLog(tmp_path, lambda level, text: None)
    log.write([keep_outs.log_record()], node.get_clock().now().nanoseconds)
    path = log.path
    log.close()
    (logged,) = read_messages(path)
    assert logged.topic == "/" + KEEP_OUTS and logged.transient_local
    assert keep_outs_from_msg(decode(logged), "map") == (TOWER, ROCK)
    assert read_everywhere(path) == ["/" + KEEP_OUTS]

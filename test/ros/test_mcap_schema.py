"""What an MCAP log carries per type (ros/mcap_schema): rosbag2's ros2msg schema text and the type names."""

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from difftraj_msgs.msg import Trajectory
from std_msgs.msg import String

from difftraj_ros.ros.mcap_schema import DEFINITION_SEPARATOR, message_definition, type_name_of

REPO = Path(__file__).resolve().parents[2]


def msg_sections(definition):
    """``{name: text}`` of a concatenated definition (the root under ``None``)."""
    parts = definition.split(DEFINITION_SEPARATOR + "\n")
    sections = {None: parts[0]}
    for part in parts[1:]:
        header, text = part.split("\n", 1)
        assert header.startswith("MSG: ")
        assert header[5:] not in sections, f"{header} appears twice"
        sections[header[5:]] = text
    return sections


def test_definition_holds_the_type_then_every_nested_type_once():
    sections = msg_sections(message_definition("difftraj_msgs/msg/Trajectory"))
    assert sections[None].strip() == (REPO / "msg_schemas/msg/Trajectory.msg").read_text().strip()
    assert set(sections) == {None, "std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Point",
                             "geometry_msgs/Vector3", "geometry_msgs/Quaternion"}
    time_msg = Path(get_package_share_directory("builtin_interfaces")) / "msg" / "Time.msg"
    assert sections["builtin_interfaces/Time"].strip() == time_msg.read_text().strip()


def test_definition_resolves_same_package_names():
    # MapMetaData refers to geometry_msgs/Pose, whose fields say just "Point" and "Quaternion".
    sections = msg_sections(message_definition("nav_msgs/msg/OccupancyGrid"))
    assert set(sections) == {None, "std_msgs/Header", "builtin_interfaces/Time", "nav_msgs/MapMetaData",
                             "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion"}


def test_type_name_of_instances_and_classes():
    assert type_name_of(String()) == "std_msgs/msg/String"
    assert type_name_of(Trajectory) == "difftraj_msgs/msg/Trajectory"
    with pytest.raises(TypeError, match="not a ROS message"):
        type_name_of(3.0)

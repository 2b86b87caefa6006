"""What a ROS 2 MCAP file carries per message type and channel (as rosbag2 writes it).

Profile ``ros2``: one schema per message type, named ``pkg/msg/Type`` with encoding ``ros2msg``
(the type's .msg text followed by every nested type's, :func:`message_definition`); one channel
per (topic, type) with encoding ``cdr`` and rosbag2's ``offered_qos_profiles`` metadata
(:func:`offered_qos_profiles`, so a player knows which topics are transient local). Read by
Foxglove, ``rosbags`` and ``mcap_ros2``.
"""

import functools
import importlib
from pathlib import Path

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
DEFINITION_SEPARATOR = "=" * 80

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

# rosbag2's "never" duration (deadline, lifespan, liveliness lease).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
TRANSIENT_LOCAL_DURABILITIES = ("transient_local", 1)   # rosbag2's YAML name and older enum value


def split_type_name(type_name):
    """``(package, name)`` of ``pkg/msg/Type`` (or ``pkg/Type``); ValueError otherwise."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise ValueError(f"message type {type_name!r}: expected 'package/msg/Type'")


def type_name_of(msg):
    """``pkg/msg/Type`` of an rclpy message instance or class."""
    cls = msg if isinstance(msg, type) else type(msg)
    module = cls.__module__.split(".")
    if len(module) < 2 or module[1] != "msg" or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"{cls.__module__}.{cls.__name__} is not a ROS message class")
    return f"{module[0]}/msg/{cls.__name__}"


def message_class(type_name):
    """The rclpy message class of ``pkg/msg/Type``; ValueError if it is not installed."""
    package, name = split_type_name(type_name)
    try:
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"unknown message type {type_name!r}: no Python class {package}.msg.{name}") from exc
    return cls


@functools.cache
def _msg_text(type_name):
    """The installed .msg text of ``pkg/msg/Type``."""
    package, name = split_type_name(type_name)
    try:
        path = Path(get_package_share_directory(package)) / "msg" / f"{name}.msg"
        return path.read_text()
    except (PackageNotFoundError, OSError) as exc:
        raise ValueError(f"unknown message type {type_name!r}: no {package}/msg/{name}.msg in the "
                         f"ament index (is AMENT_PREFIX_PATH set?)") from exc


def _field_types(package, text):
    """The non-primitive field types of a .msg text, as ``pkg/msg/Type``, in order of appearance."""
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = line.split()[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVE_TYPES:
            continue   # constants are always primitive, so they end here too
        if "/" not in base:
            base = f"{package}/{base}"
        nested_package, name = split_type_name(base)
        yield f"{nested_package}/msg/{name}"


@functools.cache
def message_definition(type_name):
    """The rosbag2-style ``ros2msg`` schema text of ``pkg/msg/Type``.

    The type's own .msg text, then for every nested type (depth first, each once) a line of 80
    ``=``, a line ``MSG: pkg/Type`` and that type's .msg text.
    """
    package, name = split_type_name(type_name)
    root = f"{package}/msg/{name}"
    sections = [_msg_text(root)]
    seen = {root}
    pending = list(_field_types(package, sections[0]))[::-1]
    while pending:
        nested = pending.pop()
        if nested in seen:
            continue
        seen.add(nested)
        try:
            text = _msg_text(nested)
        except ValueError as exc:
            raise ValueError(f"{root}: nested type: {exc}") from exc
        nested_package, nested_name = split_type_name(nested)
        sections.append(f"{DEFINITION_SEPARATOR}\nMSG: {nested_package}/{nested_name}\n{text}")
        pending.extend(reversed(list(_field_types(nested_package, text))))
    return "\n".join(section.rstrip("\n") for section in sections) + "\n"


def offered_qos_profiles(transient_local):
    """rosbag2's ``offered_qos_profiles`` channel metadata (YAML): reliable, keep last 10
    (transient local: keep last 1)."""
    profile = {
        "history": "keep_last",
        "depth": 1 if transient_local else 10,
        "reliability": "reliable",
        "durability": "transient_local" if transient_local else "volatile",
        "deadline": dict(INFINITE_DURATION),
        "lifespan": dict(INFINITE_DURATION),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE_DURATION),
        "avoid_ros_namespace_conventions": False,
    }
    return yaml.safe_dump([profile], sort_keys=False)


def is_transient_local(channel_metadata):
    """Whether a channel's ``offered_qos_profiles`` metadata offers transient-local durability."""
    profiles = yaml.safe_load(channel_metadata.get("offered_qos_profiles", "")) or []
    return any(isinstance(p, dict) and p.get("durability") in TRANSIENT_LOCAL_DURABILITIES for p in profiles)

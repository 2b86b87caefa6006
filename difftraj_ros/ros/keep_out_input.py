"""Keep-out volumes from perception: ``difftraj_msgs/KeepOutArray`` on ``landing/keep_outs``, checked
like the risk map, and drawn as RViz markers beside the trajectory.

A message is judged whole (:func:`keep_outs_from_msg`): its frame must be the planner's, it may hold at
most ``max_volumes`` volumes, and every value must be finite with positive semi-axes; otherwise it is
refused with the reason (:class:`~difftraj_ros.ros.conversions.InvalidMessage`, naming the field) and the
last valid set stays in force. The topic is a map (reliable, transient local, depth 1): a late subscriber
gets the newest set, and an empty list clears it. :class:`KeepOutInput` holds the newest valid set.
"""

import threading

from difftraj_msgs.msg import KeepOut as KeepOutMsg
from difftraj_msgs.msg import KeepOutArray
from geometry_msgs.msg import Point, Pose, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.ros import interfaces as names
from difftraj_ros.ros.conversions import InvalidMessage
from difftraj_ros.vehicle.problem import KeepOut

KEEP_OUTS = "landing/keep_outs"            # difftraj_msgs/KeepOutArray, transient local (MAP_QOS)
KEEP_OUT_MARKERS = "planner/keep_outs"     # visualization_msgs/MarkerArray, one ellipsoid per volume
MAX_KEEP_OUTS = 16   # volumes per message: the sub-problem grows by 2K − 1 rows per volume
MARKER_COLOR = ColorRGBA(r=0.55, g=0.35, b=0.2, a=0.6)   # rock brown, translucent: the trajectory shows through


def keep_outs_from_msg(msg, frame_id, max_volumes=MAX_KEEP_OUTS):
    """``KeepOutArray`` → a tuple of :class:`~difftraj_ros.vehicle.problem.KeepOut`; raises InvalidMessage."""
    if msg.header.frame_id != frame_id:
        raise InvalidMessage("header.frame_id",
                             f"keep-outs are in frame {msg.header.frame_id!r}, expected {frame_id!r}")
    if len(msg.volumes) > max_volumes:
        raise InvalidMessage("KeepOutArray.volumes", f"{len(msg.volumes)} volumes is more than max_keep_outs "
                                                     f"{max_volumes}: merge or drop the farthest")
    volumes = []
    for i, volume in enumerate(msg.volumes):
        c, a = volume.center, volume.semi_axes
        try:
            volumes.append(KeepOut((c.x, c.y, c.z), (a.x, a.y, a.z)))
        except ConfigError as exc:
            raise InvalidMessage(f"KeepOutArray.volumes[{i}].{exc.field}", str(exc).split(": ", 1)[1]) from None
    return tuple(volumes)


def keep_outs_to_msg(keep_outs, stamp, frame_id):
    """A sequence of KeepOut → ``KeepOutArray`` (for the demo stand-in and tests)."""
    return KeepOutArray(header=Header(stamp=stamp, frame_id=frame_id),
                        volumes=[KeepOutMsg(center=Point(x=v.center[0], y=v.center[1], z=v.center[2]),
                                            semi_axes=Vector3(x=v.semi_axes[0], y=v.semi_axes[1], z=v.semi_axes[2]))
                                 for v in keep_outs])


def keep_out_markers(keep_outs, stamp, frame_id):
    """KeepOuts → ``MarkerArray``: a DELETEALL (the previous set's), then per volume ``i`` a SPHERE (ns
    ``keep_outs``, id ``i``) at its center scaled to its diameters ``2 (a, b, c)``."""
    header = Header(stamp=stamp, frame_id=frame_id)
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    for i, volume in enumerate(keep_outs):
        x, y, z = volume.center
        a, b, c = volume.semi_axes
        markers.append(Marker(header=header, ns="keep_outs", id=i, type=Marker.SPHERE, action=Marker.ADD,
                              pose=Pose(position=Point(x=x, y=y, z=z)), scale=Vector3(x=2 * a, y=2 * b, z=2 * c),
                              color=MARKER_COLOR))
    return MarkerArray(markers=markers)


class KeepOutInput:
    """The newest valid keep-out set of ``node`` from ``landing/keep_outs``, and its markers.

    ``settings()`` returns ``(frame_id, max_volumes)`` in force; ``report(reason)`` is told each refused
    message. Before any message the set is empty (no volumes known). Thread-safe.
    """

    def __init__(self, node, settings, report):
        self._node, self._settings, self._report = node, settings, report
        self._lock = threading.Lock()
        self._volumes, self._msg, self._arrival_ns, self.rejected = (), None, None, None
        self.subscription = node.create_subscription(KeepOutArray, KEEP_OUTS, self._receive, names.MAP_QOS)
        self.markers = node.create_publisher(MarkerArray, names.own(KEEP_OUT_MARKERS), names.MAP_QOS)   # node-relative

    def _receive(self, msg):
        frame_id, max_volumes = self._settings()
        try:
            volumes = keep_outs_from_msg(msg, frame_id, max_volumes)
        except InvalidMessage as exc:
            with self._lock:
                self.rejected = str(exc)
            self._report(f"keep-outs rejected: {exc}")
            return
        arrival_ns = self._node.get_clock().now().nanoseconds
        with self._lock:
            self._volumes, self._msg, self._arrival_ns, self.rejected = volumes, msg, arrival_ns, None
        self.markers.publish(keep_out_markers(volumes, msg.header.stamp, frame_id))

    def current(self):
        """``(volumes, msg)``: the newest valid set (a tuple of KeepOut) and its message (None before one)."""
        with self._lock:
            return self._volumes, self._msg

    def log_record(self):
        """The newest valid set as a plan log record ``(topic, msg, transient local, arrival ns)``, or None
        before one (:class:`~difftraj_ros.ros.plan_log.PlanLog`)."""
        with self._lock:
            return None if self._msg is None else (self.subscription.topic_name, self._msg, True, self._arrival_ns)

    def destroy(self):
        self._node.destroy_subscription(self.subscription)
        self._node.destroy_publisher(self.markers)

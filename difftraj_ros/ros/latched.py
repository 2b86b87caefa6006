"""What the latched stand-in publishers share (:mod:`risk_map_publisher`, :mod:`keep_out_publisher`).

Each publishes one message on a transient-local topic (:data:`~difftraj_ros.ros.interfaces.MAP_QOS`:
reliable, depth 1, so a subscriber that joins late still gets the last one) once at start and, with
``period_s`` > 0, again every period, restamped each time.
"""

from difftraj_ros.core.validation import as_scalar
from difftraj_ros.ros.interfaces import MAP_QOS


def period_and_frame(node):
    """The ``period_s`` (s, ≥ 0; 0: publish once) and ``frame_id`` parameters, declared on ``node``."""
    period = as_scalar("period_s", node.declare_parameter("period_s", 0.0).value, low=0.0)
    return period, node.declare_parameter("frame_id", "map").value


class LatchedTopic:
    """``msg`` published on ``topic`` of ``node`` now and every ``period_s`` (0: once), stamped each time
    (the rest of the message, ``info.map_load_time`` say, stays as built). ``schedule`` says which."""

    def __init__(self, node, msg_type, topic, msg, period_s):
        self._node, self.msg = node, msg
        self.publisher = node.create_publisher(msg_type, topic, MAP_QOS)
        self.publish()
        if period_s > 0.0:
            node.create_timer(period_s, self.publish)
        self.schedule = f"every {period_s} s" if period_s > 0.0 else "once (transient local)"

    def publish(self):
        """Publish the message, stamped now."""
        self.msg.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(self.msg)

"""A perception stand-in: publishes keep-out volumes as ``difftraj_msgs/KeepOutArray``.

Topic ``landing/keep_outs``, QoS RELIABLE + TRANSIENT_LOCAL, depth 1 (a subscriber that joins late still
gets the last set), as the risk map (:mod:`risk_map_publisher`).

Parameters
    ``keep_outs_file`` (string, '' = none: an empty set): a JSON/YAML list of ``{"center": [x, y, z],
    "semi_axes": [a, b, c]}`` volumes, or a problem file with a ``keep_outs`` key
    (:func:`~difftraj_ros.vehicle.problem.load_keep_outs`; ``config/keep_outs.json`` holds a tower).
    ``frame_id`` (string, 'map'): header frame.
    ``period_s`` (float, 0.0): 0 publishes once at start; > 0 also republishes every period (s).

Run: ``python -m difftraj_ros.ros.keep_out_publisher --ros-args -p keep_outs_file:=config/keep_outs.json``.
"""

import sys

from difftraj_msgs.msg import KeepOutArray
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from difftraj_ros.ros.keep_out_input import KEEP_OUTS, keep_outs_to_msg
from difftraj_ros.ros.latched import LatchedTopic, period_and_frame
from difftraj_ros.ros.runner import node_help, run_node
from difftraj_ros.vehicle.problem import load_keep_outs


class KeepOutPublisher(Node):
    """Node ``keep_out_publisher``; ``node_kwargs`` go to ``Node``. Invalid parameters (an unreadable or
    malformed file, a bad volume, a negative period) raise ConfigError at construction. ``keep_outs`` is
    the published tuple of KeepOut."""

    def __init__(self, **node_kwargs):
        super().__init__("keep_out_publisher", **node_kwargs)
        try:
            path = self.declare_parameter("keep_outs_file", "").value
            self.keep_outs = load_keep_outs(path) if path else ()
            period, frame_id = period_and_frame(self)
        except (ValueError, ParameterException):
            self.destroy_node()
            raise
        msg = keep_outs_to_msg(self.keep_outs, self.get_clock().now().to_msg(), frame_id)
        self.topic = LatchedTopic(self, KeepOutArray, KEEP_OUTS, msg, period)
        self.get_logger().info(f"publishing {self.topic.publisher.topic_name}: {len(self.keep_outs)} volumes in frame "
                               f"'{frame_id}' ({path or 'none'}), {self.topic.schedule}")


def main(argv=None):
    """``python -m difftraj_ros.ros.keep_out_publisher [--ros-args -p name:=value]``: runs until SIGINT or
    SIGTERM (exit 0); bad parameters exit 2 (:func:`~difftraj_ros.ros.runner.run_node`)."""
    return run_node(KeepOutPublisher, argv, help_text=lambda: node_help("keep_out_publisher", __doc__))


if __name__ == "__main__":
    sys.exit(main())

"""A perception stand-in: publishes a landing-site risk map as ``nav_msgs/OccupancyGrid``.

Topic ``landing/risk_map``, QoS RELIABLE + TRANSIENT_LOCAL, depth 1 (as ROS maps are
published: a subscriber that joins late still gets the last map). Cell values are
``round(100·risk)``; the grid layout is :mod:`difftraj_ros.core.risk_map`'s (metres, map frame).

Parameters
    ``risk_map_file`` (string, '' = none): an ``.npz`` risk grid or a ``.json`` obstacle list
    (:func:`~difftraj_ros.core.risk_map.load_risk_map`); overrides the obstacles below.
    ``obstacles_file`` (string, '' = built-in): a ``.json`` obstacle list on Table 3's grid; the
    built-in field is ``random_obstacle_field(np.random.default_rng(seed))``.
    ``seed`` (int, 0): seed of the built-in field.
    ``frame_id`` (string, 'map'): header frame.
    ``period_s`` (float, 0.0): 0 publishes once at start; > 0 also republishes every period (s).

Run: ``python -m difftraj_ros.ros.risk_map_publisher --ros-args -p obstacles_file:=config/obstacles.json``.
"""

import sys

import numpy as np
from nav_msgs.msg import OccupancyGrid
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from difftraj_ros.core.risk_map import RiskMap, load_obstacles, load_risk_map, random_obstacle_field
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.ros.conversions import risk_map_to_msg
from difftraj_ros.ros.interfaces import RISK_MAP
from difftraj_ros.ros.latched import LatchedTopic, period_and_frame
from difftraj_ros.ros.runner import node_help, run_node


class RiskMapPublisher(Node):
    """Node ``risk_map_publisher``; ``node_kwargs`` go to ``Node`` (context, parameter_overrides, ...).

    Invalid parameters (unreadable or malformed file, negative period) raise ConfigError at
    construction. ``risk_map`` is the published :class:`RiskMap`.
    """

    def __init__(self, **node_kwargs):
        super().__init__("risk_map_publisher", **node_kwargs)
        try:
            self.risk_map, source = self._load_map()
            period, frame_id = period_and_frame(self)
        except (ValueError, ParameterException):
            self.destroy_node()
            raise
        msg = risk_map_to_msg(self.risk_map, self.get_clock().now().to_msg(), frame_id)
        self.topic = LatchedTopic(self, OccupancyGrid, RISK_MAP, msg, period)   # map_load_time: construction
        height, width = self.risk_map.risk.shape
        self.get_logger().info(
            f"publishing {self.topic.publisher.topic_name}: {width} x {height} cells of {self.risk_map.resolution} m "
            f"from {self.risk_map.origin.tolist()} in frame '{frame_id}' ({source}), {self.topic.schedule}")

    def _load_map(self):
        """``(RiskMap, description of its source)`` from the map parameters."""
        risk_map_file = self.declare_parameter("risk_map_file", "").value
        obstacles_file = self.declare_parameter("obstacles_file", "").value
        seed = self.declare_parameter("seed", 0).value
        if seed < 0:
            raise ConfigError("seed", f"must be >= 0, got {seed}")
        if risk_map_file:
            return load_risk_map(risk_map_file), risk_map_file
        if obstacles_file:
            return RiskMap.from_obstacles(load_obstacles(obstacles_file)), obstacles_file
        obstacles = random_obstacle_field(np.random.default_rng(seed))
        return RiskMap.from_obstacles(obstacles), f"random field, seed {seed}"


def main(argv=None):
    """Console script ``risk_map_publisher [--ros-args -p name:=value]``: runs until SIGINT or SIGTERM (exit 0);
    bad parameters exit 2 (:func:`node_runner.run_node`)."""
    return run_node(RiskMapPublisher, argv, help_text=lambda: node_help("risk_map_publisher", __doc__))


if __name__ == "__main__":
    sys.exit(main())

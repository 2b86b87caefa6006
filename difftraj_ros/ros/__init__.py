"""The ROS 2 edge: everything that imports rclpy or the message packages.

Nodes (planner, stand-in publishers, replay), message conversions, the flat ROS parameter map, the
MCAP log, the node runner, the demo and the planner benchmark. Nothing below imports this package.
"""

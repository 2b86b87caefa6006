"""The ROS-free landing planner: composed sampling, ranking, SCvx refinement and acceptance checks."""

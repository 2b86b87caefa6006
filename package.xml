<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>difftraj_ros</name>
  <version>0.1.0</version>
  <description>
    Guidance for 6-DoF powered-descent landing: trajectories from composed diffusion
    models, refined with successive convexification (SCvx): the planner node, stand-in
    publishers, MCAP logging and replay, the SCvx solver, the dataset generator, a trained
    energy-based trajectory diffusion model and inference-time composition.
  </description>
  <maintainer email="maintainer@difftraj.invalid">difftraj_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>difftraj_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!--
    Pip-only dependencies, not declared here because rosdep has no keys for them
    that resolve on every platform: install them with pip into the Python that ROS
    uses (setup.py install_requires lists them too):
      cvxpy>=1.5, clarabel>=0.9, torch==2.13.0 (CPU build), mcap, mcap-ros2-support, matplotlib, tqdm.
  -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

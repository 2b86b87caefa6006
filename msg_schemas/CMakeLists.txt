cmake_minimum_required(VERSION 3.8)
project(difftraj_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/LanderState.msg"
  "msg/Trajectory.msg"
  "msg/PlanStatus.msg"
  "msg/PlanCandidates.msg"
  "msg/KeepOut.msg"
  "msg/KeepOutArray.msg"
  "action/PlanLanding.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs action_msgs
)

# The ROS 2 PyPI wheels export CMake targets whose include directories name paths of the machine
# that built them (e.g. /opt/python/cp311-cp311/include/python3.11). CMake refuses imported targets
# with non-existent include paths, so drop those entries. A regular ROS install has none: no-op.
function(drop_missing_include_dirs)
  get_property(targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs)
      set(kept "")
      foreach(dir IN LISTS dirs)
        if(EXISTS "${dir}" OR dir MATCHES "\\$<")
          list(APPEND kept "${dir}")
        endif()
      endforeach()
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
    endif()
  endforeach()
endfunction()
drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

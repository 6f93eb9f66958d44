cmake_minimum_required(VERSION 3.8)
project(rhomorph_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/LinkStats.msg"
  "msg/ModuleTelemetry.msg"
  "msg/ServoCommand.msg"
  "msg/MagnetCommand.msg"
  "msg/Connection.msg"
  "msg/ModuleState.msg"
  "msg/FleetConfiguration.msg"
  "msg/TreeNode.msg"
  "msg/LoopResidual.msg"
  "msg/KinematicTree.msg"
  "msg/ConnectDisconnectPair.msg"
  "msg/TargetShape.msg"
  "action/Reconfigure.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
# Sourcing the workspace sets ROS_PYTHON_CHECK_FIELDS=1 (unless set): rosidl's Python messages
# then refuse out-of-range fields instead of wrapping them (issue 17: edge 257 -> P1).
ament_environment_hooks(
  "${CMAKE_CURRENT_SOURCE_DIR}/env-hooks/ros_python_check_fields.dsv.in"
  "${CMAKE_CURRENT_SOURCE_DIR}/env-hooks/ros_python_check_fields.sh.in")
ament_package()

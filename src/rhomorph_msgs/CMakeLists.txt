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
ament_package()

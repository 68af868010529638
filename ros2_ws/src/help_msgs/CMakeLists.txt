cmake_minimum_required(VERSION 3.8)
project(help_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Auth.msg"
  "msg/GridCell.msg"
  "msg/Region.msg"
  "msg/Conflict.msg"
  "msg/HelpRequest.msg"
  "msg/HelpOffer.msg"
  "msg/HelpConfirmation.msg"
  "msg/HelpAck.msg"
  "msg/RobotState.msg"
  "msg/WorldState.msg"
  "srv/PlanPath.srv"
  "srv/Control.srv"
  "srv/Generate.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

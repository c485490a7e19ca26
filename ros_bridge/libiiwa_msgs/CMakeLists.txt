cmake_minimum_required(VERSION 3.8)
project(libiiwa_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

# Every .srv the bridge uses (ros_bridge/services.py lists which service has which type).
rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/CommandCartesianPose.srv"
  "srv/CommandCircularMotion.srv"
  "srv/CommandJointPosition.srv"
  "srv/GetBool.srv"
  "srv/GetError.srv"
  "srv/OverlayDesiredForce.srv"
  "srv/OverlayLissajousPattern.srv"
  "srv/OverlaySinePattern.srv"
  "srv/OverlaySpiralPattern.srv"
  "srv/SetArray.srv"
  "srv/SetNumber.srv"
  "srv/SetString.srv"
  "srv/SetTool.srv"
  "srv/SetXYZABC.srv"
  "srv/SetXYZABCParam.srv"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

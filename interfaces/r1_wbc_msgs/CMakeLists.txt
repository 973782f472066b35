cmake_minimum_required(VERSION 3.16)
project(r1_wbc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/GroupStatus.msg"
  "msg/ChassisStatus.msg"
  "msg/LoopStatus.msg"
  "msg/BatteryStatus.msg"
  "msg/ControllerStatus.msg"
  "srv/ApplyWrench.srv"
  "srv/InjectError.srv"
  "srv/SetFeedback.srv"
  "srv/SetSticks.srv"
  "srv/SetBattery.srv"
  "srv/CheckReach.srv"
  "srv/PlanHands.srv"
  DEPENDENCIES geometry_msgs std_msgs
)

# Cure for the PyPI wheels of ROS 2 (see ../cmake/drop_missing_include_dirs.cmake); after the generate step,
# which pulls in more imported targets.
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/drop_missing_include_dirs.cmake)
drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

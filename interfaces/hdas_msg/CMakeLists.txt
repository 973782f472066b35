cmake_minimum_required(VERSION 3.16)
project(hdas_msg)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MotorControl.msg"
  "msg/FeedbackStatus.msg"
  "msg/FeedbackStatusDetail.msg"
  "msg/Bms.msg"
  "msg/ControllerSignal.msg"
  "msg/ControllerSignalStamped.msg"
  "srv/FunctionFrame.srv"
  DEPENDENCIES std_msgs
)

# Cure for the PyPI wheels of ROS 2 (see ../cmake/drop_missing_include_dirs.cmake); after the generate step,
# which pulls in more imported targets.
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/drop_missing_include_dirs.cmake)
drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

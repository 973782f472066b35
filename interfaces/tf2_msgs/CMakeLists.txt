cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# The message of ROS 2's tf2_msgs that /tf and /tf_static carry, built here only where no ROS 2 install provides
# tf2_msgs (the PyPI wheels have none): the same type name and fields, so its type hash is the upstream one and it
# interoperates with tf2, RViz and Foxglove. On a machine with ROS 2 from apt, the system's tf2_msgs is used.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

# Cure for the PyPI wheels of ROS 2 (see ../cmake/drop_missing_include_dirs.cmake); after the generate step,
# which pulls in more imported targets.
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/drop_missing_include_dirs.cmake)
drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# tf2_msgs/TFMessage, built in the workspace because PyPI has no tf2_msgs wheel.
# The definition is geometry2's own (one line), so the type hash equals a ROS install's
# (RIHS01_e369d0f0...): wire-compatible with RViz, Foxglove and every tf2 listener.
# On a full ROS install the system's tf2_msgs is used instead: `make build` skips this
# package when one is found (scripts/build.sh), so it never shadows the real one.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()

cmake_minimum_required(VERSION 3.20)
project(activeclass_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# The PyPI ROS 2 wheels export CMake targets whose include directories point
# at the wheel builder's Python (/opt/python/...). This is a no-op on a
# regular ROS 2 install; see cmake/wheel_fixups.cmake.
include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/wheel_fixups.cmake")
activeclass_fix_imported_python_includes()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Signature.msg"
  "msg/TypeDetection.msg"
  "msg/TargetObservation.msg"
  "msg/Belief.msg"
  "msg/PlannedAction.msg"
  "msg/ClassificationDecision.msg"
  "msg/GroundTruth.msg"
  "msg/TargetPosition.msg"
  "srv/ResetEpisode.srv"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

cmake_minimum_required(VERSION 3.8)
project(libiiwa_ros)

find_package(ament_cmake REQUIRED)

# Nothing to compile: the node is ros_bridge.node from the pip-installed libiiwa. The executable goes
# where launch_ros looks for Node(package="libiiwa_ros", executable="iiwa_bridge").
install(PROGRAMS scripts/iiwa_bridge DESTINATION lib/${PROJECT_NAME})
install(DIRECTORY launch DESTINATION share/${PROJECT_NAME})

ament_package()

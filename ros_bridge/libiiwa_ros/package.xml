<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>libiiwa_ros</name>
  <version>0.2.0</version>
  <description>The libiiwa ROS 2 bridge as a ROS package: the node's executable (iiwa_bridge, which runs
    ros_bridge.node from the libiiwa installed in the Python that runs it) and its launch file, so that
    launch_ros Node actions, namespaces, remappings and global parameters apply to it.</description>
  <maintainer email="libiiwa@example.invalid">libiiwa maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>libiiwa_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

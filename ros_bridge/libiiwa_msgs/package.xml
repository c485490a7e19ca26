<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>libiiwa_msgs</name>
  <version>0.2.0</version>
  <description>Service definitions of the libiiwa ROS 2 bridge (ros_bridge.node): settings, overlays,
    tools, circular motion and state queries of a KUKA LBR iiwa driven over the libiiwa protocol.</description>
  <maintainer email="libiiwa@example.invalid">libiiwa maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>unitree_hg</name>
  <version>0.1.0</version>
  <description>Unitree G1 (hg) low-level messages: LowCmd, LowState and their parts, as the robot speaks them
    on rt/lowcmd and rt/lowstate (ROS topics /lowcmd and /lowstate). Field layout as published by Unitree.</description>
  <maintainer email="head@example.com">HEAD developers</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>

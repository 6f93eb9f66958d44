<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rhomorph_kinematics</name>
  <version>0.1.0</version>
  <description>Kinematic model of RhoMorph modules: geometry, kinematic tree, loop constraints, morph IK, mechanics; and the kinematics node.</description>
  <maintainer email="dev@rhomorph.invalid">RhoMorph developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- optional at run time: without it the node logs once and publishes no /tf -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rhomorph_common</exec_depend>
  <exec_depend>rhomorph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rhomorph_common</name>
  <version>0.1.0</version>
  <description>The rclpy helpers every RhoMorph node uses: threads serving subscriptions, a spinning
    background node, QoS profiles, parameter declaration, the shutdown pattern of a main.</description>
  <maintainer email="dev@rhomorph.invalid">RhoMorph developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

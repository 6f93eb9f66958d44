<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rhomorph_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of a RhoMorph fleet: configuration files, launch files, the process-based bringup, recording and analysis tools.</description>
  <maintainer email="dev@rhomorph.invalid">RhoMorph developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rhomorph_msgs</exec_depend>
  <exec_depend>rhomorph_common</exec_depend>
  <exec_depend>rhomorph_kinematics</exec_depend>
  <exec_depend>rhomorph_driver</exec_depend>
  <exec_depend>rhomorph_planner</exec_depend>
  <!-- Dependencies run one way: rhomorph_experiments (the demo, the scenarios) builds on
       this package; nothing here uses rhomorph_experiments. -->
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

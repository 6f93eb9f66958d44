<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rhomorph_experiments</name>
  <version>0.1.0</version>
  <description>Recording RhoMorph runs to rosbag2 (MCAP) and reproducing the paper's experiments as figures.</description>
  <maintainer email="dev@rhomorph.invalid">RhoMorph developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <exec_depend>rhomorph_msgs</exec_depend>
  <exec_depend>rhomorph_common</exec_depend>
  <exec_depend>rhomorph_kinematics</exec_depend>
  <exec_depend>rhomorph_driver</exec_depend>
  <!-- scenario reconfig: the planner's action and the bringup supervisor/config files -->
  <exec_depend>rhomorph_planner</exec_depend>
  <exec_depend>rhomorph_bringup</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (PyPI, pure Python): bag writer/reader and typestore -->
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

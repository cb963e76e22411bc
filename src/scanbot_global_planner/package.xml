<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>scanbot_global_planner</name>
  <version>0.1.0</version>
  <description>Global region-of-interest policy (learned and classical) and its training; the global_policy node.</description>
  <maintainer email="dev@scanbot.invalid">ScanBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>scanbot_common</exec_depend>
  <exec_depend>scanbot_sim_bridge</exec_depend>
  <exec_depend>scanbot_perception</exec_depend>
  <exec_depend>scanbot_navigation</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

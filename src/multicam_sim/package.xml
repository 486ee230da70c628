<?xml version="1.0"?>
<package format="3">
  <name>multicam_sim</name>
  <version>0.1.0</version>
  <description>Simulated abdomen (tissue, wall, tool, three magnetically anchored cameras), its ROS nodes and magnet drivers.</description>
  <maintainer email="multicam@example.org">multicam developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>multicam_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

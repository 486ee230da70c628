<?xml version="1.0"?>
<package format="3">
  <name>multicam_bringup</name>
  <version>0.1.0</version>
  <description>The multicam command line, launcher and launch files.</description>
  <maintainer email="multicam@example.org">multicam developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>multicam_common</exec_depend>
  <exec_depend>multicam_sim</exec_depend>
  <exec_depend>multicam_policy</exec_depend>
  <exec_depend>multicam_metrics</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blade_recorder</name>
  <version>0.1.0</version>
  <description>Recorder (raw CDR to rosbag2-layout MCAP) and replay of the active-blade loop topics.</description>
  <maintainer email="maintainers@active-blade-loop.org">active-blade-loop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>msgs_schema</exec_depend>
  <!-- `record` checks what it records as the loop nodes check their inputs -->
  <exec_depend>blade_node_base</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosdep key (pip): mcap-ros2-support, which brings the mcap library too -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <!-- pip-only (no rosdep key): this package's code is the blade_ros library
       (blade_ros/recorder.py, blade_ros/cli.py), which imports blade_model; both come with the
       active-blade-loop distribution of this repository (`pip install` the repository), which
       also brings their Python requirements (pyproject.toml). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blade_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the active-blade loop: starts the plant, estimator and LQR nodes (and the recorder) as processes or in one process, and summarizes the run.</description>
  <maintainer email="maintainers@active-blade-loop.org">active-blade-loop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>blade_sim_node</exec_depend>
  <exec_depend>estimator_node</exec_depend>
  <exec_depend>lqr_node</exec_depend>
  <exec_depend>blade_recorder</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

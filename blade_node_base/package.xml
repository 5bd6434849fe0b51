<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blade_node_base</name>
  <version>0.1.0</version>
  <description>Base of the active-blade loop nodes: LoopNode, parameter specs, design loading, input checks, wire helpers, node errors and the process entry point.</description>
  <maintainer email="maintainers@active-blade-loop.org">active-blade-loop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>msgs_schema</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <!-- pip-only (no rosdep key): blade_model, blade_loop and blade_ros, the libraries this package imports,
       come with the active-blade-loop distribution of this repository (`pip install` the
       repository), which also brings their Python requirements (scipy, numba, mcap, ...:
       pyproject.toml). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

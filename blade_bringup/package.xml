<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blade_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the active-blade loop: starts the plant, estimator and LQR nodes (and the recorder) as processes or in one process, and summarizes the run.</description>
  <maintainer email="maintainers@active-blade-loop.org">active-blade-loop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>blade_node_base</exec_depend>
  <exec_depend>blade_sim_node</exec_depend>
  <exec_depend>estimator_node</exec_depend>
  <exec_depend>lqr_node</exec_depend>
  <exec_depend>blade_recorder</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- launch/loop.launch.py: ros2 launch blade_bringup loop.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- pip-only (no rosdep key): blade_loop and blade_ros (and through them blade_model), the
       libraries this package imports, come with the active-blade-loop distribution of this
       repository (`pip install` the repository), which also brings their Python requirements
       (pyproject.toml). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

"""ROS 2 side of the active-blade loop: topic table, recorder, replay and MCAP reading.

Serialization and storage live here only: `cdr` (the step index, the flat-layout codec of the
loop messages), `bag_writer` (writing rosbag2-layout MCAP, also of time series) and
`bag_reader` (reading it, decoding with mcap_ros2 or `cdr`). Other packages read and write
recordings through them. rclpy's and rcl's internals are used in `rcl_compat` only.

Nothing here imports rclpy at module import time except `recorder`, `replay` and `rcl_compat`,
so the topic table and the MCAP reader work in any Python environment.
"""

from __future__ import annotations

from blade_ros.errors import BladeRosError, McapReadError, RecorderError, ReplayError

__all__ = ["BladeRosError", "McapReadError", "RecorderError", "ReplayError"]

"""ROS 2 side of the active-blade loop: topic table, recorder, replay and MCAP reading.

Nothing here imports rclpy at module import time except `recorder` and `replay`, so the topic
table and the MCAP reader work in any Python environment.
"""

from __future__ import annotations

from blade_ros.errors import BladeRosError, McapReadError, RecorderError, ReplayError

__all__ = ["BladeRosError", "McapReadError", "RecorderError", "ReplayError"]

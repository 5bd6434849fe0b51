"""The base of the active-blade loop nodes (in the spirit of ros2_control's
``controller_interface``): `LoopNode`, parameter specs, the node's design, input checks, wire
helpers, node errors and the one process entry point. The plant, estimator and LQR node
packages depend on it and on nothing of each other.

Importing this package loads nothing heavy; import the submodules (``node`` needs rclpy).
"""

from __future__ import annotations

from .errors import (
    EXIT_CONFIG,
    EXIT_ERROR,
    NodeConfigError,
    NodeError,
)

__all__ = [
    "EXIT_CONFIG",
    "EXIT_ERROR",
    "NodeConfigError",
    "NodeError",
]

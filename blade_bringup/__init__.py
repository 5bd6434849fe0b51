"""Bringup of the active-blade loop (in the spirit of a ROS ``*_bringup`` package): starting
the node set as processes or in one process, the run's configuration and its summary.

It talks to the nodes through their parameters, summary files and the plant's ready file, and
to the recorder through its public API (`blade_ros.recorder`). Importing this package loads
no rclpy.
"""

from __future__ import annotations

from .config import LoopConfig
from .errors import EXIT_INTERRUPTED, LoopConfigError, LoopError
from .inprocess import run_in_process
from .processes import child_environment, run_processes
from .summary import LoopSummary

__all__ = [
    "EXIT_INTERRUPTED",
    "LoopConfig",
    "LoopConfigError",
    "LoopError",
    "LoopSummary",
    "child_environment",
    "run_in_process",
    "run_processes",
]

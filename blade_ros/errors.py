"""Exceptions of the blade_ros package (one root, one subclass per concern)."""

from __future__ import annotations

__all__ = [
    "BladeRosError",
    "McapReadError",
    "ParameterError",
    "RclCompatError",
    "RecorderError",
    "ReplayError",
]


class BladeRosError(Exception):
    """Root of every error raised by blade_ros."""


class RecorderError(BladeRosError):
    """The recorder cannot start, write or finalize its output file."""


class ReplayError(BladeRosError):
    """A recording cannot be replayed (unknown topic, bad remap, unreadable file)."""


class McapReadError(BladeRosError):
    """A recording cannot be read or lacks what the reader needs."""


class RclCompatError(BladeRosError):
    """The installed rclpy / rmw is not the one `blade_ros.rcl_compat` was written for (raised
    when that module is imported; one line naming what was expected and what was found), or
    rcl did something that module's mirror of its structures does not allow for."""


class ParameterError(BladeRosError, ValueError):
    """A ROS parameter was given a value of the wrong type (names the parameter, the value
    and the type expected)."""

"""Exceptions of the blade_ros package (one root, one subclass per concern)."""

from __future__ import annotations

__all__ = ["BladeRosError", "McapReadError", "ParameterError", "RecorderError", "ReplayError"]


class BladeRosError(Exception):
    """Root of every error raised by blade_ros."""


class RecorderError(BladeRosError):
    """The recorder cannot start, write or finalize its output file."""


class ReplayError(BladeRosError):
    """A recording cannot be replayed (unknown topic, bad remap, unreadable file)."""


class McapReadError(BladeRosError):
    """A recording cannot be read or lacks what the reader needs."""


class ParameterError(BladeRosError, ValueError):
    """A ROS parameter was given a value of the wrong type (names the parameter, the value
    and the type expected)."""

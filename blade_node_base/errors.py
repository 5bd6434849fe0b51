"""Errors and exit codes of the loop nodes (one root, `NodeError`)."""

from __future__ import annotations

__all__ = [
    "EXIT_CONFIG",
    "EXIT_ERROR",
    "NodeConfigError",
    "NodeError",
]

#: Process exit codes of a loop node (``ros2 run``): 0 clean, then these.
EXIT_ERROR = 1
EXIT_CONFIG = 2


class NodeError(Exception):
    """Root of every error a loop node raises."""


class NodeConfigError(NodeError, ValueError):
    """A node's parameters are invalid or inconsistent (the message names the parameter)."""


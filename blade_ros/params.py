"""ROS parameter specifications: one `ParamSpec` per parameter (default and description) and
their declaration on a node. Used by the loop nodes and the recorder alike."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

__all__ = ["ParamSpec", "declare"]


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: default value (fixes its type) and description."""

    default: Any
    description: str


def declare(node: Node, specs: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` (with descriptions) and return their values."""
    from rcl_interfaces.msg import ParameterDescriptor  # type: ignore[import-untyped]

    out: dict[str, Any] = {}
    for name, spec in specs.items():
        node.declare_parameter(name, spec.default,
                               ParameterDescriptor(description=spec.description))
        out[name] = node.get_parameter(name).value
    return out

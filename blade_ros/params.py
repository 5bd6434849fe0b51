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


_TYPE_NAMES = {bool: "a boolean (true / false)", int: "an integer", float: "a float",
               str: "a string", list: "a list"}


def declare(node: Node, specs: Mapping[str, ParamSpec], *, read_only: bool = False
            ) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` (with descriptions; ``read_only``: set once, at the
    start, as a ROS parameter descriptor says) and return their values.

    Raises:
        ParameterError: a value (``-p``, ``--params-file``, overrides) of the wrong type.
    """
    from rcl_interfaces.msg import ParameterDescriptor  # type: ignore[import-untyped]
    from rclpy.exceptions import InvalidParameterTypeException

    from blade_ros.errors import ParameterError

    out: dict[str, Any] = {}
    for name, spec in specs.items():
        try:
            node.declare_parameter(name, spec.default,
                                   ParameterDescriptor(description=spec.description,
                                                       read_only=read_only))
        except InvalidParameterTypeException as exc:
            kind = _TYPE_NAMES.get(type(spec.default), type(spec.default).__name__)
            given_int = "of type 'INTEGER'" in str(exc)
            hint = (" (write it with a decimal point, e.g. 2.0)"
                    if isinstance(spec.default, float) and given_int else "")
            msg = (f"parameter {name}: {exc}; expected {kind} like {spec.default!r}{hint}"
                   f" — {spec.description}")
            raise ParameterError(msg) from None
        out[name] = node.get_parameter(name).value
    return out

"""Entry point of ``ros2 run blade_sim_node blade_sim`` (and ``python -m blade_sim_node.main``).

Every option is a ROS parameter: ``--ros-args -p name:=value``, ``--params-file FILE``,
remapping (``-r from:=to``, ``-r __node:=name``) and ``-p use_sim_time:=true`` work as for
any rclpy node. Exit codes: 0 clean, 1 error, 2 bad parameters, 4 design mismatch.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM (or the end of ``duration``)."""
    from blade_sim_node.common import run_main

    from .node import BladeSimNode

    def factory(context: Any) -> BladeSimNode:
        return BladeSimNode(context)

    return run_main("blade_sim", factory, argv)


if __name__ == "__main__":
    sys.exit(main())

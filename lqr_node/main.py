"""`ros2 run lqr_node lqr`
(and ``python -m lqr_node.main``): see :mod:`blade_node_base.main`."""

from __future__ import annotations

import sys

from blade_node_base.main import entry_point

from .node import LqrNode

__all__ = ["main"]

main = entry_point("lqr", LqrNode)

if __name__ == "__main__":
    sys.exit(main(None))

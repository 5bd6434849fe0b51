"""`ros2 run blade_sim_node blade_sim`
(and ``python -m blade_sim_node.main``): see :mod:`blade_node_base.main`."""

from __future__ import annotations

import sys

from blade_node_base.main import entry_point

from .node import BladeSimNode

__all__ = ["main"]

main = entry_point("blade_sim", BladeSimNode)

if __name__ == "__main__":
    sys.exit(main(None))

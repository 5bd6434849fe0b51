"""`ros2 run estimator_node estimator`
(and ``python -m estimator_node.main``): see :mod:`blade_node_base.main`."""

from __future__ import annotations

import sys

from blade_node_base.main import entry_point

from .node import EstimatorNode

__all__ = ["main"]

main = entry_point("estimator", EstimatorNode)

if __name__ == "__main__":
    sys.exit(main(None))

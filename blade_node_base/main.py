"""The process entry point of every loop node (``ros2 run <pkg> <exe>``).

Every option is a ROS parameter: ``--ros-args -p name:=value``, ``--params-file FILE``,
remapping (``-r from:=to``, ``-r __node:=name``) and ``-p use_sim_time:=true`` work as for
any rclpy node. Exit codes: 0 clean, `EXIT_ERROR` 1, `EXIT_CONFIG` 2 (bad parameters, a
refused real-time priority, a missing or unsafe loop key, an rclpy / rmw that
`blade_ros.rcl_compat` refuses). Nothing a peer sends ends a
node: messages it cannot accept are rejected and counted.
"""

from __future__ import annotations

import gc
import os
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from .errors import (
    EXIT_CONFIG,
    EXIT_ERROR,
    NodeConfigError,
)

if TYPE_CHECKING:
    from rclpy.context import Context

    from .node import LoopNode

__all__ = ["entry_point", "run_main"]


def entry_point(name: str, node_class: Callable[..., LoopNode]
                ) -> Callable[[Sequence[str] | None], int]:
    """The ``main(argv=None) -> exit code`` of a node package: runs ``node_class(context)``
    in this process until SIGINT/SIGTERM or until it finishes (see :func:`run_main`)."""

    def main(argv: Sequence[str] | None = None) -> int:
        return run_main(name, node_class, argv)

    main.__doc__ = f"Run the {name} node in this process; returns the exit code."
    return main


def run_main(name: str, factory: Callable[[Context], Any],
             argv: Sequence[str] | None = None) -> int:
    """Run one node in its own process until SIGINT/SIGTERM or until it finishes, on the
    executor `blade_ros.executor.make_executor` gives (the lean `LoopExecutor` by default).

    ``$BLADE_RT_PRIORITY`` (`blade_ros.rtsched`) > 0 runs every thread of the process under
    SCHED_FIFO at that priority, set before rclpy starts its DDS threads (they inherit it).

    Discovery stays on this host unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set (a
    multi-host loop: SUBNET, or keep LOCALHOST and name the other hosts in
    ``ROS_STATIC_PEERS``): a node started by hand does not announce itself to the whole LAN
    by default.
    """
    from blade_ros.errors import RclCompatError
    from blade_ros.rtsched import SchedulingError, realtime_priority

    if not os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

    try:
        from blade_ros import rcl_compat  # noqa: F401 - its version gate, before rclpy starts

        with realtime_priority():
            return _run_node(name, factory, list(sys.argv if argv is None else argv))
    except (SchedulingError, RclCompatError) as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG


def _run_node(name: str, factory: Callable[[Context], Any], args: list[str]) -> int:
    from blade_ros.executor import EXECUTOR_ENV, make_executor, profiled
    from blade_ros.session import ros_session

    code = 0
    node: Any = None
    with ros_session(args) as (context, stop):
        try:
            node = factory(context)
        except NodeConfigError as exc:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        if node.key is not None and os.environ.get(EXECUTOR_ENV) == "rclpy":
            print(f"{name}: ${EXECUTOR_ENV}=rclpy gives no publisher GID, which every message "
                  "tag is bound to: use the loop executor, or -p authenticate:=false",
                  file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = make_executor(context)
        executor.add_node(node)
        for companion in node.companions:
            executor.add_node(companion.node)
        # Everything built so far (design, numpy, rclpy) lives for the whole run: keep it out
        # of the cyclic collector's generations, so a full collection during the loop scans
        # only what the loop allocates.
        gc.freeze()
        try:
            with profiled(name):
                while not stop["signal"] and not (node.finished and not node.linger):
                    executor.spin_once(timeout_sec=0.1)
        except NodeConfigError as exc:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = EXIT_CONFIG
        node.finish_companions(executor)
        node.close()
        if node.fatal is not None and code == 0:
            print(f"{name}: {node.fatal}", file=sys.stderr, flush=True)
            code = EXIT_ERROR
        executor.shutdown()
        node.destroy_node()
    return code

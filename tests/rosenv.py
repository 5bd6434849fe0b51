"""The ROS 2 environment of the ROS and node tests, set by their conftests before rclpy loads.

Each test directory gets its own DDS domain range (derived from the pytest process id, so
parallel runs on one machine do not see each other's topics); discovery stays on localhost;
this venv is on the ament prefix path (the interfaces and `ros2 run` layout live there);
nodes the tests start by hand find a loop key of the test session in $BLADE_LOOP_KEY_FILE
(`blade loop` and `run_in_process` make their own per run).
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile

import pytest

from blade_node_base.auth import KEY_ENV, write_key


def configure(domain_base: int) -> str | None:
    """Set the environment (children inherit it); the set-up error text, or None when rclpy
    and the msgs_schema interfaces import."""
    os.environ["ROS_DOMAIN_ID"] = str(domain_base + os.getpid() % 100)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not os.environ.get(KEY_ENV):
        directory = tempfile.mkdtemp(prefix="blade-test-key-")
        atexit.register(shutil.rmtree, directory, ignore_errors=True)
        os.environ[KEY_ENV] = str(write_key(os.path.join(directory, "loop.key")))
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    try:
        import rclpy  # noqa: F401

        from msgs_schema.msg import SensorVoltages  # type: ignore[attr-defined]  # noqa: F401
    except ImportError as exc:  # set-up problem, reported clearly
        return (f"the ROS 2 interfaces are not installed in {sys.prefix} ({exc}); "
                f"run tools/setup_ros.sh {sys.prefix} (./run test does this)")
    return None


def require(setup_error: str | None) -> None:
    """Fail (not skip) a ROS test when the interfaces are not built."""
    if setup_error is not None:
        pytest.fail(setup_error)


def fifo_allowed() -> bool:
    """Whether this process may use SCHED_FIFO (tests of it skip or run at priority 0 if not)."""
    from blade_ros.rtsched import SchedulingError, realtime_priority

    try:
        with realtime_priority(1):
            return True
    except SchedulingError:
        return False

"""Fixtures of the ROS 2 tests: an isolated DDS domain per session, rclpy contexts, samples.

The domain id is derived from the pytest process id, so parallel test runs on one machine do
not see each other's topics; discovery stays on localhost.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# Set before rclpy is imported anywhere in this process (children inherit it).
os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
if sys.prefix not in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = sys.prefix + os.pathsep + os.environ["AMENT_PREFIX_PATH"]

try:
    import rclpy  # noqa: F401

    from msgs_schema.msg import SensorVoltages  # noqa: F401
except ImportError as exc:  # pragma: no cover - set-up problem, reported clearly
    _SETUP_ERROR: str | None = (
        f"the ROS 2 interfaces are not installed in {sys.prefix} ({exc}); "
        f"run tools/setup_ros.sh {sys.prefix} (./run test does this)"
    )
else:
    _SETUP_ERROR = None


@pytest.fixture(autouse=True)
def _ros_installed() -> None:
    """Fail (not skip) every ROS test when the interfaces are not built."""
    if _SETUP_ERROR is not None:
        pytest.fail(_SETUP_ERROR)


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """An initialised rclpy context, shut down after the test."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture
def blade_exe() -> Path:
    """The venv's `blade` command."""
    path = Path(sys.prefix) / "bin" / "blade"
    assert path.is_file(), f"{path} missing: pip install -e . into this venv"
    return path

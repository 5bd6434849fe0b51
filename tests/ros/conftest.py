"""Fixtures of the ROS 2 tests: an isolated DDS domain per session, rclpy contexts, samples.

The domain id is derived from the pytest process id, so parallel test runs on one machine do
not see each other's topics; discovery stays on localhost.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from ..rosenv import configure, require

# Before rclpy is imported anywhere in this process.
_SETUP_ERROR = configure(1)


@pytest.fixture(autouse=True)
def _ros_installed() -> None:
    require(_SETUP_ERROR)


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

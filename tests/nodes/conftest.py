"""Fixtures of the node tests: an isolated DDS domain and an rclpy context. The design files
the nodes load and the reference loop's plant (:func:`blade_loop.direct.run_direct`, which
the nodes must reproduce) are the shared fixtures of ``tests/conftest.py``
(``atr_design_file_*``, ``atr_plant``); the design files are cached by digest in pytest's
cache directory, so only the first session computes them.
"""

from __future__ import annotations

from typing import Any

import pytest

from ..rosenv import configure, require

# Before rclpy is imported. Domains 120..219: apart from tests/ros (1..100).
_SETUP_ERROR = configure(120)


@pytest.fixture(autouse=True)
def _ros_installed() -> None:
    require(_SETUP_ERROR)


@pytest.fixture
def context() -> Any:
    """An initialised rclpy Context of this process, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)

"""Fixtures of the node tests: an isolated DDS domain, the design the nodes load, and the
reference loop (:func:`blade_loop.direct.run_direct`) they must reproduce.

The design (13 modes, 1 kHz, zeta_s = 0, no delay: the paper's) takes ~15 s to compute; it is
cached by digest in pytest's cache directory, so only the first session pays for it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from ..rosenv import configure, require

# Before rclpy is imported. Domains 120..219: apart from tests/ros (1..100).
_SETUP_ERROR = configure(120)


@pytest.fixture(autouse=True)
def _ros_installed() -> None:
    require(_SETUP_ERROR)


@pytest.fixture(scope="session")
def design_cache(request: pytest.FixtureRequest,
                 tmp_path_factory: pytest.TempPathFactory) -> Path:
    cache = getattr(request.config, "cache", None)  # None with -p no:cacheprovider
    path = (Path(cache.mkdir("blade-designs")) if cache is not None
            else tmp_path_factory.mktemp("blade-designs"))
    os.environ["BLADE_DESIGN_CACHE"] = str(path)  # `blade loop` children find it too
    return path


@pytest.fixture(scope="session")
def design0(design_cache: Path) -> Path:
    """The default design (zeta_s = 0, d = 0) as a design file: 13 design modes, the blade's
    anti-aliasing filter, the controller model chosen automatically (every mode: the
    paper's 13-mode controller is unstable on the full plant at zeta_s = 0)."""
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    return design_for("atr", DesignParameters(), design_cache)


@pytest.fixture(scope="session")
def paper_design(design_cache: Path) -> Path:
    """The paper's design (its 13-mode controller, no sensor filter, zeta_s = 0, d = 0): exact
    for the reduced plant, unstable on the full one."""
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    return design_for("atr", DesignParameters.paper(), design_cache)


@pytest.fixture(scope="session")
def plant() -> Any:
    from blade_model.blade import load_blade
    from blade_model.plant import build_plant

    return build_plant(load_blade("atr"))


@pytest.fixture(scope="session")
def design0_loaded(design0: Path) -> Any:
    """The design file as run_direct takes it (it reads the same arrays as the nodes)."""
    from blade_model.designfile import load_design

    return load_design(design0)


@pytest.fixture(scope="session")
def design_d1(design_cache: Path) -> Path:
    """A delay-aware design (d = 1, zeta_s = 0.008) for realtime runs."""
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    return design_for("atr", DesignParameters(delay_steps=1, structural_damping=0.008),
                      design_cache)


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

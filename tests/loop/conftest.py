"""Fixtures of the loop-layer tests that need the ATR (until the shared session fixtures)."""

from __future__ import annotations

from typing import Any

import pytest


@pytest.fixture(scope="session")
def atr_plant() -> Any:
    from blade_model.blade import load_blade
    from blade_model.plant import build_plant

    return build_plant(load_blade("atr"))


@pytest.fixture(scope="session")
def atr_design_zs008(atr_plant: Any) -> Any:
    from blade_model.control import DesignParameters, design

    return design(atr_plant, DesignParameters(structural_damping=0.008))

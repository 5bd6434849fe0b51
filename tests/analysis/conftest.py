"""Fixtures of the analysis tests: the ATR plant and its ζs = 0.008 design, short loop runs."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: shared 2-core machines

import pytest

from blade_loop.direct import LoopResult, run_direct
from blade_model.blade import load_blade
from blade_model.control import Design, DesignParameters, design
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant, build_plant

#: The disturbance of the 60 s ATR runs: white w (0.01 N, N m per sample) on f2, f3, m1 of
#: every element, 10 V/s command noise, 1 mV sensor noise; keeps ua well inside ±1500 V.
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


@pytest.fixture(scope="session")
def atr_plant() -> Plant:
    return build_plant(load_blade("atr"))


@pytest.fixture(scope="session")
def atr_design(atr_plant: Plant) -> Design:
    return design(atr_plant, DesignParameters(structural_damping=0.008))


@pytest.fixture(scope="session")
def short_runs(atr_plant: Plant, atr_design: Design) -> tuple[LoopResult, LoopResult]:
    """3 s closed-loop and open-loop runs (direct calls, no ROS)."""
    closed = run_direct(atr_plant, atr_design, 3000, 3, noise=NOISE)
    opened = run_direct(atr_plant, atr_design, 3000, 4, open_loop=True, noise=NOISE)
    return closed, opened

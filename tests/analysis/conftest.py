"""Fixtures of the analysis tests: short loop runs of the ATR with its ζs = 0.008 design
(``atr_plant``, ``atr_design_zs008``: the shared fixtures of ``tests/conftest.py``)."""

from __future__ import annotations

import pytest

from blade_loop.direct import LoopResult, run_direct
from blade_model.control import Design
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant

#: The disturbance of the 60 s ATR runs: white w (0.01 N, N m per sample) on f2, f3, m1 of
#: every element, 10 V/s command noise, 1 mV sensor noise; keeps ua well inside ±1500 V.
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


@pytest.fixture(scope="session")
def short_runs(atr_plant: Plant, atr_design_zs008: Design) -> tuple[LoopResult, LoopResult]:
    """3 s closed-loop and open-loop runs (direct calls, no ROS)."""
    closed = run_direct(atr_plant, atr_design_zs008, 3000, 3, noise=NOISE)
    opened = run_direct(atr_plant, atr_design_zs008, 3000, 4, open_loop=True, noise=NOISE)
    return closed, opened

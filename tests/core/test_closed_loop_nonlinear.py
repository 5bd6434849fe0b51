"""The nonlinear plant behind `plant:=nonlinear`: same interface as the linear plant."""

from __future__ import annotations

import numpy as np

from blade_model.actuators import PATTERN
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.simplant import SimulatedLinearPlant, SimulatedNonlinearPlant

QUIET = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)


def test_nonlinear_plant_rests_at_the_steady_state_and_matches_a_slow_actuation(
        atr_plant: Plant) -> None:
    nl = SimulatedNonlinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0)
    lin = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0)
    w = np.zeros((12, 6))
    for _ in range(50):  # no input: the rotating blade stays at its steady state
        nl.advance(np.zeros(24), w)
    assert np.abs(nl.measure()).max() < 1e-9
    assert np.abs(nl.node_states()).max() < 1e-6
    # a slow twist ramp on station 3 (100 V/s for 0.2 s): quasi-static, so both plants agree
    rate = np.zeros(24)
    rate[8:12] = 100.0 * PATTERN[1]
    lin_us, nl_us = [], []
    for _ in range(200):
        nl.advance(rate, w)
        lin.advance(rate, w)
        nl_us.append(nl.measure())
        lin_us.append(lin.measure())
    a, b = np.array(nl_us), np.array(lin_us)
    np.testing.assert_allclose(nl.ua, lin.ua)
    assert np.sqrt(np.mean((a - b) ** 2)) < 0.05 * np.sqrt(np.mean(b**2))

"""The simulated plants (blade_model.simplant): the linear plant is the exact ZOH of the modal
model (plant:=reduced: the design model), its voltage clamp and slew limit; the nonlinear
plant behind plant:=nonlinear rests at the steady state and follows the linear one."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from blade_model.actuators import PATTERN
from blade_model.control import Design
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.simplant import SimulatedLinearPlant, SimulatedNonlinearPlant, simulated_plant

QUIET = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)


def test_plant_is_the_exact_zoh_of_the_modal_model(atr_plant: Plant) -> None:
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0)
    model = atr_plant.modal_model(None, structural_damping=0.008)
    ref = ss.cont2discrete((model.system.A, model.system.B, model.system.C, 0.0), 1e-3,
                           method="zoh")
    np.testing.assert_allclose(sim.Ad, ref[0], atol=1e-9)
    np.testing.assert_allclose(sim.Bd, ref[1], atol=1e-9 * np.abs(ref[1]).max())


def test_reduced_plant_is_the_design_model(atr_plant: Plant, atr_design_zs008: Design) -> None:
    """plant:=reduced keeps the design's 13 modes: its ZOH matrices are the design model's
    (control.design discretizes the same modal form independently), the full plant has all
    72; an unknown kind is refused by name."""
    des = atr_design_zs008
    red = simulated_plant("reduced", atr_plant, des.params, 0.008, QUIET, 0)
    full = simulated_plant("linear", atr_plant, des.params, 0.008, QUIET, 0)
    assert isinstance(red, SimulatedLinearPlant)
    assert isinstance(full, SimulatedLinearPlant)
    assert red.n_modal == 2 * des.params.modes
    assert full.n_modal == 2 * 72
    np.testing.assert_allclose(red.Ad, des.Ad, atol=1e-9)
    na = des.Bd.shape[1]  # the plant also has the disturbance inputs after u̇a
    np.testing.assert_allclose(red.Bd[:, :na], des.Bd, atol=1e-9 * np.abs(des.Bd).max())
    np.testing.assert_allclose(red.C, des.C, atol=1e-12 * np.abs(des.C).max())
    with pytest.raises(ValueError, match="plant kind 'modal'"):
        simulated_plant("modal", atr_plant, des.params, 0.008, QUIET, 0)


def test_voltage_clamp_is_exact_and_counted(atr_plant: Plant) -> None:
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.0, QUIET, seed=0)
    rate = np.full(24, 1e6)  # 1000 V per period
    sim.advance(rate, np.zeros((12, 6)))
    assert sim.clamp_count == 0
    np.testing.assert_allclose(sim.ua, 1000.0)
    applied = sim.advance(rate, np.zeros((12, 6)))
    np.testing.assert_allclose(sim.ua, 1500.0)
    np.testing.assert_allclose(applied, 5e5)
    assert sim.clamp_count == 24


def test_plant_slew_limit_applies_whatever_the_sender(atr_plant: Plant) -> None:
    """The amplifiers' slew limit at the plant (1e6 V/s, 1 ms periods): 0 -> +1500 V in one
    step becomes +1000 V; +1000 -> -1500 V becomes 0 V; each limited channel-step counted,
    before the voltage clamp (which then has nothing to do)."""
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.0, QUIET, seed=0)
    sim.rate_max = 1e6
    sim.advance(np.full(24, 1.5e6), np.zeros((12, 6)))  # asks for +1500 V in 1 ms
    np.testing.assert_allclose(sim.ua, 1000.0)
    assert sim.slew_count == 24
    applied = sim.advance(np.full(24, -2.5e6), np.zeros((12, 6)))  # asks for -1500 V
    np.testing.assert_allclose(applied, -1e6)
    np.testing.assert_allclose(sim.ua, 0.0, atol=1e-9)
    assert sim.slew_count == 48
    assert sim.clamp_count == 0
    sim.advance(np.full(24, 5e5), np.zeros((12, 6)))  # within the limit: untouched
    np.testing.assert_allclose(sim.ua, 500.0)
    assert sim.slew_count == 48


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

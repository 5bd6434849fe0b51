"""The ATR's actuators and sensors (blade_model.actuators, Eqs. 17-18): full voltage gives the
paper's maximum strains; the sensors' feed-through and their mechanical strain."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blade_model.actuators import PATTERN, STRAIN_ROWS, sensor_matrices
from blade_model.blade import load_blade
from blade_model.fe import discretize
from blade_model.plant import Plant


def test_max_voltage_gives_the_papers_max_strains(paper: dict[str, Any]) -> None:
    blade = load_blade("atr")
    lay = blade.actuators
    assert lay is not None
    am = lay.actuation_matrices(12)
    eps_max = paper["atr_configuration"]["max_actuation_strain"]
    expected = [eps_max[k] for k in ("gamma1_extension", "kappa1_torsion_1_per_m",
                                     "kappa2_flap_1_per_m", "kappa3_chord_1_per_m")]
    for k in range(4):  # each pattern at full voltage, station 3 (elements 4 and 5)
        ua = np.zeros(24)
        ua[8:12] = lay.max_voltage * PATTERN[k]
        strain = am[4] @ ua
        want = np.zeros(6)
        want[STRAIN_ROWS[k]] = expected[k]
        np.testing.assert_allclose(strain, want, atol=1e-15)
        np.testing.assert_allclose(am[5] @ ua, want, atol=1e-15)
        np.testing.assert_allclose(am[6] @ ua, 0.0)


def test_sensor_feedthrough_and_mechanical_strain(atr_plant: Plant) -> None:
    blade = atr_plant.blade
    assert blade.actuators is not None
    assert blade.sensors is not None
    sm, sa = atr_plant.linear.SM, atr_plant.linear.SA
    ua = np.zeros(24)
    ua[5] = blade.actuators.max_voltage  # station 2, upper-aft AFC alone at full voltage
    us = sa @ ua
    assert us[5] == pytest.approx(blade.sensors.gain / 4)
    assert np.abs(np.delete(us, 5)).max() < 1e-12
    # mechanical part: a uniform bending moment M2 reads kappa2 = M2/EI2 on every station
    disc = discretize(blade, 12, blade.actuators.actuation_matrices(12))
    xn = np.zeros((13, 12))
    xn[:, 4] = 2.0  # M2 = 2 N m (tip value prescribed by the state vector's absence)
    from blade_model.fe import unknowns_from_nodal

    x = unknowns_from_nodal(disc, xn)
    sm2, _ = sensor_matrices(disc, blade.actuators, blade.sensors)
    np.testing.assert_allclose(sm2, sm)
    kappa2 = (disc.flexibility[0] @ np.array([0, 0, 0, 0, 2.0, 0]))[4]
    last = slice(20, 24)  # station 6 touches the free tip (M2 = 0 there): skip it
    reading = (sm @ x)[:20]
    expected = blade.sensors.gain * kappa2 / blade.actuators.max_strain[2] / 4 * np.tile(
        PATTERN[2], 5)
    np.testing.assert_allclose(reading, expected, rtol=1e-6, atol=1e-9)
    assert np.abs((sm @ x)[last]).max() > 0

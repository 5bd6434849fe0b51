"""The actuated ATR plant (blade_model.plant): its configuration and steady state against the
paper (Section 3.1, Fig. 5; tables.json)."""

from __future__ import annotations

from typing import Any

import pytest

from blade_model.plant import Plant


def test_atr_configuration_and_steady_state(atr_plant: Plant, paper: dict[str, Any]) -> None:
    cfg = paper["atr_configuration"]
    blade = atr_plant.blade
    assert blade.span == cfg["radius_m"]
    assert blade.elements == cfg["elements"]
    assert blade.actuators is not None
    assert blade.actuators.n_actuators == cfg["afcs_total"]
    assert blade.actuators.max_voltage == cfg["max_voltage_V"]
    om = float(atr_plant.omega[2])
    assert om == cfg["nominal_rotor_speed_rad_s"]
    assert om**2 * blade.span / 9.80665 == pytest.approx(cfg["tip_centrifugal_load_g"], rel=2e-3)
    # Fig. 5: steady root tension about 3.5 kN at 72 rad/s
    assert atr_plant.steady.nodal[0, 0] == pytest.approx(3500.0, rel=0.05)
    # the rotating discretized model has positively damped poles (paper: min -2.37e-3)
    zmin = atr_plant.modes.damping_ratio.min()
    assert -1e-2 < zmin < -1e-4

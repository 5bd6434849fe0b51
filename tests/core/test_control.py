"""The ATR-equivalent blade, actuators/sensors, controllability and the LQR + Kalman design.

Reference numbers: the paper's Tables 3-4, Fig. 5 and Section 3.1 (tables.json), and
python-control's independent dlqr/dlqe for the Riccati solutions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_model.actuators import PATTERN, STRAIN_ROWS, sensor_matrices
from blade_model.blade import load_blade
from blade_model.control import (
    Design,
    DesignParameters,
    controllability,
    lqr_weights,
    spillover,
)
from blade_model.designfile import DesignFileError, load_design, save_design
from blade_model.fe import discretize
from blade_model.plant import Plant, build_plant
from blade_model.validation import table3, table4_paper


def test_table3_both_columns() -> None:
    rows = table3()
    zero = [r for r in rows if r.omega == 0.0]
    rot = [r for r in rows if r.omega == 72.0]
    assert len(zero) == len(rot) == 11
    for r in zero[:8]:  # the fitted column: first 8 within 3 %
        assert abs(r.diff_pct) < 3.0, r
    for r in rot[:6]:  # the independent check: first 6 within 5 %, paper's class order
        assert abs(r.diff_pct) < 5.0, r
        assert r.ours_class_at_index == r.paper_class
    assert [r.ours_class_at_index for r in rot[:6]] == ["bf1", "bc1", "bf2", "tors1", "bf3",
                                                        "bc2"]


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


def test_controllability_matches_fig8(atr_plant: Plant) -> None:
    blade = atr_plant.blade
    c72 = controllability(atr_plant, 13)
    assert c72.controllable.all()  # PBH: every kept mode is controllable
    bf1 = c72.classes.index("bf1")
    assert int(np.argmax(c72.per_station[bf1])) == 0  # confined to the root station
    measures = []
    for om in np.linspace(0.0, 72.0, 7):
        c = controllability(build_plant(blade, np.array([0.0, 0.0, om])), 6)
        measures.append(c.measure[c.classes.index("bf1")])
    assert np.all(np.diff(measures) < 0), measures  # falls with rotor speed


def test_closed_loop_damping_table4(atr_design_paper: Design) -> None:
    des = atr_design_paper
    paper = table4_paper()
    assert des.kept.classes[:7] == ("bf1", "bc1", "bf2", "tors1", "bf3", "bc2", "bf4")
    assert set(des.kept.classes) == set(paper)  # the same 13 modes as Table 4
    for cls, z in zip(des.kept.classes, des.closed_loop_damping, strict=True):
        if cls == "bf1":
            assert z >= paper["bf1"]
        else:
            assert z >= 0.04, (cls, z)
    # estimator stable
    assert np.all(des.estimator_poles.real < 0)


def test_spillover_on_the_full_plant(atr_design_paper: Design, atr_plant: Plant,
                                     paper: dict[str, Any]) -> None:
    s0 = spillover(atr_design_paper, atr_plant, 0.0)
    assert s0.n_states == (144 + 24) + (26 + 24)  # full plant + 13-mode estimator
    assert s0.worst_damping_ratio >= paper["table4_closed_loop_damping_ratio"][
        "worst_spillover_damping_ratio_72_mode_plant"]
    s8 = spillover(atr_design_paper, atr_plant, 0.008)
    assert s8.stable


def test_riccati_solutions_match_python_control(atr_design_paper: Design) -> None:
    des = atr_design_paper
    import control

    p = des.params
    qm, r = lqr_weights(des.q, p, des.n_x, 24)
    k_ref, _, _ = control.dlqr(des.Ad, des.Bd, qm, r)
    np.testing.assert_allclose(des.K, k_ref, rtol=1e-6, atol=1e-8 * np.abs(k_ref).max())
    l_pred, _, _ = control.dlqe(des.Ad, np.eye(des.n_x), des.C, des.Qn, des.Rn)
    np.testing.assert_allclose(des.Ad @ des.M, l_pred, rtol=1e-5,
                               atol=1e-8 * np.abs(l_pred).max())


def test_design_file_roundtrip(atr_design_paper: Design, atr_plant: Plant, tmp_path: Path) -> None:
    des = atr_design_paper
    path = save_design(des, atr_plant.blade, tmp_path / "atr.npz")
    loaded = load_design(path)
    assert loaded.digest == des.digest
    assert loaded.blade.digest() == atr_plant.blade.digest() == des.blade_digest
    assert loaded.params == des.params
    np.testing.assert_array_equal(loaded.K, des.K)
    np.testing.assert_array_equal(loaded.M, des.M)
    assert loaded.classes == des.kept.classes
    bad = tmp_path / "bad.npz"
    np.savez(bad, K=des.K)
    with pytest.raises(DesignFileError, match="'meta' missing"):
        load_design(bad)
    with pytest.raises(DesignFileError, match="no such design file"):
        load_design(tmp_path / "missing.npz")


def test_design_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        DesignParameters(rate_hz=-1).validate()
    with pytest.raises(ValueError, match="modal_weights"):
        DesignParameters(modes=3, modal_weights=(1.0, 2.0)).validate()

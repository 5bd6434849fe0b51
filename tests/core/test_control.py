"""Control design on the ATR (blade_model.control): controllability (Fig. 8), the LQR + Kalman
design and its closed-loop damping (Table 4), spillover on the full plant, the delay-aware
design, the parameters' validation.

Reference numbers: the paper's Table 4 and Fig. 8 (tables.json), and python-control's
independent dlqr/dlqe for the Riccati solutions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blade_model.control import (
    Design,
    DesignParameters,
    controllability,
    lqr_weights,
    spillover,
)
from blade_model.plant import Plant, build_plant
from blade_model.validation import table4_paper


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


def test_design_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        DesignParameters(rate_hz=-1).validate()
    with pytest.raises(ValueError, match="modal_weights"):
        DesignParameters(modes=3, modal_weights=(1.0, 2.0)).validate()


def test_delay_aware_design_keeps_damping(atr_plant: Plant,
                                          atr_design_d1_zs008: Design) -> None:
    d1 = atr_design_d1_zs008
    assert d1.K.shape == (24, d1.n_x + 24)
    others = np.delete(d1.closed_loop_damping, d1.kept.classes.index("bf1"))
    assert others.min() >= 0.04
    assert spillover(d1, atr_plant).stable

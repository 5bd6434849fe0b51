"""The steady state (blade_model.steady): geometrically exact large deflections of the
Table 1 cantilever (40 el.) against the elastica (Bisshopp & Drucker) and a full circle."""

from __future__ import annotations

import numpy as np
import pytest

from blade_model.blade import load_blade
from blade_model.fe import discretize
from blade_model.steady import Loads, solve_steady

EI, L = 2.0e4, 16.0


def test_tip_moment_rolls_into_a_full_circle() -> None:
    blade = load_blade("table1")
    ss = solve_steady(discretize(blade, 40), blade.motion,
                      Loads(tip_moment=np.array([0.0, 2 * np.pi * EI / L, 0.0])))
    line = ss.reference_line()
    assert np.linalg.norm(line.position[-1]) < 5e-3 * L  # tip back at the root
    total_rotation = float(np.sum(ss.elements.kappa[:, 1] * ss.disc.dl))
    assert total_rotation == pytest.approx(2 * np.pi, rel=5e-3)
    np.testing.assert_allclose(line.rotation[-1], np.eye(3), atol=1e-9)
    # midway the section has turned by π: the reference line is at its highest point, 2R up
    mid = line.position[20]
    assert mid[2] == pytest.approx(-L / np.pi, rel=5e-3) or mid[2] == pytest.approx(
        L / np.pi, rel=5e-3)


@pytest.mark.parametrize(("load", "w_over_l", "u_over_l"),
                         [(1.0, 0.30172, -0.05643), (2.0, 0.49346, -0.16064)])
def test_bisshopp_drucker_elastica(load: float, w_over_l: float, u_over_l: float) -> None:
    """Dead tip load P with PL²/EI = 1, 2 (Bisshopp & Drucker 1945)."""
    blade = load_blade("table1")
    p = load * EI / L**2
    ss = solve_steady(discretize(blade, 40), blade.motion,
                      Loads(tip_force=np.array([0.0, 0.0, p])))
    u_tip = ss.reference_line().displacement[-1] / L
    assert u_tip[2] == pytest.approx(w_over_l, rel=5e-3)
    assert u_tip[0] == pytest.approx(u_over_l, rel=5e-3)
    # the tip force stays vertical in the b frame: B-frame values rotate with the tip
    c_tip = ss.reference_line().rotation[-1]
    np.testing.assert_allclose(c_tip.T @ ss.tip[0:3], [0.0, 0.0, p], atol=1e-9 * p)


def test_continuation_reaches_a_very_large_deflection() -> None:
    """PL²/EI = 10: the direct Newton solve from the straight blade fails, load stepping
    succeeds; Bisshopp & Drucker: w/L = 0.81061, u/L = −0.55496."""
    blade = load_blade("table1")
    ss = solve_steady(discretize(blade, 40), blade.motion,
                      Loads(tip_force=np.array([0.0, 0.0, 10 * EI / L**2])))
    assert ss.continuation_steps > 1
    u_tip = ss.reference_line().displacement[-1] / L
    assert u_tip[2] == pytest.approx(0.81061, rel=5e-3)
    assert u_tip[0] == pytest.approx(-0.55496, rel=5e-3)

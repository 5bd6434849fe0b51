"""The linearization (blade_model.linear, Eq. 19): its static gain against the nonlinear
steady solution."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blade_model.linear import linearize
from blade_model.steady import Loads

from .blades import coupled_blade, steady


@pytest.mark.parametrize(("omega", "tip"), [(0.0, 0.0), (3.189, 0.0), (0.0, 150.0)])
def test_static_gain_matches_the_nonlinear_steady_response(omega: float, tip: float) -> None:
    """-J_X⁻¹ J_w δw equals a central difference of the nonlinear steady solution.

    With a dead tip load (tip = 150 N along b3, a large deflection) this also checks the
    chain-rule elimination of the load-dependent tip values.
    """
    blade = coupled_blade()
    base = Loads(tip_force=np.array([0.0, 0.0, tip]))
    ss = steady(blade, base, omega)
    lin = linearize(ss)
    n = ss.disc.n_elements
    w = np.zeros((n, 6))
    w[5] = [0.0, 0.5, 1.0, 0.2, -0.3, 0.1]
    eps = 1e-3
    plus = steady(blade, dataclasses.replace(base, w=eps * w), omega)
    minus = steady(blade, dataclasses.replace(base, w=-eps * w), omega)
    numeric = (plus.x - minus.x) / (2 * eps)
    linear = -np.linalg.solve(lin.JX.toarray(), lin.Jw.toarray() @ w.ravel())
    np.testing.assert_allclose(linear, numeric, rtol=1e-5, atol=1e-7 * np.abs(numeric).max())

"""Safety of the loop on the real plant (blade_model.sampled_loop): the sampled closed loop's
stability, the automatic controller model, the predicted RMS. The runtime stability
monitor is tested in test_feedback.py, the loop on the full plant against the open loop in
tests/loop/test_direct.py.

References from outside the code under test: the aliasing rule (a mode at f above the
Nyquist frequency appears at |f − k fs|), the separation principle (an estimator on an exact
model closes a loop whose poles are the regulator's and the estimator's), the covariance
recursion P_{k+1} = A P_k Aᵀ + Q summed by brute force.
"""

from __future__ import annotations

import numpy as np
import pytest

from blade_model.control import Design
from blade_model.discrete import zoh
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.sampled_loop import (
    UnstableLoopError,
    _weighted_sums,
    loop_system,
    plant_model,
    require_stable,
)

#: The sim loop's default noise (the plant node's parameter defaults).
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


def test_the_papers_controller_is_unstable_on_the_full_plant_at_zero_damping(
        atr_design_paper: Design, atr_plant: Plant) -> None:
    """bf9 (815 Hz) folds to |815.3 − 1000| Hz and grows; on the reduced plant the same
    controller is exact and stable."""
    st = atr_design_paper.stability["linear"]
    bf9 = float(atr_plant.modes.frequency_hz[atr_plant.modes.index_of("bf9")])
    assert not st.stable
    assert st.mode == "bf9"
    assert st.mode_frequency_hz == pytest.approx(bf9)
    assert st.frequency_hz == pytest.approx(1000.0 - bf9, abs=0.5)
    assert st.growth_rate == pytest.approx(np.log(st.spectral_radius) * 1000.0, rel=1e-9)
    assert 0.5 < st.growth_rate < 3.0  # 1/s
    assert atr_design_paper.stability["reduced"].stable
    with pytest.raises(UnstableLoopError, match=r"bf9, aliased from 815\.3 Hz.*Remedies"):
        require_stable(st)
    require_stable(st, allow_unstable=True)


def test_the_default_design_is_stable_on_every_plant(atr_design_default: Design,
                                                     atr_design_zs008: Design,
                                                     atr_plant: Plant) -> None:
    default = atr_design_default
    assert default.filter is not None  # the blade file's anti-aliasing filter
    assert default.controller_modes == len(atr_plant.modes)  # every mode: see the paper's
    assert "unstable on the full plant" in default.why
    assert default.stability["linear"].stable
    assert default.stability["reduced"].stable
    others = np.delete(default.closed_loop_damping, default.kept.classes.index("bf1"))
    assert np.all(np.abs(others / 0.05 - 1) < 2e-3)  # the design modes reach the target
    realistic = atr_design_zs008
    assert realistic.controller_modes == 13  # the paper's controller is stable there
    assert realistic.stability["linear"].stable


def test_separation_principle_on_the_exact_model(atr_design_default: Design,
                                                 atr_plant: Plant) -> None:
    """The full-order controller around the plant it models (every mode, the filter, ζs of
    the design): the loop's poles are eig(Ad − Bd K) ∪ eig((I − M C) Ad)."""
    default = atr_design_default
    pm = plant_model(atr_plant, "linear", 0.0, 13, default.filter)
    ap, _ = zoh(pm.A, pm.B[:, :24], 1e-3)
    np.testing.assert_allclose(ap, default.Ad, atol=1e-10)  # the same model
    loop = np.linalg.eigvals(loop_system(default, pm, 1e-3).A)
    n = default.n_x
    theory = np.concatenate([
        np.linalg.eigvals(default.Ad - default.Bd @ default.K),
        np.linalg.eigvals((np.eye(n) - default.M @ default.C) @ default.Ad)])
    d = np.abs(loop[:, None] - theory[None, :]).min(axis=1)
    assert d.max() < 1e-6


def test_weighted_sums_match_the_recursion() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    a *= 1.01 / np.abs(np.linalg.eigvals(a)).max()  # slightly unstable: no stationary value
    g = rng.normal(size=(6, 2))
    q = g @ g.T
    for n in (1, 2, 7, 50, 64):
        p = np.zeros((6, 6))
        acc = np.zeros((6, 6))
        for _ in range(n):
            acc += p
            p = a @ p @ a.T + q
        np.testing.assert_allclose(_weighted_sums(a, q, n), acc / n, rtol=1e-10, atol=1e-12)

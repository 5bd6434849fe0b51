"""Linearization (Eq. 19), eigen-analysis and the real modal form (Eq. 20)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla

from blade_model.blade import Blade, load_blade
from blade_model.fe import discretize
from blade_model.linear import linearize
from blade_model.modal import compute_modes, modal_reduction
from blade_model.steady import Loads, SteadyState, solve_steady


def _coupled_blade() -> Blade:
    """Table 1 blade with bending-extension and shear-torsion couplings and a mass offset."""
    blade = load_blade("table1")
    flex = blade.section.flexibility.copy()
    flex[0, 4] = flex[4, 0] = 0.3 * np.sqrt(flex[0, 0] * flex[4, 4])  # extension-flap
    flex[1, 3] = flex[3, 1] = 0.2 * np.sqrt(flex[1, 1] * flex[3, 3])  # shear-torsion
    sec = dataclasses.replace(blade.section, flexibility=flex,
                              mass_center_offset=np.array([0.0, 0.05, 0.0]),
                              inertia=np.diag([0.1, 1e-4, 3e-3]))  # I33 > μ ξ2²
    return dataclasses.replace(blade, section=sec)


@pytest.mark.parametrize("elements", [10, 40])
@pytest.mark.parametrize("coupled", [False, True])
def test_nonrotating_poles_on_the_imaginary_axis(elements: int, coupled: bool) -> None:
    """A conservative discretization, |ζ| < 1e-10 for every mode."""
    blade = _coupled_blade() if coupled else load_blade("table1")
    ss = solve_steady(discretize(blade, elements), blade.motion)
    modes = compute_modes(linearize(ss))
    assert len(modes) == 6 * elements  # 12 N states, all oscillatory
    assert np.abs(modes.damping_ratio).max() < 1e-10


def _steady(blade: Blade, loads: Loads | None = None, omega: float = 0.0) -> SteadyState:
    motion = blade.motion.replace(np.array([0.0, 0.0, omega]))
    return solve_steady(discretize(blade, 8), motion, loads)


@pytest.mark.parametrize(("omega", "tip"), [(0.0, 0.0), (3.189, 0.0), (0.0, 150.0)])
def test_static_gain_matches_the_nonlinear_steady_response(omega: float, tip: float) -> None:
    """-J_X⁻¹ J_w δw equals a central difference of the nonlinear steady solution.

    With a dead tip load (tip = 150 N along b3, a large deflection) this also checks the
    chain-rule elimination of the load-dependent tip values.
    """
    blade = _coupled_blade()
    base = Loads(tip_force=np.array([0.0, 0.0, tip]))
    ss = _steady(blade, base, omega)
    lin = linearize(ss)
    n = ss.disc.n_elements
    w = np.zeros((n, 6))
    w[5] = [0.0, 0.5, 1.0, 0.2, -0.3, 0.1]
    eps = 1e-3
    plus = _steady(blade, dataclasses.replace(base, w=eps * w), omega)
    minus = _steady(blade, dataclasses.replace(base, w=-eps * w), omega)
    numeric = (plus.x - minus.x) / (2 * eps)
    linear = -np.linalg.solve(lin.JX.toarray(), lin.Jw.toarray() @ w.ravel())
    np.testing.assert_allclose(linear, numeric, rtol=1e-5, atol=1e-7 * np.abs(numeric).max())


def test_real_modal_form_reproduces_the_full_model() -> None:
    blade = _coupled_blade()
    ss = _steady(blade, omega=3.189)
    lin = linearize(ss, SM=np.eye(12 * 8)[:5])
    modes = compute_modes(lin)
    full = modal_reduction(lin, modes, pole_correction=False)
    np.testing.assert_allclose(full.projector @ full.basis, np.eye(2 * len(modes)), atol=1e-8)
    # same eigenvalues as Eq. (19)'s X̂ block
    lam_full = np.sort_complex(sla.eigvals(lin.system_matrix()))
    lam_red = np.sort_complex(sla.eigvals(full.system.A[: 2 * len(modes), : 2 * len(modes)]))
    np.testing.assert_allclose(lam_red, lam_full, rtol=1e-7)
    # same input-output behaviour: transfer function at a test frequency
    ssf = lin.state_space()
    s = 1j * 7.0
    g_full = ssf.C @ np.linalg.solve(s * np.eye(ssf.n_states) - ssf.A, ssf.B)
    sysr = full.system
    g_red = sysr.C @ np.linalg.solve(s * np.eye(sysr.n_states) - sysr.A, sysr.B)
    np.testing.assert_allclose(g_red, g_full, rtol=1e-6, atol=1e-8 * np.abs(g_full).max())


def test_pole_correction_truncation_and_structural_damping() -> None:
    blade = load_blade("table1")
    ss = _steady(blade, omega=3.189)
    modes = compute_modes(linearize(ss))
    kept = modes.subset(slice(0, 5))
    model = modal_reduction(linearize(ss), kept, structural_damping=0.008)
    lam = np.sort_complex(sla.eigvals(model.system.A))
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    np.testing.assert_allclose(np.abs(lam), np.sort(kept.frequency_rad_s), rtol=1e-12)
    np.testing.assert_allclose(-lam.real / np.abs(lam), 0.008, rtol=1e-9)
    assert model.n_modes == 5
    assert model.system.A.shape == (10, 10)


def test_mode_classes_of_table1_blade() -> None:
    blade = load_blade("table1")
    modes = compute_modes(linearize(_steady(blade)), 6)
    assert modes.classes[:6] == ("bf1", "bf2", "tors1", "bc1", "bf3", "tors2")
    assert np.all(modes.strain_energy.max(axis=1) > 0.99)


def test_sparse_and_dense_eigen_solvers_agree() -> None:
    blade = load_blade("table1")
    ss = solve_steady(discretize(blade, 30), blade.motion.replace(np.array([0.0, 0.0, 3.189])))
    lin = linearize(ss)
    dense = compute_modes(lin, 10, sparse=False)
    sparse = compute_modes(lin, 10, sparse=True)
    np.testing.assert_allclose(sparse.frequency_rad_s, dense.frequency_rad_s, rtol=1e-10)
    assert sparse.classes == dense.classes

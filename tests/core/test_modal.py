"""Modes and the real modal form (blade_model.modal, Eq. 20): poles of a conservative
discretization, the modal form against the full model, truncation, pole correction and
structural damping, mode classes, the eigen solvers, mode-shape lines."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from blade_model.blade import load_blade
from blade_model.fe import discretize
from blade_model.linear import linearize
from blade_model.modal import compute_modes, modal_reduction
from blade_model.steady import solve_steady

from .blades import coupled_blade, steady

L = 16.0  # the Table 1 blade's span (m)


@pytest.mark.parametrize("elements", [10, 40])
@pytest.mark.parametrize("coupled", [False, True])
def test_nonrotating_poles_on_the_imaginary_axis(elements: int, coupled: bool) -> None:
    """A conservative discretization, |ζ| < 1e-10 for every mode."""
    blade = coupled_blade() if coupled else load_blade("table1")
    ss = solve_steady(discretize(blade, elements), blade.motion)
    modes = compute_modes(linearize(ss))
    assert len(modes) == 6 * elements  # 12 N states, all oscillatory
    assert np.abs(modes.damping_ratio).max() < 1e-10


def test_real_modal_form_reproduces_the_full_model() -> None:
    blade = coupled_blade()
    ss = steady(blade, omega=3.189)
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
    ss = steady(blade, omega=3.189)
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
    modes = compute_modes(linearize(steady(blade)), 6)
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


def test_mode_shape_line_of_the_first_flap_mode() -> None:
    """A small bf1 amplitude bends the blade in b3 with the cantilever's first-mode shape."""
    from blade_model.linear import linearize
    from blade_model.modal import compute_modes, mode_reference_line

    blade = load_blade("table1")
    ss = solve_steady(discretize(blade, 40), blade.motion)
    modes = compute_modes(linearize(ss), 3)
    line = mode_reference_line(ss, modes.vectors[:, modes.index_of("bf1")], 1e-3)
    w = line.displacement[:, 2]
    x = ss.disc.s / L
    beta = 1.8751040687
    sigma = (np.cosh(beta) + np.cos(beta)) / (np.sinh(beta) + np.sin(beta))
    shape = (np.cosh(beta * x) - np.cos(beta * x) - sigma * (np.sinh(beta * x) - np.sin(beta * x)))
    shape = shape / shape[-1] * w[-1]
    np.testing.assert_allclose(w, shape, atol=5e-3 * abs(w[-1]))
    assert abs(w[-1]) > 10 * np.abs(line.displacement[:, 1]).max()

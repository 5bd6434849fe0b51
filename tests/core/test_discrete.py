"""The exact ZOH linear plants (blade_model.discrete): Eq. (19) and the modal form Eq. (20).

Reference numbers come from exact matrix exponentials (eigen-decomposition, a damped
rotation) and from the sim loop's linear plant.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from blade_model.blade import Blade, load_blade
from blade_model.discrete import DiscreteStateSpace, LinearStepper, linear_stepper
from blade_model.fe import Discretization, discretize
from blade_model.linear import linearize
from blade_model.nonlinear import LinearCorrection
from blade_model.plant import Plant
from blade_model.steady import SteadyState, solve_steady


def _table1(n: int, omega: float) -> tuple[Blade, Discretization, SteadyState]:
    blade = load_blade("table1")
    disc = discretize(blade, n)
    ss = solve_steady(disc, blade.motion.replace(np.array([0.0, 0.0, omega])))
    return blade, disc, ss


def test_zoh_of_the_full_model_matches_the_eigendecomposition() -> None:
    _, _, ss = _table1(6, 3.189)
    system = linearize(ss).state_space()
    d = DiscreteStateSpace.of(system, 1e-3)
    lam, vec = sla.eig(system.A)
    phi = (vec @ np.diag(np.exp(lam * 1e-3)) @ np.linalg.inv(vec)).real
    # Bd = ∫₀^Δt e^{Aτ} dτ B (eigen form, λ ≠ 0 here)
    g = vec @ np.diag((np.exp(lam * 1e-3) - 1) / lam) @ np.linalg.inv(vec) @ system.B
    # (the eigenvector basis is ill-conditioned: its round-off is ~1e-7 of the entries)
    np.testing.assert_allclose(d.Ad, phi, atol=1e-6 * np.abs(phi).max())
    np.testing.assert_allclose(d.Bd, g.real, atol=1e-6 * np.abs(g).max())
    # semigroup: two steps of Δt are one of 2Δt (to round-off)
    d2 = DiscreteStateSpace.of(system, 2e-3)
    np.testing.assert_allclose(d2.Ad, d.Ad @ d.Ad, atol=1e-10 * np.abs(d2.Ad).max())
    np.testing.assert_allclose(d2.Bd, d.Ad @ d.Bd + d.Bd, atol=1e-10 * np.abs(d2.Bd).max())


def test_zoh_of_a_modal_block_is_a_damped_rotation() -> None:
    from blade_model.linear import StateSpace

    sig, om, h = -0.3, 5.0, 0.01
    a = np.array([[sig, om], [-om, sig]])
    d = DiscreteStateSpace.of(StateSpace(a, np.array([[0.0], [1.0]]), np.eye(2)), h)
    rot = np.exp(sig * h) * np.array([[np.cos(om * h), np.sin(om * h)],
                                      [-np.sin(om * h), np.cos(om * h)]])
    np.testing.assert_allclose(d.Ad, rot, atol=1e-14)
    np.testing.assert_allclose(d.Bd, np.linalg.solve(a, (rot - np.eye(2)) @ [[0.0], [1.0]]),
                               atol=1e-14)


def test_modal_form_zoh_plant_reproduces_the_full_zoh_plant() -> None:
    """The sim node's linear plant: ZOH of the real modal form (Eq. 20, all modes, no pole
    correction) stepped with the same inputs gives the full Eq. (19) ZOH state via Θ_R z."""
    from blade_model.modal import compute_modes, modal_reduction

    _, _, ss = _table1(4, 3.189)
    lin = linearize(ss)
    full, _ = linear_stepper(lin, 1e-3)
    modal = modal_reduction(lin, compute_modes(lin), pole_correction=False)
    red = LinearStepper(DiscreteStateSpace.of(modal.system, 1e-3))
    w = np.zeros((4, 6))
    w[:, 2] = 0.3
    w[1, 4] = -0.1
    for _ in range(200):
        full.step(w.ravel())
        red.step(w.ravel())
    x_full = full.s[: lin.n_x]
    np.testing.assert_allclose(modal.basis @ red.s[: modal.basis.shape[1]], x_full,
                               atol=1e-6 * np.abs(x_full).max())


def test_corrected_linear_plant_is_the_sim_loops_full_order_plant(atr_plant: Plant) -> None:
    """How the plants' damping relate: Eq. (19) with the pole correction at ζs (FE states,
    ``linear_stepper(correction=...)``) and the sim loop's linear plant (all modes in real
    modal form, pole-corrected, ζs) give the same sensor voltages for the same inputs."""
    from blade_model.actuators import PATTERN
    from blade_model.noise import NoiseSpec
    from blade_model.simplant import SimulatedLinearPlant

    lin = atr_plant.linear
    quiet = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)
    loop_plant = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, quiet, seed=0)
    fe_plant, _ = linear_stepper(lin, 1e-3, correction=LinearCorrection.pole_correction(
        lin, 0.008))
    rate = np.zeros(24)
    rate[8:12] = 200.0 * PATTERN[1]
    w = np.zeros((12, 6))
    w[:, 2] = 0.5
    a, b = [], []
    for k in range(300):
        r = rate if k < 50 else np.zeros(24)
        loop_plant.advance(r, w)
        fe_plant.step(np.concatenate([r, w.ravel()]))
        a.append(loop_plant.measure())
        b.append(lin.SM @ fe_plant.s[: lin.n_x] + lin.SA @ fe_plant.s[lin.n_x:])
    ya, yb = np.asarray(a), np.asarray(b)
    assert np.abs(yb).max() > 1e-3
    np.testing.assert_allclose(ya, yb, atol=1e-7 * np.abs(yb).max())

"""The nonlinear blade (blade_model.nonlinear) and structural damping (blade_model.damping).

Reference numbers come from outside the integrator: the core residual and its finite
differences, the steady-state solver, the eigenvalues of the linearization and the exact ZOH
plant of Eq. (19). The long runs are in test_nonlinear_acceptance.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blade_model.blade import Blade, load_blade
from blade_model.damping import StructuralDamping, damped_linear_model, damping_ratios, tune
from blade_model.energy import deformed_line, energy
from blade_model.fe import Discretization, discretize, element_residual
from blade_model.genalpha import GeneralizedAlpha
from blade_model.linear import linearize
from blade_model.nonlinear import BladeProblem, Excitation, LinearCorrection, NonlinearStepper
from blade_model.simulation import simulate
from blade_model.steady import Loads, SteadyState, root_values, solve_steady
from tests.core.steppers import twin_steppers


def _table1(n: int, omega: float) -> tuple[Blade, Discretization, SteadyState]:
    blade = load_blade("table1")
    disc = discretize(blade, n)
    ss = solve_steady(disc, blade.motion.replace(np.array([0.0, 0.0, omega])))
    return blade, disc, ss


def test_fast_residual_equals_core_residual() -> None:
    rng = np.random.default_rng(3)
    blade = load_blade("table1")
    disc = discretize(blade, 5, actuation=1e-3 * rng.normal(size=(5, 6, 2)))
    exc = Excitation(rng.normal(size=(5, 6)), rng.normal(size=2), rng.normal(size=2),
                     rng.normal(size=6), rng.normal(size=6))
    prob = BladeProblem(disc, lambda _t: exc)
    z, zd = rng.normal(size=prob.size), rng.normal(size=prob.size)
    xn = prob.nodal(z, exc.root)
    xd = prob.nodal(zd, exc.root_dot, np.zeros(6))
    ref = element_residual(disc, xn, xd, exc.w, exc.ua, exc.ua_dot).reshape(-1)
    np.testing.assert_allclose(prob.residual(z, zd, 0.0), ref, rtol=0, atol=1e-13)


@pytest.mark.parametrize("dead", [False, True])
@pytest.mark.parametrize("damped", [False, True])
def test_newton_matrix_is_the_derivative_of_the_residual(dead: bool, damped: bool) -> None:
    rng = np.random.default_rng(4)
    blade = load_blade("table1")
    disc = discretize(blade, 4, actuation=1e-3 * rng.normal(size=(4, 6, 1)))
    exc = Excitation(rng.normal(size=(4, 6)), rng.normal(size=1), rng.normal(size=1),
                     rng.normal(size=6), rng.normal(size=6))
    damping = StructuralDamping(0.01, 0.3, rng.normal(size=(5, 12))) if damped \
        else StructuralDamping()
    prob = BladeProblem(disc, lambda _t: exc, tip_force=np.array([0.0, 3.0, 40.0]) if dead
                        else None, damping=damping)
    z, zd = rng.normal(size=prob.size), rng.normal(size=prob.size)
    jz, jzd = prob.state_matrix(z, zd, 0.0), prob._dense_jacobian(z, zd, 0.0, 0.0, 1.0)
    eps = 1e-6
    for i in range(prob.size):
        e = np.zeros(prob.size)
        e[i] = eps
        col = (prob.residual(z + e, zd, 0.0) - prob.residual(z - e, zd, 0.0)) / (2 * eps)
        np.testing.assert_allclose(jz[:, i], col, rtol=1e-6, atol=1e-6 * np.abs(jz).max())
        col = (prob.residual(z, zd + e, 0.0) - prob.residual(z, zd - e, 0.0)) / (2 * eps)
        np.testing.assert_allclose(jzd[:, i], col, rtol=1e-6, atol=1e-6 * np.abs(jzd).max())


@pytest.mark.parametrize("solver", ["dense", "banded", "sparse"])
def test_linear_solvers_agree(solver: str) -> None:
    _, disc, ss = _table1(8, 3.189)
    w = np.zeros((8, 6))
    w[:, 2] = 0.5
    plant = NonlinearStepper(disc, ss.motion, 2e-3, initial=ss, solver=solver)
    ref = NonlinearStepper(disc, ss.motion, 2e-3, initial=ss, solver="dense")
    for _ in range(50):
        plant.step(w=w)
        ref.step(w=w)
    np.testing.assert_allclose(plant.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())


@pytest.mark.parametrize("omega", [3.189, 72.0])
def test_steady_state_does_not_drift(omega: float) -> None:
    """The Table 1 blade stays at its steady state: < 1e-9 relative drift over 1 s at
    Δt = 1 ms."""
    _, disc, ss = _table1(12, omega)
    plant = NonlinearStepper(disc, ss.motion, 1e-3, initial=ss)
    tr = simulate(plant, 1000)
    drift = np.abs(tr.x - ss.x).max() / np.abs(ss.x).max()
    assert drift < 1e-9


def test_atr_steady_state_does_not_drift() -> None:
    """The ATR stays at its steady state too (72 rad/s, actuators at rest, with the default
    damping)."""
    from blade_model.blade import packaged_blades

    if "atr" not in packaged_blades():
        pytest.skip("no packaged ATR blade")
    blade = load_blade("atr")
    assert blade.actuators is not None
    disc = discretize(blade, 12, actuation=blade.actuators.actuation_matrices(12))
    ss = solve_steady(disc, blade.motion)
    damping = tune(linearize(ss), 0.008, (0, 3))
    plant = NonlinearStepper(disc, ss.motion, 1e-3, initial=ss, damping=damping)
    tr = simulate(plant, 1000)
    assert np.abs(tr.x - ss.x).max() / np.abs(ss.x).max() < 1e-9


@pytest.mark.parametrize("model", ["kelvin-voigt", "modal"])
def test_small_amplitude_response_matches_the_linear_zoh_plant(model: str) -> None:
    """Small amplitudes follow the linear model (fast version: Table 1 blade, 6 elements,
    3.189 rad/s, damped by the Kelvin-Voigt model or modally through the pole correction).

    A step of a distributed flap load (1e-3 of the blade weight) from t = 0: both plants
    hold it as a ZOH input; the nonlinear response minus the steady state matches the exact
    ZOH response of Eq. (19) within 1 % RMS (energy norm) over 1 s.
    """
    _, disc, ss = _table1(6, 3.189)
    lin = linearize(ss)
    dt = 1e-3
    lp, plant = twin_steppers(disc, ss, lin, model, dt)
    w = np.zeros((6, 6))
    w[:, 2] = 1e-3 * 0.75 * 9.81 * disc.dl
    err, ref = 0.0, 0.0
    zero = np.zeros(6)
    for _ in range(1000):
        lp.step(w.ravel())
        plant.step(w=w)
        dx_lin = lp.s[: lin.n_x]
        dx_nl = plant.x - ss.x
        err += sum(energy(disc, plant.problem.nodal(dx_nl - dx_lin, zero)))
        ref += sum(energy(disc, plant.problem.nodal(dx_lin, zero)))
    assert np.sqrt(err / ref) < 0.01


def test_damping_tuning_puts_zeta_on_the_anchors() -> None:
    _, _, ss = _table1(8, 3.189)
    lin = linearize(ss)
    d = tune(lin, 0.008, (0, 3))
    modes = damping_ratios(lin, d, 6)
    base = linearize(ss)
    undamped = damping_ratios(base, StructuralDamping(), 6)
    np.testing.assert_allclose(modes.damping_ratio[[0, 3]], 0.008, rtol=1e-5)
    # damping changes frequencies only to second order in ζ
    np.testing.assert_allclose(modes.frequency_rad_s, undamped.frequency_rad_s, rtol=1e-3)
    assert d.anchors == ("bf1", "bc1")
    kv = tune(lin, 0.01)  # one anchor: Kelvin–Voigt only
    assert kv.mass_coefficient == 0.0
    assert damping_ratios(lin, kv, 1).damping_ratio[0] == pytest.approx(0.01, rel=1e-5)


def test_nonlinear_free_decay_has_the_linear_damping_ratio() -> None:
    """The nonlinear plant's damping is the damped linearization's: the bf1 free decay of
    the non-rotating Table 1 cantilever decays like exp(−ζωt) with ζ from the eigenvalues."""
    _, disc, ss = _table1(6, 0.0)
    lin = linearize(ss)
    d = tune(lin, 0.02)
    modes = damping_ratios(lin, d, 1)
    lam = modes.eigenvalues[0]
    theta = modes.vectors[:, 0].real
    x0 = ss.x + 1e-3 * theta / np.abs(theta).max()
    start = dataclasses.replace(ss, x=x0, nodal=ss.nodal)
    plant = NonlinearStepper(disc, ss.motion, 1e-2, initial=start, damping=d)
    tr = simulate(plant, 600)
    # kinetic + strain energy of a single damped mode: E ∝ exp(2σt) (T ↔ U exchange aside)
    slope = np.polyfit(tr.t, np.log(tr.energy), 1)[0]
    assert slope / 2 == pytest.approx(lam.real, rel=0.03)


def test_singular_mass_matrix_rigid_extension_and_shear() -> None:
    """Rigid extension and shear (R = 0): J_Ẋ is singular (18 zero rows for 6 elements);
    the damped cantilever under a suddenly applied tip load settles on the steady solution
    of the same discretization."""
    blade = load_blade("table1")
    disc = discretize(blade, 6)
    flex = disc.flexibility.copy()
    flex[:, 0:3, 0:3] = 0.0
    disc = dataclasses.replace(disc, flexibility=flex)
    ss = solve_steady(disc, blade.motion)
    tip = np.array([0.0, 0.0, 50.0])
    lin = linearize(ss)
    assert np.linalg.matrix_rank(lin.JXdot.toarray()) == 72 - 18
    # Kelvin–Voigt, ζ ≈ βω/2 = 0.3 on bf1 (2.25 rad/s)
    d = StructuralDamping(2 * 0.3 / 2.25)
    plant = NonlinearStepper(disc, blade.motion, 0.02, initial=ss, tip_force=tip, damping=d)
    simulate(plant, 1000)
    target = solve_steady(disc, blade.motion, Loads(tip_force=tip))
    u_dyn = deformed_line(disc, plant.nodal).displacement[-1]
    u_st = target.reference_line().displacement[-1]
    np.testing.assert_allclose(u_dyn, u_st, atol=1e-4 * np.abs(u_st).max())


def test_damped_linear_model_changes_only_the_expected_jacobians() -> None:
    _, _, ss = _table1(4, 3.189)
    lin = linearize(ss)
    kv = damped_linear_model(lin, StructuralDamping(0.01))
    assert (kv.JX != lin.JX).nnz == 0
    assert (kv.JXdot != lin.JXdot).nnz > 0
    ms = damped_linear_model(lin, StructuralDamping(0.0, 0.5, ss.nodal))
    assert (ms.JXdot != lin.JXdot).nnz == 0
    assert (ms.JX != lin.JX).nnz > 0


def test_accelerating_root_loads_the_blade_like_its_weight() -> None:
    """Rigid-body root motion: a root accelerating at a along b3 (V̂⁰ = a t e3, rate a e3) is,
    once the vibration has died out, the static blade under the inertial load −μ a per unit
    length (the steady solver with w = −μ a Δl e3 per element)."""
    blade = load_blade("table1")
    disc = discretize(blade, 6)
    rest = solve_steady(disc, blade.motion)
    acc = 0.5

    def root_motion(t: float) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([0.0, 0.0, acc * t, 0.0, 0.0, 0.0]),
                np.array([0.0, 0.0, acc, 0.0, 0.0, 0.0]))

    plant = NonlinearStepper(disc, blade.motion, 0.02, initial=rest, root_motion=root_motion,
                             damping=StructuralDamping(2 * 0.3 / 2.25))
    simulate(plant, 1000)
    w = np.zeros((6, 6))
    w[:, 2] = -0.75 * acc * disc.dl
    static = solve_steady(disc, blade.motion, Loads(w=w))
    # flap shear F3 and bending moment M2 (the steady solver's w is a follower load, the
    # inertial load a dead one: they differ at O(slope) ~ 1e-2 in the small F1)
    got, want = plant.nodal[:, [2, 4]], static.nodal[:, [2, 4]]
    np.testing.assert_allclose(got, want, atol=1e-3 * np.abs(want).max())
    assert np.abs(plant.nodal[:, 0]).max() < 2e-3 * np.abs(want).max()


@pytest.mark.parametrize("rho", [0.5, 1.0])
def test_nonlinear_beam_second_order(rho: float) -> None:
    """Second order on the nonlinear equations: the rotating beam under a smooth load pulse
    (sin², 0.1 s, large enough to bend the tip by ~2 % of the span), error of the state at
    t = 0.2 s against Δt/16 drops ~4× per halving of Δt (energy norm of the deviation from
    the steady state)."""
    from blade_model.steady import root_values

    _, disc, ss = _table1(6, 3.189)
    w0 = np.zeros((6, 6))
    w0[:, 2] = 2.0 * disc.dl
    root = root_values(ss.motion)

    def exc(t: float) -> Excitation:
        s = np.sin(np.pi * t / 0.1) ** 2 if t < 0.1 else 0.0
        return Excitation(s * w0, np.zeros(0), np.zeros(0), root, np.zeros(6))

    prob = BladeProblem(disc, exc)

    def run(h: float) -> np.ndarray:
        integ = GeneralizedAlpha(prob, h, ss.x, rho_inf=rho, tol=1e-12)
        for _ in range(round(0.2 / h)):
            integ.step()
        return integ.z

    def norm(dx: np.ndarray) -> float:
        return float(np.sqrt(sum(energy(disc, prob.nodal(dx, np.zeros(6))))))

    hs = (4e-3, 2e-3, 1e-3)
    ref = run(hs[-1] / 16)
    errs = np.array([norm(run(h) - ref) for h in hs])
    assert norm(ref - ss.x) > 30 * errs[0]  # a real response, resolved
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all((orders > 1.8) & (orders < 2.3)), orders


@pytest.mark.parametrize("zeta", [0.0, 0.008])
def test_pole_correction_puts_every_pole_on_the_axis_then_at_zeta(zeta: float) -> None:
    """The corrected residual's Jacobians at the steady state (ATR, 12 elements, 72 rad/s,
    ζ of Eq. 19 from −1.4e-3 to +1.5e-3) have the uncorrected poles' |λ| and ζ = ζs exactly
    (eigenvalues of −(∂R/∂ż)⁻¹ ∂R/∂z by numpy, independent of the modal code)."""
    blade = load_blade("atr")
    assert blade.actuators is not None
    disc = discretize(blade, 12, actuation=blade.actuators.actuation_matrices(12))
    ss = solve_steady(disc, blade.motion)
    lin = linearize(ss)
    root = root_values(blade.motion)
    exc = Excitation(None, np.zeros(24), np.zeros(24), root, np.zeros(6))
    lam = {}
    for label, corr in (("raw", None), ("corrected",
                                         LinearCorrection.pole_correction(lin, zeta))):
        prob = BladeProblem(disc, lambda _t: exc, correction=corr)
        np.testing.assert_allclose(prob.residual(ss.x, np.zeros(prob.size), 0.0), 0.0,
                                   atol=1e-8)
        a = -np.linalg.solve(prob.rate_matrix(ss.x, 0.0),
                             prob.state_matrix(ss.x, np.zeros(prob.size), 0.0))
        ev = np.linalg.eigvals(a)
        lam[label] = ev[np.argsort(np.abs(ev))]
    raw_zeta = -lam["raw"].real / np.abs(lam["raw"])
    assert raw_zeta.min() < -1e-3
    assert raw_zeta.max() > 1e-3
    np.testing.assert_allclose(np.abs(lam["corrected"]), np.abs(lam["raw"]), rtol=1e-9)
    corrected_zeta = -lam["corrected"].real / np.abs(lam["corrected"])
    np.testing.assert_allclose(corrected_zeta, zeta, atol=1e-9)

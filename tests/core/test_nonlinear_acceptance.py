"""Long runs of the nonlinear blade (blade_model.nonlinear): large deflection, energy, the ATR.

The fast ones run by default; the long ones (ATR over 1 s at Δt = 50 µs, 10 s free
vibrations) are marked slow (``pytest -m slow``).
"""

from __future__ import annotations

import numpy as np
import pytest

from blade_model.blade import Blade, load_blade, packaged_blades
from blade_model.damping import StructuralDamping, tune
from blade_model.energy import deformed_line, jacobi_integral
from blade_model.fe import Discretization, discretize
from blade_model.linear import linearize
from blade_model.nonlinear import LinearCorrection, NonlinearStepper
from blade_model.steady import Loads, SteadyState, solve_steady
from tests.core.steppers import twin_steppers

EI, L = 2.0e4, 16.0


def _atr() -> tuple[Blade, Discretization, SteadyState]:
    if "atr" not in packaged_blades():
        pytest.skip("no packaged ATR blade")
    blade = load_blade("atr")
    assert blade.actuators is not None
    disc = discretize(blade, 12, actuation=blade.actuators.actuation_matrices(12))
    return blade, disc, solve_steady(disc, blade.motion)


def test_sudden_dead_tip_load_settles_on_the_elastica() -> None:
    """Large deflection: the Table 1 cantilever (40 elements, non-rotating, damped), dead tip load
    with PL²/EI = 2 applied at t = 0 from rest: after 8 s the tip is within 0.5 % of the
    steady-state solver's elastica (and of Bisshopp & Drucker's w/L = 0.49346,
    u/L = −0.16064)."""
    blade = load_blade("table1")
    disc = discretize(blade, 40)
    rest = solve_steady(disc, blade.motion)
    tip = np.array([0.0, 0.0, 2.0 * EI / L**2])
    # Rayleigh-like: ζ ≈ 0.7 on bf1 (α = 2ζω₁, ω₁ = 2.25 rad/s), ζ ≈ 0.05 on bf2 (β)
    damping = StructuralDamping(2 * 0.05 / 14.06, 2 * 0.7 * 2.25, rest.nodal)
    plant = NonlinearStepper(disc, blade.motion, 0.01, initial=rest, tip_force=tip,
                             damping=damping)
    for _ in range(800):
        plant.step()
    u_dyn = deformed_line(disc, plant.nodal).displacement[-1]
    elastica = solve_steady(disc, blade.motion, Loads(tip_force=tip))
    u_st = elastica.reference_line().displacement[-1]
    assert np.linalg.norm(u_dyn - u_st) < 5e-3 * np.linalg.norm(u_st)
    assert u_dyn[2] / L == pytest.approx(0.49346, rel=5e-3)
    assert u_dyn[0] / L == pytest.approx(-0.16064, rel=5e-3)


def _free_vibration_jacobi(disc: Discretization, ss: SteadyState, tip: float, rho: float,
                           duration: float, dt: float = 1e-3,
                           correction: LinearCorrection | None = None) -> np.ndarray:
    """J − J_ss sampled every 10 steps after releasing a flap tip load at t = 0."""
    loaded = solve_steady(disc, ss.motion, Loads(tip_force=np.array([0.0, 0.0, tip])))
    plant = NonlinearStepper(disc, ss.motion, dt, initial=loaded, rho_inf=rho,
                             correction=correction)
    j_ss = jacobi_integral(disc, ss.nodal, ss.motion)
    out = []
    for k in range(round(duration / dt)):
        plant.step()
        if k % 10 == 0:
            out.append(jacobi_integral(disc, plant.nodal, ss.motion, plant.ua) - j_ss)
    return np.asarray(out)


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_free_vibration_energy_does_not_grow_table1(rho: float) -> None:
    """An undamped blade does not gain energy (fast version: Table 1 blade at 3.189 rad/s,
    12 elements, 2 s, no structural damping): the conserved energy of the driven blade,
    T + U − ω·h, does not grow with ρ∞ < 1 (mean over the last 0.2 s ≤ mean over the first
    0.2 s)."""
    blade = load_blade("table1")
    disc = discretize(blade, 12)
    ss = solve_steady(disc, blade.motion.replace(np.array([0.0, 0.0, 3.189])))
    j = _free_vibration_jacobi(disc, ss, 0.02 * EI / L**2, rho, 2.0)
    m = len(j) // 10
    assert j[-m:].mean() <= j[:m].mean()
    assert j[-m:].mean() > 0.9 * j[:m].mean()  # and it is not wiped out either


def _grows(j: np.ndarray) -> bool:
    m = len(j) // 10
    return bool(j[-m:].mean() > j[:m].mean())


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_free_vibration_energy_does_not_grow_atr_corrected(rho: float) -> None:
    """An undamped blade does not gain energy (fast version, 2 s): the ATR at 72 rad/s with the
    pole correction and no structural damping, Δt = 1 ms: T + U − ω·h does not grow (last
    0.2 s vs first)."""
    _, disc, ss = _atr()
    corr = LinearCorrection.pole_correction(linearize(ss))
    assert not _grows(_free_vibration_jacobi(disc, ss, 2.0, rho, 2.0, correction=corr))


@pytest.mark.slow
def test_free_vibration_energy_atr_10s() -> None:
    """An undamped blade does not gain energy: the ATR at 72 rad/s, 10 s after releasing a 2 N
    flap tip load, no structural damping, Δt = 1 ms.

    Eq. 15 as discretized has spuriously negative-damped modes (the paper's Section 3.2
    effect; ζ down to −1.4e-3 here, checked below, bf3 at 394 rad/s −6.8e-5): ρ∞ = 0.5
    out-damps them at Δt = 1 ms, ρ∞ = 0.9 does not (no second-order scheme with that ρ∞ can:
    its dissipation at ωΔt = 0.4 is ~1e-6 per step) — the energy grows. With the pole
    correction (the paper's remedy carried into the nonlinear equations) it does not grow
    for ρ∞ = 0.9 or 0.5, and ρ∞ = 1 keeps it (bench_timeint part 4 prints the trends)."""
    from blade_model.modal import compute_modes

    _, disc, ss = _atr()
    lin = linearize(ss)
    assert compute_modes(lin).damping_ratio.min() < -1e-3
    assert not _grows(_free_vibration_jacobi(disc, ss, 2.0, 0.5, 10.0))
    assert _grows(_free_vibration_jacobi(disc, ss, 2.0, 0.9, 10.0))
    corr = LinearCorrection.pole_correction(lin)
    for rho in (0.9, 0.5):
        assert not _grows(_free_vibration_jacobi(disc, ss, 2.0, rho, 10.0, correction=corr))
    j = _free_vibration_jacobi(disc, ss, 2.0, 1.0, 10.0, correction=corr)
    m = len(j) // 10
    assert j[-m:].mean() == pytest.approx(j[:m].mean(), rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["disturbance", "actuation"])
@pytest.mark.parametrize("model", ["kelvin-voigt", "modal"])
def test_atr_small_amplitude_matches_linear_zoh(kind: str, model: str) -> None:
    """Small amplitudes follow the linear model on the ATR (72 rad/s; damping ζ = 0.008 on modes
    1 and 4 by the Kelvin-Voigt model, or on every mode by the pole correction — the sim
    loop's plants): every significant sensor channel (Eq. 18, RMS > 1 % of the largest) of
    the nonlinear plant matches the exact ZOH response of Eq. (19) within 1 % RMS over 1 s
    (Δt = 50 µs)."""
    from blade_model.actuators import sensor_matrices

    blade, disc, ss = _atr()
    assert blade.actuators is not None
    assert blade.sensors is not None
    lin = linearize(ss)
    dt = 5e-5
    lp, plant = twin_steppers(disc, ss, lin, model, dt)
    sm, _ = sensor_matrices(disc, blade.actuators, blade.sensors)
    n, na = disc.n_elements, disc.n_actuators
    w = np.zeros((n, 6))
    uad = np.zeros(na)
    if kind == "disturbance":  # flap load of 1e-3 g on every element, chord load mid-span
        w[:, 2] = 1e-3 * blade.section.mass_per_length * 9.81 * disc.dl
        w[n // 2, 1] = 1e-3 * w[0, 2]
    else:  # two AFC channels ramped for 50 ms (to 5 V and -2.5 V), then held
        uad[2], uad[5] = 100.0, -50.0
    y_lin, y_nl = [], []
    for k in range(round(1.0 / dt)):
        u_k = uad if k < round(0.05 / dt) else np.zeros(na)
        lp.step(np.concatenate([u_k, w.ravel()]))
        plant.step(u_k, w)
        y_lin.append(sm @ lp.s[: lin.n_x])
        y_nl.append(sm @ (plant.x - ss.x))
    np.testing.assert_allclose(plant.ua, lp.s[lin.n_x:], atol=1e-9)
    yl, yn = np.asarray(y_lin), np.asarray(y_nl)
    rms = np.sqrt(np.mean(yl**2, axis=0))
    err = np.sqrt(np.mean((yn - yl) ** 2, axis=0))
    significant = rms > 0.01 * rms.max()
    assert significant.sum() >= 12
    assert np.max(err[significant] / rms[significant]) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("omega", [3.189, 72.0])
def test_steady_state_does_not_drift_with_damping_and_trapezoidal(omega: float) -> None:
    """The steady state does not drift also with ρ∞ = 1 and structural damping (Table 1,
    12 elements)."""
    blade = load_blade("table1")
    disc = discretize(blade, 12)
    ss = solve_steady(disc, blade.motion.replace(np.array([0.0, 0.0, omega])))
    damping = tune(linearize(ss), 0.008)
    plant = NonlinearStepper(disc, ss.motion, 1e-3, initial=ss, rho_inf=1.0, damping=damping)
    worst = 0.0
    for _ in range(1000):
        plant.step()
        worst = max(worst, float(np.abs(plant.x - ss.x).max()))
    assert worst / np.abs(ss.x).max() < 1e-9


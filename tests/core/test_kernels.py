"""The compiled kernels (blade_model.kernels) against the numpy reference.

References: the core residual :func:`blade_model.fe.element_residual` and the numpy path of
:class:`blade_model.nonlinear.BladeProblem` (``kernels=False``: ``element_residual``,
``_dead_tip_values``, ``_blocks`` from :func:`blade_model.fe.element_jacobians` and the
damping blocks). Agreement is to 1e-12 of the magnitude of what is compared (round-off: the
kernels sum in another order), and a trajectory with a dead tip load, actuator rates and
disturbances stays within 1e-12 of the reference's.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from blade_model import kernels
from blade_model.blade import load_blade
from blade_model.damping import StructuralDamping, tune
from blade_model.fe import Discretization, discretize, element_residual
from blade_model.linear import linearize
from blade_model.nonlinear import BladeProblem, Excitation, LinearCorrection, NonlinearStepper
from blade_model.steady import SteadyState, solve_steady

FloatArray = NDArray[np.float64]
TOL = 1e-12


def _close(got: FloatArray, ref: FloatArray, tol: float = TOL) -> float:
    """Largest |got − ref| relative to the largest |ref| of the same last-axis entry (per
    residual component, per Jacobian row); asserts ≤ tol."""
    lead = tuple(range(ref.ndim - 1))
    scale = np.maximum(np.abs(ref).max(axis=lead), 1e-300)
    err = float(np.max(np.abs(got - ref).max(axis=lead) / scale))
    assert err <= tol, f"kernel vs reference: {err:.3e} > {tol:.0e}"
    return err


@pytest.fixture(scope="module")
def atr() -> tuple[Discretization, SteadyState]:
    blade = load_blade("atr")
    n = blade.elements
    assert blade.actuators is not None
    disc = discretize(blade, n, actuation=blade.actuators.actuation_matrices(n))
    return disc, solve_steady(disc, blade.motion)


def _operating_point(disc: Discretization, ss: SteadyState, seed: int, bend: float
                     ) -> tuple[Excitation, FloatArray, FloatArray]:
    """The steady state plus perturbations of its own size per variable group; ``bend``
    scales the moments (large: rotations beyond the series range of exp)."""
    rng = np.random.default_rng(seed)
    na, n = disc.n_actuators, disc.n_elements
    mag = np.maximum(np.abs(ss.nodal).max(axis=0), 1.0)
    xn = ss.nodal + 0.1 * mag * rng.normal(size=ss.nodal.shape)
    xn[:, 3:6] *= bend
    xd = 10.0 * mag * rng.normal(size=ss.nodal.shape)
    exc = Excitation(rng.normal(size=(n, 6)), 100.0 * rng.normal(size=na),
                     1e3 * rng.normal(size=na), xn[0, 6:12].copy(), xd[0, 6:12].copy())
    return exc, xn, xd


def _problem(disc: Discretization, ss: SteadyState, exc: Excitation, kernels_: bool,
             damped: bool, dead: bool) -> BladeProblem:
    damping = StructuralDamping(2e-4, 0.5, ss.nodal) if damped else StructuralDamping()
    tip = np.array([3.0, -2.0, 40.0]) if dead else None
    moment = np.array([0.5, 1.0, -0.2]) if dead else None
    return BladeProblem(disc, lambda _t: exc, tip_force=tip, tip_moment=moment,
                        damping=damping, kernels=kernels_)


@pytest.mark.parametrize("bend", [1.0, 300.0])
def test_element_residual_equals_the_core_residual(atr: tuple[Discretization, SteadyState],
                                                   bend: float) -> None:
    disc, ss = atr
    exc, xn, xd = _operating_point(disc, ss, 1, bend)
    n = disc.n_elements
    out = np.empty((n, 12))
    kernels.element_residual(xn, xd, exc.ua, exc.ua_dot, exc.w, 1.0 / disc.dl,
                             np.ascontiguousarray(disc.flexibility),
                             np.ascontiguousarray(disc.mass),
                             np.ascontiguousarray(disc.actuation), 0.0, 0.0, np.zeros((n, 6)),
                             out)
    ref = element_residual(disc, xn, xd, exc.w, exc.ua, exc.ua_dot)
    _close(out, ref)
    # the check bites: one bending moment off by 1e-9 of itself is far above the tolerance
    xn_bad = xn.copy()
    xn_bad[5, 4] *= 1.0 + 1e-9
    bad = element_residual(disc, xn_bad, xd, exc.w, exc.ua, exc.ua_dot)
    with pytest.raises(AssertionError, match="kernel vs reference"):
        _close(out, bad)


@pytest.mark.parametrize(("damped", "dead", "bend"),
                         [(False, False, 1.0), (True, False, 1.0), (True, True, 1.0),
                          (True, True, 300.0), (False, True, 300.0)])
def test_problem_residual_equals_the_numpy_path(atr: tuple[Discretization, SteadyState],
                                                damped: bool, dead: bool, bend: float) -> None:
    disc, ss = atr
    exc, xn, xd = _operating_point(disc, ss, 2, bend)
    new = _problem(disc, ss, exc, True, damped, dead)
    ref = _problem(disc, ss, exc, False, damped, dead)
    rng = np.random.default_rng(5)
    z = np.zeros(new.size)
    zd = np.zeros(new.size)
    mask = new.index >= 0
    z[new.index[mask]] = xn[mask]
    zd[new.index[mask]] = xd[mask]
    if dead:
        z[new.n_x:] += rng.normal(size=6)
    got, want = new.residual(z, zd, 0.0), ref.residual(z, zd, 0.0)
    _close(got[: new.n_x], want[: new.n_x])
    if dead:  # the tip rows: (F̂ᴺ, M̂ᴺ) − Cᴺ (P_b, Q_b), against Cᴺ from numpy's expm_so3
        tip_new = z[new.n_x:] - got[new.n_x:]
        tip_ref = z[new.n_x:] - want[new.n_x:]
        _close(tip_new, tip_ref)


@pytest.mark.parametrize("bend", [1.0, 300.0, 3e4])  # element rotations to 7e-4, 0.12, 12 rad
def test_dead_tip_values_equal_the_numpy_path(atr: tuple[Discretization, SteadyState],
                                              bend: float) -> None:
    disc, ss = atr
    exc, xn, _ = _operating_point(disc, ss, 2, bend)
    ref = _problem(disc, ss, exc, False, False, True)
    out = np.empty(6)
    kernels.dead_tip_values(xn, exc.ua, disc.dl, np.ascontiguousarray(disc.flexibility),
                            np.ascontiguousarray(disc.actuation), ref.loads.tip_force,
                            ref.loads.tip_moment, out)
    want = ref._dead_tip_values(xn, exc.ua)
    _close(out[None, 0:3], want[None, 0:3])
    _close(out[None, 3:6], want[None, 3:6])


@pytest.mark.parametrize(("damped", "dead"), [(False, False), (True, False), (True, True)])
def test_newton_blocks_equal_the_numpy_path(atr: tuple[Discretization, SteadyState],
                                            damped: bool, dead: bool) -> None:
    disc, ss = atr
    exc, xn, xd = _operating_point(disc, ss, 3, 30.0)
    new = _problem(disc, ss, exc, True, damped, dead)
    ref = _problem(disc, ss, exc, False, damped, dead)
    z = np.zeros(new.size)
    zd = np.zeros(new.size)
    mask = new.index >= 0
    z[new.index[mask]] = xn[mask]
    zd[new.index[mask]] = xd[mask]
    for c_z, c_zdot in [(1.0, 0.0), (0.0, 1.0), (0.6667, 2.3e3)]:
        got, _ = new._blocks(z, zd, exc, c_z, c_zdot)
        want, _ = ref._blocks(z, zd, exc, c_z, c_zdot)
        _close(got[:, None], want[:, None])  # all blocks, relative to the largest entry
        _close(new._dense_jacobian(z, zd, 0.0, c_z, c_zdot).T,  # per row (equation)
               ref._dense_jacobian(z, zd, 0.0, c_z, c_zdot).T)


def _trajectory(disc: Discretization, stepper: Callable[[bool], NonlinearStepper],
                kernels_: bool, steps: int
                ) -> tuple[FloatArray, NDArray[np.int64], NonlinearStepper]:
    """Loop-like inputs: a smooth actuator rate changing every step, a disturbance held for
    ten steps at a time."""
    rng = np.random.default_rng(7)
    st = stepper(kernels_)
    na, n = disc.n_actuators, disc.n_elements
    phase = rng.uniform(0, 2 * np.pi, na)
    zs, its = [st.integrator.z.copy()], []
    w = np.zeros((n, 6))
    for k in range(steps):
        if k % 10 == 0:
            w = 0.5 * rng.normal(size=(n, 6))
        ua_dot = 300.0 * np.sin(2 * np.pi * 40.0 * k * st.dt + phase)
        its.append(st.step(ua_dot, w).iterations)
        zs.append(st.integrator.z.copy())
    return np.asarray(zs), np.asarray(its, dtype=np.int64), st


@pytest.mark.parametrize("case", ["kelvin-voigt, tip force", "modal correction"])
def test_trajectory_equals_the_numpy_path(atr: tuple[Discretization, SteadyState],
                                          case: str) -> None:
    disc, ss = atr
    lin = linearize(ss)
    if case == "modal correction":
        corr = LinearCorrection.pole_correction(lin, 0.008)

        def stepper(k: bool) -> NonlinearStepper:
            return NonlinearStepper(disc, ss.motion, 1e-3, initial=ss, correction=corr,
                                    kernels=k)
    else:
        damping = tune(lin, 0.008, (0, 3))

        def stepper(k: bool) -> NonlinearStepper:
            return NonlinearStepper(disc, ss.motion, 1e-3, initial=ss, damping=damping,
                                    tip_force=np.array([0.0, 0.0, 1.0]), kernels=k)

    new, its_new, st = _trajectory(disc, stepper, True, 150)
    ref, its_ref, _ = _trajectory(disc, stepper, False, 150)
    np.testing.assert_array_equal(its_new, its_ref)
    # per variable group (F, M, V, Ω and the tip values), relative to the group's magnitude
    # as the Newton step test measures it (problem.scale of the largest state)
    scale = st.problem.scale(np.abs(ref).max(axis=0))
    err = float(np.max(np.abs(new - ref) / scale))
    assert err <= TOL, f"trajectory differs by {err:.3e} of the group scale"
    assert np.max(np.abs(ref - ref[0])) > 1e3 * TOL * np.max(np.abs(ref))  # the inputs acted

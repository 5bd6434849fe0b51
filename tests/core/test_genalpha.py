"""The generalized-α scheme (blade_model.genalpha) on linear problems.

Reference numbers come from outside the integrator: the generalized-α amplification of
ẏ = λy worked out here by hand, exact solutions and the eigenvalues of the linearization.
The nonlinear blade is in test_nonlinear.py, the ZOH plants in test_discrete.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from blade_model.blade import Blade, load_blade
from blade_model.fe import Discretization, discretize
from blade_model.genalpha import AlphaParameters, GeneralizedAlpha, LinearProblem
from blade_model.linear import linearize
from blade_model.steady import SteadyState, solve_steady

RHOS = (0.0, 0.5, 0.9, 1.0)


def _table1(n: int, omega: float) -> tuple[Blade, Discretization, SteadyState]:
    blade = load_blade("table1")
    disc = discretize(blade, n)
    ss = solve_steady(disc, blade.motion.replace(np.array([0.0, 0.0, omega])))
    return blade, disc, ss


def _scheme_map(lam: complex, h: float, rho: float) -> np.ndarray:
    """Generalized-α step map of ẏ = λy on (y, ẏ), written out from JWH's three equations."""
    p = AlphaParameters(rho)
    am, af, g = p.alpha_m, p.alpha_f, p.gamma
    left = np.array([[-lam * af, am], [1.0, -h * g]], dtype=complex)
    right = np.array([[lam * (1 - af), -(1 - am)], [1.0, h * (1 - g)]], dtype=complex)
    return np.asarray(np.linalg.solve(left, right))


def _step_map(problem: LinearProblem, h: float, rho: float) -> np.ndarray:
    """The integrator's one-step map on (z, ż), column by column from unit states."""
    n = problem.size
    out = np.zeros((2 * n, 2 * n))
    for i in range(2 * n):
        s = np.zeros(2 * n)
        s[i] = 1.0
        integ = GeneralizedAlpha(problem, h, s[:n], s[n:], rho_inf=rho, tol=1e-13)
        integ.step()
        out[:n, i] = integ.z
        out[n:, i] = integ.zdot
    return out


def test_trapezoidal_parameters() -> None:
    p = AlphaParameters(1.0)
    assert (p.alpha_m, p.alpha_f, p.gamma) == (0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="rho_inf"):
        AlphaParameters(1.5)


@pytest.mark.parametrize("rho", RHOS)
def test_oscillator_spectral_radius_at_infinity_is_rho(rho: float) -> None:
    """Oscillator: ρ(step map) → ρ∞ as ωΔt → ∞ (unresolved modes are damped); ≈ 1 for
    ωΔt → 0 (resolved ones keep their amplitude)."""
    om = 1.0
    prob = LinearProblem(np.array([[0.0, -om], [om, 0.0]]), np.eye(2))
    # the two roots at infinity coincide (a Jordan pair): they approach −ρ∞ like (ωΔt)^-½
    big = np.abs(np.linalg.eigvals(_step_map(prob, 1e12, rho)))
    assert big.max() == pytest.approx(rho, abs=2e-6)
    small = np.linalg.eigvals(_step_map(prob, 1e-3, rho))
    principal = small[np.argsort(-np.abs(small))[:2]]
    np.testing.assert_allclose(np.abs(principal), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(principal))), [1e-3, 1e-3], rtol=1e-6)


@pytest.mark.parametrize("rho", [0.5, 1.0])
def test_oscillator_second_order(rho: float) -> None:
    """Second order: the error of a forced oscillator at t = 1 s drops 4× per halving of Δt."""
    om = 6.0
    a = np.array([[0.0, -om], [om, 0.0]])

    def forcing(t: float) -> np.ndarray:
        return np.array([np.sin(3 * t), 0.0])

    def run(h: float) -> np.ndarray:
        integ = GeneralizedAlpha(LinearProblem(a, np.eye(2), forcing), h, np.array([1.0, 0.0]),
                                 rho_inf=rho, tol=1e-14)
        for _ in range(round(1.0 / h)):
            integ.step()
        return integ.z

    # exact: ż = −A z + b(t), z(1) = e^{−A} z0 + ∫₀¹ e^{−A(1−τ)} b(τ) dτ, where e^{−As} is the
    # rotation [[cos ωs, sin ωs], [−sin ωs, cos ωs]]; Simpson's rule on 20001 points
    from scipy.integrate import simpson

    sol = np.array([np.cos(om), -np.sin(om)])
    ts = np.linspace(0.0, 1.0, 20001)
    b1 = np.sin(3 * ts)
    exact = sol + np.array([simpson(b1 * np.cos(om * (1 - ts)), x=ts),
                            simpson(-b1 * np.sin(om * (1 - ts)), x=ts)])
    errs = [np.linalg.norm(run(h) - exact) for h in (0.02, 0.01, 0.005)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.85) & (orders < 2.2)), orders


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_beam_step_map_is_the_scheme_on_every_mode(rho: float) -> None:
    """Beam: the integrator's step map of the linearized rotating beam has
    exactly the eigenvalues of the scalar scheme at each beam eigenvalue, and its stiff
    extension/shear modes (ωΔt ~ 1e5) sit at ρ∞."""
    _, _, ss = _table1(3, 3.189)
    lin = linearize(ss)
    prob = LinearProblem(lin.JX.toarray(), lin.JXdot.toarray())
    h = 1e-3
    got = np.linalg.eigvals(_step_map(prob, h, rho))
    lam = sla.eigvals(lin.system_matrix())
    theory = np.concatenate([np.linalg.eigvals(_scheme_map(x, h, rho)) for x in lam])
    for mu in theory:
        assert np.min(np.abs(got - mu)) < 1e-5
    stiff = np.abs(lam) * h > 1e4
    assert stiff.sum() >= 6
    top = np.concatenate([np.abs(np.linalg.eigvals(_scheme_map(x, h, rho))) for x in lam[stiff]])
    assert top.max() == pytest.approx(rho, abs=0.02)

"""Implicit time integration of the full nonlinear FE equations (Eq. 15), and the linear ZOH plant.

The paper stops at the linearized model (Eq. 19) and notes that simulating the nonlinear
equations needs an energy-decaying algorithm. The semi-discrete equations (Eq. 15, all
elements) form the first-order implicit system

    R(z, ż, t) = J_Ẋ(z) ż + h(z, w(t), ua(t), u̇a(t), root(t)) = 0,        z = x (12N,)

(J_Ẋ is the mass/compliance matrix, constant without structural damping); with a dead tip
load the six tip values join the unknowns, ``z = [x; (F̂ᴺ, M̂ᴺ)]`` (12N + 6,), with the six
algebraic equations ``(F̂ᴺ, M̂ᴺ) − Cᴺ(x) (P_b, Q_b) = 0`` (see :mod:`blade_model.steady`).

Scheme: generalized-α for first-order systems (Jansen, Whiting & Hulbert 2000). Per step,

    ż_{n+αm} = ż_n + αm (ż_{n+1} − ż_n),     z_{n+αf} = z_n + αf (z_{n+1} − z_n),
    z_{n+1} = z_n + Δt ż_n + γ Δt (ż_{n+1} − ż_n),
    R(z_{n+αf}, ż_{n+αm}, t_n + αf Δt) = 0,

    αm = ½ (3 − ρ∞)/(1 + ρ∞),   αf = 1/(1 + ρ∞),   γ = ½ + αm − αf.

It is second-order accurate and A-stable for ρ∞ ∈ [0, 1]; ρ∞ is the spectral radius of the
step map for ωΔt → ∞ (both roots tend to −ρ∞), so ρ∞ < 1 damps the unresolved
extension/shear modes (10⁵-10⁸ rad/s) while the resolved ones keep their amplitude to third
order in ωΔt; ρ∞ = 1 is the trapezoidal rule (no dissipation). The residual form needs no
inverse of J_Ẋ, so a singular mass/compliance matrix (rigid directions, the dead-load rows)
is fine: such rows are algebraic equations enforced at t_{n+αf}.

Newton: unknown z_{n+1}; ``∂R/∂z_{n+1} = αf (J_X + αm/(αf γ Δt) J_Ẋ)`` from the core's
analytic element Jacobians (:func:`blade_model.fe.element_jacobians`), assembled dense (small
N), banded (LAPACK gbtrf) or sparse (SuperLU, with a dead tip load). The factorization is
reused across steps while the contraction rate of the simplified Newton iteration stays
below ``theta_refactor`` (measured in ``bench/bench_timeint.py``).

Inputs are evaluated at t_{n+αf}: element loads w (N, 6), actuator voltages ua and rates u̇a
(n_act,), root values (V̂⁰, Ω̂⁰) and their rates. The plants hold inputs as the sim loop
applies them, zero-order hold over each step: w and u̇a constant, ua integrated (linear).
A held input that jumps at t_n makes ż jump too (R is linear in ż), so
:class:`NonlinearPlant` restarts the rate history there, ``ż_n ← ż_n − J_Ẋ⁻¹ ΔR_input``;
without that a scheme that carries ż across the jump is only first-order accurate.

Energy: :func:`energy` gives kinetic + strain energy (Eqs. 10-11, element-barred values). A
root driven at constant ω does work on the blade, so T + U is not conserved in rotation; the
conserved quantity (v = 0) is :func:`jacobi_integral`, ``T + U − ω·h``. The discretized
equations themselves are not conservative: their linearization has damping errors of both
signs (the paper's Section 3.2; ATR at 12 elements: ζ from −1.4e-3 to +1.5e-3, e.g. bf3 at
394 rad/s −6.8e-5, shrinking ~1/N²). Numerical dissipation out-damps the negative ones only
where it is strong enough: ρ∞ = 0.5 at Δt = 1 ms does, ρ∞ = 0.9 (dissipation ~1e-6 per step
at ωΔt = 0.4) does not and the energy of an undamped rotating ATR grows. The remedy is the
paper's own, carried into the nonlinear equations: :class:`LinearCorrection` (pole
correction; then ρ∞ = 0.9 and 0.5 lose energy and ρ∞ = 1 keeps it; ``bench_timeint`` part 4).

Damping, and how the two plants relate: either the physical Kelvin-Voigt model of
:mod:`blade_model.damping` (ζs on chosen modes, ζ rising with frequency; the raw Eq. 15
model, which it out-damps), or modal damping through :class:`LinearCorrection` with ζs —
the full-order linear plant of the sim loop exactly, at the linearization (tested).

Use from the sim loop (one control period Δt):

* nonlinear: ``plant = NonlinearPlant(disc, motion, dt, damping=...)``, then per period
  ``plant.step(ua_dot, w)``; state ``plant.x`` (12N,), ``plant.ua``, ``plant.nodal``.
* linear: ``plant, system = linear_plant(lin, dt, damping=...)`` (Eq. 19, exact ZOH), or
  ``LinearPlant(zoh(modal.system, dt))`` for the modal form (Eq. 20); per period
  ``plant.step(np.concatenate([ua_dot, w.ravel()]))``.

Time series convention (README): arrays of shape (n_samples, n_channels), sample k at
t = k·dt.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.linalg import lapack

from .blade import Motion
from .damping import (
    NONE,
    StructuralDamping,
    element_blocks_rate,
    element_blocks_state,
    mass_blocks,
)
from .errors import ConvergenceError
from .fe import Discretization, element_jacobians, element_state
from .kinematics import ReferenceLine, reference_line
from .linear import LinearModel, StateSpace
from .so3 import expm_so3
from .steady import Loads, SteadyState, dead_load_columns, dead_tip_load, root_values, solve_steady

FloatArray = NDArray[np.float64]

__all__ = [
    "AlphaParameters",
    "BladeProblem",
    "DiscreteStateSpace",
    "Excitation",
    "GeneralizedAlpha",
    "LinearCorrection",
    "LinearPlant",
    "LinearProblem",
    "NonlinearPlant",
    "StepReport",
    "Trajectory",
    "angular_momentum",
    "deformed_line",
    "energy",
    "jacobi_integral",
    "linear_plant",
    "simulate",
    "zoh",
]

E1 = np.array([1.0, 0.0, 0.0])
# Unknowns up to which the dense LU is used (bench_timeint part 3: per step dense is the
# faster at N = 12, the two are even at N = 24, banded wins beyond and grows far slower).
DENSE_LIMIT = 150
# Absolute floors (SI) of the per-group scales in the Newton step test: F, M, V, Ω.
_SCALE_FLOOR = np.array([1e-6, 1e-6, 1e-9, 1e-9])
_CROSS = 1e-3
_PERM1 = np.array([1, 2, 0])
_PERM2 = np.array([2, 0, 1])


# --------------------------------------------------------------------------- the scheme


@dataclasses.dataclass(frozen=True)
class AlphaParameters:
    """Generalized-α parameters for first-order systems (Jansen, Whiting & Hulbert 2000).

    Attributes:
        rho_inf: spectral radius at ωΔt → ∞, in [0, 1].
    """

    rho_inf: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.rho_inf <= 1.0:
            msg = f"rho_inf must be in [0, 1], got {self.rho_inf}"
            raise ValueError(msg)

    @property
    def alpha_m(self) -> float:
        return 0.5 * (3.0 - self.rho_inf) / (1.0 + self.rho_inf)

    @property
    def alpha_f(self) -> float:
        return 1.0 / (1.0 + self.rho_inf)

    @property
    def gamma(self) -> float:
        return 0.5 + self.alpha_m - self.alpha_f


class Factorization(Protocol):
    """A factorized Newton matrix."""

    def solve(self, rhs: FloatArray) -> FloatArray: ...


class Problem(Protocol):
    """A first-order implicit system R(z, ż, t) = 0 for :class:`GeneralizedAlpha`."""

    @property
    def size(self) -> int: ...

    def residual(self, z: FloatArray, zdot: FloatArray, t: float) -> FloatArray:
        """R (size,)."""
        ...

    def factor(self, z: FloatArray, zdot: FloatArray, t: float, c_z: float,
               c_zdot: float) -> Factorization:
        """Factorization of ``c_z ∂R/∂z + c_zdot ∂R/∂ż``."""
        ...

    def scale(self, z: FloatArray) -> FloatArray:
        """(size,) positive magnitudes for the relative Newton step test."""
        ...

    def initial_rate(self, z: FloatArray, t: float) -> FloatArray:
        """A consistent ż at (z, t)."""
        ...


class _Dense:
    def __init__(self, mat: FloatArray) -> None:
        self.lu, self.piv, info = lapack.dgetrf(mat)
        if info != 0:
            msg = f"singular Newton matrix (dgetrf info {info})"
            raise np.linalg.LinAlgError(msg)

    def solve(self, rhs: FloatArray) -> FloatArray:
        out, _ = lapack.dgetrs(self.lu, self.piv, rhs)
        return np.asarray(out)


class _Banded:
    def __init__(self, ab: FloatArray, kl: int, ku: int) -> None:
        self.kl, self.ku = kl, ku
        self.lu, self.piv, info = lapack.dgbtrf(ab, kl, ku)
        if info != 0:
            msg = f"singular Newton matrix (dgbtrf info {info})"
            raise np.linalg.LinAlgError(msg)

    def solve(self, rhs: FloatArray) -> FloatArray:
        out, _ = lapack.dgbtrs(self.lu, self.kl, self.ku, rhs, self.piv)
        return np.asarray(out)


class _Sparse:
    def __init__(self, mat: sp.csc_matrix) -> None:
        try:
            self.lu = spla.splu(mat)
        except RuntimeError as exc:
            msg = f"singular Newton matrix ({exc})"
            raise np.linalg.LinAlgError(msg) from None

    def solve(self, rhs: FloatArray) -> FloatArray:
        return np.asarray(self.lu.solve(rhs))


@dataclasses.dataclass
class StepReport:
    """What one call of :meth:`GeneralizedAlpha.step` did.

    Attributes:
        iterations: Newton iterations (all substeps).
        factorizations: Newton-matrix factorizations.
        substeps: number of substeps (1 unless a Newton failure forced a split).
    """

    iterations: int = 0
    factorizations: int = 0
    substeps: int = 0


class GeneralizedAlpha:
    """Generalized-α integrator (module docstring) with simplified Newton and Jacobian reuse.

    Args:
        problem: the implicit system.
        dt: step Δt (s).
        z0: (size,) initial state; zdot0: initial rate (default ``problem.initial_rate``).
        rho_inf: ρ∞ ∈ [0, 1] (1 = trapezoidal rule).
        t0: initial time (s).
        tol: Newton stops when max |δz|/scale ≤ tol (scale from ``problem.scale``).
        max_iter: Newton iterations before the step is retried (fresh Jacobian, then halved
            substeps, up to ``max_split`` halvings).
        reuse_jacobian: keep the factorization across steps (refactor when the iteration
            contracts slower than ``theta_refactor``); False refactors every step.
    """

    def __init__(self, problem: Problem, dt: float, z0: FloatArray,
                 zdot0: FloatArray | None = None, *, rho_inf: float = 0.5, t0: float = 0.0,
                 tol: float = 1e-10, max_iter: int = 10, reuse_jacobian: bool = True,
                 theta_refactor: float = 0.25, max_split: int = 6) -> None:
        if not dt > 0:
            msg = f"dt must be positive, got {dt}"
            raise ValueError(msg)
        self.problem = problem
        self.dt = float(dt)
        self.params = AlphaParameters(rho_inf)
        self.t = float(t0)
        self.z = np.array(z0, dtype=float)
        self.zdot = (problem.initial_rate(self.z, self.t) if zdot0 is None
                     else np.array(zdot0, dtype=float))
        self.tol = tol
        self.max_iter = max_iter
        self.reuse_jacobian = reuse_jacobian
        self.theta_refactor = theta_refactor
        self.max_split = max_split
        self._factor: Factorization | None = None
        self._factor_h = 0.0
        self._stale = True
        self._scale = problem.scale(self.z)
        self._zdot_prev = self.zdot
        self._prev_h = 0.0
        self.factorizations = 0

    def restart_rate(self, zdot: FloatArray) -> None:
        """Replace ż_n (after an input discontinuity at t_n) and forget the rate history."""
        self.zdot = np.array(zdot, dtype=float)
        self._zdot_prev = self.zdot
        self._prev_h = 0.0

    def step(self) -> StepReport:
        """Advance by Δt; raises ConvergenceError if Newton fails even with substeps."""
        report = StepReport()
        self._advance(self.dt, 0, report)
        return report

    def _advance(self, h: float, depth: int, report: StepReport) -> None:
        if self._attempt(h, report, fresh=False):
            report.substeps += 1
            return
        if self._attempt(h, report, fresh=True):
            report.substeps += 1
            return
        if depth >= self.max_split:
            msg = f"time step at t = {self.t:.6g} s: Newton failed with step {h:.3g} s"
            raise ConvergenceError(msg, report.iterations, float("nan"))
        self._advance(0.5 * h, depth + 1, report)
        self._advance(0.5 * h, depth + 1, report)

    def _attempt(self, h: float, report: StepReport, *, fresh: bool) -> bool:
        p = self.params
        am, af, g = p.alpha_m, p.alpha_f, p.gamma
        z, zd = self.z, self.zdot
        # predictor: ż extrapolated linearly from the last two steps (same h), else held
        zd1 = 2.0 * zd - self._zdot_prev if self._prev_h == h and not fresh else zd.copy()
        z1 = z + h * ((1.0 - g) * zd + g * zd1)
        ta = self.t + af * h
        c_zdot = am / (af * g * h)
        scale = np.maximum(self._scale, self.problem.scale(z1))
        need = (fresh or self._factor is None or self._stale or self._factor_h != h
                or not self.reuse_jacobian)
        if need and not self._refactor(z + af * (z1 - z), zd + am * (zd1 - zd), ta, c_zdot,
                                       h, report):
            return False
        prev = np.inf
        for _ in range(self.max_iter):
            za = z + af * (z1 - z)
            zda = zd + am * (zd1 - zd)
            r = self.problem.residual(za, zda, ta)
            if not np.all(np.isfinite(r)):
                self._stale = True
                return False
            assert self._factor is not None
            dz = self._factor.solve(-r) / af
            z1 += dz
            zd1 += dz / (g * h)
            report.iterations += 1
            err = float(np.max(np.abs(dz) / scale))
            theta = err / prev if np.isfinite(prev) else 0.0
            # converged: the step is small, or (simplified Newton contracting with rate θ)
            # the remaining error θ/(1 − θ)·|δz| is (Hairer & Wanner's stopping rule); or
            # the iteration stagnates at round-off just above tol
            if err <= self.tol or (0.0 < theta < 1.0 and theta / (1.0 - theta) * err
                                   <= self.tol) or (err <= 100 * self.tol and theta > 0.5):
                if theta > self.theta_refactor:
                    self._stale = True
                self._zdot_prev, self._prev_h = self.zdot, h
                self.z, self.zdot, self.t = z1, zd1, self.t + h
                self._scale = np.maximum(self._scale, self.problem.scale(z1))
                return True
            if theta >= 1.0 or not np.isfinite(err):
                self._stale = True
                return False
            if theta > self.theta_refactor and self.reuse_jacobian:
                if not self._refactor(z + af * (z1 - z), zd + am * (zd1 - zd), ta, c_zdot, h,
                                      report):
                    return False
                prev = np.inf
                continue
            prev = err
        self._stale = True
        return False

    def _refactor(self, za: FloatArray, zda: FloatArray, ta: float, c_zdot: float, h: float,
                  report: StepReport) -> bool:
        try:
            self._factor = self.problem.factor(za, zda, ta, 1.0, c_zdot)
        except np.linalg.LinAlgError:
            self._factor = None
            return False
        self._factor_h = h
        self._stale = False
        report.factorizations += 1
        self.factorizations += 1
        return True


# --------------------------------------------------------------------------- linear problem


class LinearProblem:
    """``R = E ż + A z − b(t)`` with constant matrices (a test bed and a reference).

    Args:
        A: (n, n) ∂R/∂z; E: (n, n) ∂R/∂ż (may be singular); forcing: b(t) (n,) or None.
    """

    def __init__(self, A: FloatArray, E: FloatArray,
                 forcing: Callable[[float], FloatArray] | None = None) -> None:
        self.A = np.asarray(A, dtype=float)
        self.E = np.asarray(E, dtype=float)
        self.forcing = forcing

    @property
    def size(self) -> int:
        return int(self.A.shape[0])

    def residual(self, z: FloatArray, zdot: FloatArray, t: float) -> FloatArray:
        r: FloatArray = self.E @ zdot + self.A @ z
        if self.forcing is not None:
            r = r - self.forcing(t)
        return r

    def factor(self, z: FloatArray, zdot: FloatArray, t: float, c_z: float,
               c_zdot: float) -> Factorization:
        del z, zdot, t
        return _Dense(c_z * self.A + c_zdot * self.E)

    def scale(self, z: FloatArray) -> FloatArray:
        return np.full(z.shape, max(float(np.abs(z).max(initial=0.0)), 1e-300))

    def initial_rate(self, z: FloatArray, t: float) -> FloatArray:
        b = np.zeros(self.size) if self.forcing is None else self.forcing(t)
        return RateSolver(self.E, self.A).solve(b - self.A @ z)


class RateSolver:
    """Solves for rates: ``E ż = rhs`` on the differential rows, ``A ż = 0`` on the
    algebraic rows (rows of E that are zero), i.e. the time-differentiated constraints.

    Exact for index-1 systems (the algebraic rows determine the algebraic variables). With
    higher-index constraints (e.g. rigid extension/shear: the forces are Lagrange
    multipliers of f3) the multipliers' rates are not fixed by the equations; the
    minimum-norm rate is taken (ρ∞ < 1 damps what is inconsistent within a few steps).
    """

    def __init__(self, E: FloatArray, A: FloatArray) -> None:
        self.algebraic = ~np.any(E != 0, axis=1)
        mat = np.array(E, dtype=float)
        mat[self.algebraic] = A[self.algebraic]
        self._lu: tuple[FloatArray, NDArray[np.int32]] | None = None
        self._pinv: FloatArray | None = None
        lu, piv, info = lapack.dgetrf(mat)
        if info == 0 and np.all(np.isfinite(lu)) and np.min(np.abs(np.diag(lu))) > \
                1e-13 * np.max(np.abs(np.diag(lu))):
            self._lu = (lu, piv)
        else:
            self._pinv = np.linalg.pinv(mat, rcond=1e-12)

    def solve(self, rhs: FloatArray) -> FloatArray:
        b = np.array(rhs, dtype=float)
        b[self.algebraic] = 0.0
        if self._lu is not None:
            out, _ = lapack.dgetrs(self._lu[0], self._lu[1], b)
            return np.asarray(out)
        assert self._pinv is not None
        return np.asarray(self._pinv @ b)


# --------------------------------------------------------------------------- the blade


@dataclasses.dataclass(frozen=True)
class Excitation:
    """Inputs at one instant.

    Attributes:
        w: (N, 6) element resultant loads, B frame (see :mod:`blade_model.fe`), or None.
        ua: (n_act,) actuator voltages; ua_dot: (n_act,) their rates.
        root: (6,) root values (V̂⁰, Ω̂⁰) (Eqs. 6-7); root_dot: (6,) their rates.
    """

    w: FloatArray | None
    ua: FloatArray
    ua_dot: FloatArray
    root: FloatArray
    root_dot: FloatArray


ExcitationFn = Callable[[float], Excitation]


def constant_excitation(disc: Discretization, motion: Motion, w: FloatArray | None = None,
                        ua: FloatArray | None = None) -> ExcitationFn:
    """Constant root motion, loads and voltages (u̇a = 0)."""
    na = disc.n_actuators
    exc = Excitation(w, np.zeros(na) if ua is None else np.asarray(ua, dtype=float),
                     np.zeros(na), root_values(motion), np.zeros(6))
    return lambda _t: exc


@dataclasses.dataclass(frozen=True)
class LinearCorrection:
    """A constant linear term ``−G (x − x_ref)`` added to the residual of Eq. (15).

    :meth:`pole_correction` builds the paper's pole correction (Section 3.2) for the
    nonlinear plant: ``G = J_Ẋ K`` with K from :func:`blade_model.modal.modal_correction`,
    so that the corrected equations, linearized at the steady state ``x_ref``, have every
    pole on the imaginary axis (then at ζs) — the full-order linear plant of the sim loop
    (why: the module docstring's "Energy"). The term is dense (12N × 12N); it enters the
    dense Newton matrix and is left out of the banded/sparse ones (simplified Newton; K is
    of the size of the damping errors, tiny next to A).

    Attributes:
        gain: G (12N, 12N); reference: x_ref (12N,).
    """

    gain: FloatArray
    reference: FloatArray

    @classmethod
    def pole_correction(cls, lin: LinearModel, structural_damping: float = 0.0
                        ) -> LinearCorrection:
        from .modal import modal_correction

        k = modal_correction(lin, structural_damping=structural_damping)
        return cls(np.asarray(lin.JXdot @ k), np.array(lin.steady.x, dtype=float))


class BladeProblem:
    """Eq. (15) for all elements as a first-order implicit system (module docstring).

    Args:
        disc: the discretization.
        excitation: inputs as a function of time.
        tip_force, tip_moment: (3,) dead tip loads, b frame (constant); zero: free tip.
        damping: structural damping (:mod:`blade_model.damping`).
        solver: 'dense', 'banded', 'sparse' or 'auto' (dense up to DENSE_LIMIT unknowns).
        correction: a constant linear term (:class:`LinearCorrection`), e.g. pole correction.
    """

    def __init__(self, disc: Discretization, excitation: ExcitationFn, *,
                 tip_force: FloatArray | None = None, tip_moment: FloatArray | None = None,
                 damping: StructuralDamping = NONE, solver: str = "auto",
                 correction: LinearCorrection | None = None) -> None:
        self.disc = disc
        self.excitation = excitation
        self.damping = damping
        if correction is not None and correction.gain.shape != (disc.n_unknowns,) * 2:
            msg = (f"correction gain has shape {correction.gain.shape}, the discretization "
                   f"needs ({disc.n_unknowns}, {disc.n_unknowns})")
            raise ValueError(msg)
        self.correction = correction
        self.loads = Loads(tip_force=np.zeros(3) if tip_force is None else
                           np.asarray(tip_force, dtype=float),
                           tip_moment=np.zeros(3) if tip_moment is None else
                           np.asarray(tip_moment, dtype=float))
        self.dead = self.loads.has_dead_tip_load
        n = disc.n_elements
        self.n_x = disc.n_unknowns
        idx = disc.index.copy()
        if self.dead:
            idx[n, 0:6] = self.n_x + np.arange(6)
        self.index = idx
        self._mask = idx >= 0
        self._take = idx[self._mask]
        self.inv_dl = 1.0 / disc.dl
        self.flex = disc.flexibility
        self.mass = disc.mass
        self.emass = disc.element_mass
        self.act = disc.actuation
        self._alpha = damping.mass_coefficient
        self._mom_ref = np.zeros((n, 6))
        if self._alpha > 0:
            if damping.reference is None:
                msg = "the damping's mass term needs a reference state (damping.with_reference)"
                raise ValueError(msg)
            ref = np.asarray(damping.reference)
            vbar = 0.5 * (ref[1:, 6:12] + ref[:-1, 6:12])
            self._mom_ref = np.matmul(self.mass, vbar[..., None])[..., 0]
        self._uniform = bool(np.all(self.flex == self.flex[0])
                             and np.all(self.mass == self.mass[0]))
        self._flex_t = np.ascontiguousarray(self.flex[0].T)
        self._mass_t = np.ascontiguousarray(self.mass[0].T)
        self._emass_t = np.ascontiguousarray(self.emass[0].T)
        self._abuf = np.empty((12, n, 3))
        self._bbuf = np.empty((12, n, 3))
        # scatter pattern of element blocks (12 × 24) into z
        cols_e = np.concatenate([idx[:-1], idx[1:]], axis=1)  # (N, 24)
        rows = np.broadcast_to((12 * np.arange(n))[:, None, None]
                               + np.arange(12)[None, :, None], (n, 12, 24))
        cols = np.broadcast_to(cols_e[:, None, :], (n, 12, 24))
        self._keep = cols >= 0
        self._rows = rows[self._keep]
        self._cols = cols[self._keep]
        self._kl = int(np.max(self._rows - self._cols))
        self._ku = int(np.max(self._cols - self._rows))
        size = self.size
        if solver == "auto":
            solver = "dense" if size <= DENSE_LIMIT else ("sparse" if self.dead else "banded")
        if solver not in ("dense", "banded", "sparse"):
            msg = f"solver must be dense, banded, sparse or auto, got {solver!r}"
            raise ValueError(msg)
        if solver == "banded" and self.dead:
            solver = "sparse"  # the dead-load rows couple every curvature: not banded
        self.solver = solver
        self._group = np.zeros(size, dtype=np.intp)
        for j in range(n + 1):
            for g in range(4):
                ids = idx[j, 3 * g:3 * g + 3]
                self._group[ids[ids >= 0]] = g
        # unknowns sorted by group, and where each group starts: one reduceat per scale()
        self._group_order = np.argsort(self._group, kind="stable")
        self._group_starts = np.searchsorted(self._group[self._group_order], np.arange(4))
        self._group_present = np.isin(np.arange(4), self._group)

    @property
    def size(self) -> int:
        return self.n_x + (6 if self.dead else 0)

    # ---- nodal values
    def nodal(self, z: FloatArray, root: FloatArray, tip: FloatArray | None = None) -> FloatArray:
        """(N+1, 12) nodal X̂ from z and the prescribed root (and free-tip) values."""
        n = self.disc.n_elements
        xn = np.zeros((n + 1, 12))
        xn[self._mask] = z[self._take]
        xn[0, 6:12] = root
        if not self.dead:
            xn[n, 0:6] = 0.0 if tip is None else tip
        return xn

    def tip_values(self, z: FloatArray) -> FloatArray:
        """(6,) (F̂ᴺ, M̂ᴺ), B frame."""
        return z[self.n_x:].copy() if self.dead else np.zeros(6)

    # ---- residual
    def element_residual(self, xn: FloatArray, xn_dot: FloatArray, exc: Excitation) -> FloatArray:
        """(N, 12) Eq. (15) plus the viscous terms; equal to :func:`fe.element_residual`
        without damping (vectorized for speed)."""
        bar = 0.5 * (xn[1:] + xn[:-1])
        f = (xn[1:] - xn[:-1]) * self.inv_dl[:, None]
        if self._uniform:  # one BLAS call instead of N small ones
            strain = bar[:, 0:6] @ self._flex_t
            mom = bar[:, 6:12] @ self._mass_t
        else:
            strain = np.matmul(self.flex, bar[:, 0:6, None])[..., 0]
            mom = np.matmul(self.mass, bar[:, 6:12, None])[..., 0]
        if self.act.shape[2]:
            strain += self.act @ exc.ua
        kap = strain[:, 3:6]
        e1g = strain[:, 0:3] + E1
        F, M, V, Om = bar[:, 0:3], bar[:, 3:6], bar[:, 6:9], bar[:, 9:12]
        P, H = mom[:, 0:3], mom[:, 3:6]
        mu = self.damping.time_constant
        # all cross products of Eq. (15) in one batch: c[k] = a[k] × b[k]
        a, b = self._abuf, self._bbuf
        a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8] = (
            kap, Om, kap, e1g, Om, V, kap, e1g, kap)
        b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8] = F, P, M, F, H, P, V, Om, Om
        if mu > 0:
            sv = mu * xn_dot[:, 0:6]
            svb = 0.5 * (sv[1:] + sv[:-1])
            f[:, 0:6] += (sv[1:] - sv[:-1]) * self.inv_dl[:, None]
            a[9], a[10], a[11] = kap, kap, e1g
            b[9], b[10], b[11] = svb[:, 0:3], svb[:, 3:6], svb[:, 0:3]
        else:
            a, b = a[:9], b[:9]
        c = a[..., _PERM1] * b[..., _PERM2] - a[..., _PERM2] * b[..., _PERM1]
        f[:, 0:3] += c[0] - c[1]
        f[:, 3:6] += c[2] + c[3] - c[4] - c[5]
        f[:, 6:9] += c[6] + c[7]
        f[:, 9:12] += c[8]
        if mu > 0:
            f[:, 0:3] += c[9]
            f[:, 3:6] += c[10] + c[11]
        if self._alpha > 0:
            f[:, 0:6] -= self._alpha * (mom - self._mom_ref)
        if exc.w is not None:
            f[:, 0:6] += exc.w * self.inv_dl[:, None]
        bar_dot = 0.5 * (xn_dot[1:] + xn_dot[:-1])
        if self._uniform:
            f -= bar_dot @ self._emass_t
        else:
            f -= np.matmul(self.emass, bar_dot[..., None])[..., 0]
        if self.act.shape[2]:
            f[:, 6:12] -= self.act @ exc.ua_dot
        return f

    def residual(self, z: FloatArray, zdot: FloatArray, t: float) -> FloatArray:
        exc = self.excitation(t)
        xn = self.nodal(z, exc.root)
        xd = self.nodal(zdot, exc.root_dot, np.zeros(6))
        f = self.element_residual(xn, xd, exc).reshape(-1)
        if self.correction is not None:
            f -= self.correction.gain @ (z[: self.n_x] - self.correction.reference)
        if not self.dead:
            return f
        return np.concatenate([f, z[self.n_x:] - self._dead_tip_values(xn, exc.ua)])

    def _dead_tip_values(self, xn: FloatArray, ua: FloatArray) -> FloatArray:
        """(6,) ``Cᴺ (P_b, Q_b)`` with Cᴺ from Eq. (5) (as steady.dead_tip_load, without
        the sensitivities)."""
        sig = 0.5 * (xn[1:, 0:6] + xn[:-1, 0:6])
        kap = np.matmul(self.flex[:, 3:6, :], sig[..., None])[..., 0]
        if self.act.shape[2]:
            kap = kap + self.act[:, 3:6, :] @ ua
        steps = _rodrigues(-kap * self.disc.dl[:, None])
        c_tip = steps[0]
        for k in range(1, steps.shape[0]):
            c_tip = steps[k] @ c_tip
        return np.concatenate([c_tip @ self.loads.tip_force, c_tip @ self.loads.tip_moment])

    # ---- Jacobian
    def _blocks(self, z: FloatArray, zdot: FloatArray, exc: Excitation, c_z: float,
                c_zdot: float) -> tuple[FloatArray, FloatArray]:
        disc = self.disc
        xn = self.nodal(z, exc.root)
        ej = element_jacobians(disc, xn, exc.ua)
        eye = np.eye(12)[None] * self.inv_dl[:, None, None]
        half = 0.5 * ej.bar
        hm = -0.5 * self.emass
        left = c_z * (half - eye) + c_zdot * hm
        right = c_z * (half + eye) + c_zdot * hm
        mu = self.damping.time_constant
        if mu > 0:
            st = element_state(disc, xn, exc.ua)
            lr, rr = element_blocks_rate(disc, np.asarray(st.gamma), np.asarray(st.kappa))
            left[:, :, 0:6] += c_zdot * mu * lr
            right[:, :, 0:6] += c_zdot * mu * rr
            xd = self.nodal(zdot, exc.root_dot, np.zeros(6))
            svb = mu * 0.5 * (xd[1:, 0:6] + xd[:-1, 0:6])
            ds = 0.5 * c_z * element_blocks_state(disc, svb)
            left[:, :, 0:6] += ds
            right[:, :, 0:6] += ds
        if self._alpha > 0:
            mb = c_z * mass_blocks(disc, self._alpha)
            left += mb
            right += mb
        blocks = np.concatenate([left, right], axis=2)
        return blocks[self._keep], xn

    def factor(self, z: FloatArray, zdot: FloatArray, t: float, c_z: float,
               c_zdot: float) -> Factorization:
        exc = self.excitation(t)
        vals, xn = self._blocks(z, zdot, exc, c_z, c_zdot)
        size = self.size
        if self.solver == "banded":
            kl, ku = self._kl, self._ku
            ab = np.zeros((2 * kl + ku + 1, size))
            ab[kl + ku + self._rows - self._cols, self._cols] = vals
            return _Banded(ab, kl, ku)
        rows, cols = self._rows, self._cols
        extra: list[tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]] = []
        if self.dead:
            dtl = dead_tip_load(self.disc, xn, exc.ua, self.loads)
            dcx, dct = dead_load_columns(self.disc, dtl)
            blk = np.hstack([-c_z * dcx, c_z * (np.eye(6) - dct)])  # (6, size)
            r_idx, c_idx = np.nonzero(np.ones_like(blk, dtype=bool))
            extra.append((r_idx + self.n_x, c_idx, blk[r_idx, c_idx]))
        if self.solver == "dense":
            mat = np.zeros((size, size))
            mat[rows, cols] = vals
            for r_i, c_i, v in extra:
                mat[r_i, c_i] = v
            self._add_correction(mat, c_z)
            return _Dense(mat)
        all_r = np.concatenate([rows, *(e[0] for e in extra)])
        all_c = np.concatenate([cols, *(e[1] for e in extra)])
        all_v = np.concatenate([vals, *(e[2] for e in extra)])
        return _Sparse(sp.csc_matrix((all_v, (all_r, all_c)), shape=(size, size)))

    def rate_matrix(self, z: FloatArray, t: float) -> FloatArray:
        """Dense ∂R/∂ż (size, size) at z (the mass/compliance matrix, with damping)."""
        return self._dense_jacobian(z, np.zeros(self.size), t, 0.0, 1.0)

    def state_matrix(self, z: FloatArray, zdot: FloatArray, t: float) -> FloatArray:
        """Dense ∂R/∂z (size, size)."""
        return self._dense_jacobian(z, zdot, t, 1.0, 0.0)

    def _dense_jacobian(self, z: FloatArray, zdot: FloatArray, t: float, c_z: float,
                        c_zdot: float) -> FloatArray:
        exc = self.excitation(t)
        vals, xn = self._blocks(z, zdot, exc, c_z, c_zdot)
        mat = np.zeros((self.size, self.size))
        mat[self._rows, self._cols] = vals
        if self.dead and c_z:
            dtl = dead_tip_load(self.disc, xn, exc.ua, self.loads)
            dcx, dct = dead_load_columns(self.disc, dtl)
            mat[self.n_x:, :self.n_x] = -c_z * dcx
            mat[self.n_x:, self.n_x:] = c_z * (np.eye(6) - dct)
        self._add_correction(mat, c_z)
        return mat

    def _add_correction(self, mat: FloatArray, c_z: float) -> None:
        if self.correction is not None and c_z:
            mat[: self.n_x, : self.n_x] -= c_z * self.correction.gain

    def scale(self, z: FloatArray) -> FloatArray:
        """Per-group magnitudes (F, M, V, Ω), each at least _CROSS times its partner group
        converted by the span (M ≥ _CROSS F L, F ≥ _CROSS M / L, likewise V and Ω): round-off
        in one group shows up in the other, and the step test must not chase it."""
        mags = np.maximum.reduceat(np.abs(z[self._group_order]),
                                   np.minimum(self._group_starts, z.size - 1))
        mags[~self._group_present] = 0.0
        span = float(self.disc.s[-1])
        cross = _CROSS * np.array([mags[1] / span, mags[0] * span, mags[3] * span,
                                   mags[2] / span])
        out: FloatArray = np.maximum(np.maximum(mags, cross), _SCALE_FLOOR)[self._group]
        return out

    def rate_solver(self, z: FloatArray, t: float) -> RateSolver:
        """The :class:`RateSolver` of ∂R/∂ż (algebraic rows: ∂R/∂z) at (z, t)."""
        return RateSolver(self.rate_matrix(z, t), self.state_matrix(z, np.zeros(self.size), t))

    def initial_rate(self, z: FloatArray, t: float) -> FloatArray:
        """ż from R(z, ż, t) = 0 (R is linear in ż); algebraic rows differentiated in time
        with the inputs held (their explicit time dependence at t is neglected)."""
        r0 = self.residual(z, np.zeros(self.size), t)
        return self.rate_solver(z, t).solve(-r0)

    def input_terms(self, w: FloatArray | None, ua_dot: FloatArray) -> FloatArray:
        """(size,) the part of R that the held inputs add: ``w/Δl`` on f1, f2 and
        ``−AMⁿ u̇a`` on f3, f4 (Eq. 15 with Eq. 17)."""
        f = np.zeros((self.disc.n_elements, 12))
        if w is not None:
            f[:, 0:6] = w * self.inv_dl[:, None]
        if self.act.shape[2]:
            f[:, 6:12] = -(self.act @ ua_dot)
        out = np.zeros(self.size)
        out[: self.n_x] = f.reshape(-1)
        return out

    def consistent_tip(self, x: FloatArray, t: float) -> FloatArray:
        """(6,) tip values c with c = Cᴺ(x, c) (P_b, Q_b) (Newton on the 6 equations)."""
        exc = self.excitation(t)
        tip = np.zeros(6)
        n = self.disc.n_elements
        for _ in range(50):
            xn = self.nodal(np.concatenate([x, tip]), exc.root)
            dtl = dead_tip_load(self.disc, xn, exc.ua, self.loads)
            _, dct = dead_load_columns(self.disc, dtl)
            step = np.linalg.solve(np.eye(6) - dct, dtl.c - tip)
            tip = tip + step
            if np.abs(step).max() <= 1e-14 * max(1.0, np.abs(tip).max()):
                break
        del n
        return tip


def _rodrigues(phi: FloatArray) -> FloatArray:
    """(N, 3, 3) exp(φ̃) for real (N, 3) φ (lean :func:`so3.expm_so3` for the residual)."""
    t2 = np.einsum("ni,ni->n", phi, phi)
    small = t2 < 1e-8
    t = np.sqrt(np.where(small, 1.0, t2))
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / np.where(small, 1.0, t2))
    k = np.zeros((phi.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    out: FloatArray = np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)
    return out


# --------------------------------------------------------------------------- energy


def energy(disc: Discretization, xn: FloatArray,
           reference: FloatArray | None = None) -> tuple[float, float]:
    """Kinetic and strain energy (J) of nodal values ``xn`` (N+1, 12).

    ``T = ½ Σ Δl v̄ᵀ [[μΔ, −μξ̃], [μξ̃, I]] v̄`` (Eq. 11), ``U = ½ Σ Δl σ̄ᵀ [[R, S], [Sᵀ, T]] σ̄``
    (Eq. 10, elastic strain energy), barred element values (Eq. 16), as in the modal energy
    norm of :mod:`blade_model.modal`. With ``reference`` (a steady state's nodal values) the
    energy of the deviation ``xn − reference`` (the free-vibration energy).
    """
    d = xn if reference is None else xn - reference
    bar = 0.5 * (d[1:] + d[:-1])
    sig, vel = bar[:, 0:6], bar[:, 6:12]
    u = 0.5 * float(np.einsum("n,ni,nij,nj->", disc.dl, sig, disc.flexibility, sig))
    t = 0.5 * float(np.einsum("n,ni,nij,nj->", disc.dl, vel, disc.mass, vel))
    return t, u


def deformed_line(disc: Discretization, xn: FloatArray,
                  ua: FloatArray | None = None) -> ReferenceLine:
    """Displacement and rotation along the span (Eqs. 4-5) of nodal values ``xn``."""
    st = element_state(disc, xn, np.zeros(disc.n_actuators) if ua is None else ua)
    return reference_line(disc.s, disc.dl, np.asarray(st.gamma), np.asarray(st.kappa))


def angular_momentum(disc: Discretization, xn: FloatArray,
                     ua: FloatArray | None = None) -> FloatArray:
    """(3,) angular momentum about the root, b frame: ``Σ Δl (r × Cᵀ P̄ + Cᵀ H̄)``.

    Midpoint rule per element: r and C at the element centre from Eqs. (4)-(5).
    """
    ua_ = np.zeros(disc.n_actuators) if ua is None else ua
    st = element_state(disc, xn, ua_)
    kap = np.asarray(st.kappa)
    line = reference_line(disc.s, disc.dl, np.asarray(st.gamma), kap)
    c_mid = expm_so3(-0.5 * kap * disc.dl[:, None]) @ line.rotation[:-1]
    r_mid = 0.5 * (line.position[1:] + line.position[:-1])
    p_b = np.einsum("nji,nj->ni", c_mid, np.asarray(st.P))
    h_b = np.einsum("nji,nj->ni", c_mid, np.asarray(st.H))
    return np.asarray(np.sum(disc.dl[:, None] * (np.cross(r_mid, p_b) + h_b), axis=0))


def jacobi_integral(disc: Discretization, xn: FloatArray, motion: Motion,
                    ua: FloatArray | None = None) -> float:
    """``T + U − ω·h`` (J): the conserved energy of a blade whose root spins at constant ω
    about a fixed axis through the root (v = 0).

    With the root driven, kinetic + strain energy alone is not conserved: the drive does the
    work ``ω · dh/dt``. (Recovered positions make it conserved only to the spatial
    discretization's accuracy.)
    """
    t, u = energy(disc, xn)
    return t + u - float(motion.angular_velocity @ angular_momentum(disc, xn, ua))


# --------------------------------------------------------------------------- plants


class NonlinearPlant:
    """The nonlinear blade stepped at a fixed Δt with zero-order-hold inputs (sim node API).

    Per :meth:`step`, u̇a and w are constant over [t, t + Δt) and ua is integrated
    (ua(t + τ) = ua(t) + τ u̇a); root motion constant (``motion``) or ``root_motion(t)``
    returning (root values (6,), their rates (6,)).

    Args:
        disc: the discretization (with its actuation matrices).
        motion: root motion (b frame).
        dt: step (s).
        initial: starting state (default: the steady state for ``motion``, ``ua0`` and no
            tip load, so a given tip load is applied suddenly at t0).
        ua0: initial actuator voltages (n_act,).
        tip_force, tip_moment: dead tip loads (b frame), applied from t0.
        damping: structural damping; rho_inf: ρ∞; tol, reuse_jacobian, solver, correction:
            see :class:`GeneralizedAlpha` and :class:`BladeProblem`.
    """

    def __init__(self, disc: Discretization, motion: Motion, dt: float, *,
                 initial: SteadyState | None = None, ua0: FloatArray | None = None,
                 tip_force: FloatArray | None = None, tip_moment: FloatArray | None = None,
                 damping: StructuralDamping = NONE, rho_inf: float = 0.5,
                 root_motion: Callable[[float], tuple[FloatArray, FloatArray]] | None = None,
                 tol: float = 1e-10, reuse_jacobian: bool = True, solver: str = "auto",
                 t0: float = 0.0, correction: LinearCorrection | None = None) -> None:
        na = disc.n_actuators
        self.disc = disc
        self.motion = motion
        ua = np.zeros(na) if ua0 is None else np.asarray(ua0, dtype=float).reshape(na)
        if initial is None:
            initial = solve_steady(disc, motion, Loads(ua=ua))
        self.steady = initial
        self._ua0 = ua.copy()
        self._t_k = t0
        self._ua_dot = np.zeros(na)
        self._w: FloatArray | None = None
        self._root_motion = root_motion
        self._root = root_values(motion)
        if damping.mass_coefficient > 0:
            damping = damping.with_reference(initial.nodal)
        self.problem = BladeProblem(disc, self._excitation, tip_force=tip_force,
                                    tip_moment=tip_moment, damping=damping, solver=solver,
                                    correction=correction)
        x0 = np.asarray(initial.x, dtype=float)
        z0 = np.concatenate([x0, self.problem.consistent_tip(x0, t0)]) if self.problem.dead \
            else x0
        self.integrator = GeneralizedAlpha(self.problem, dt, z0, rho_inf=rho_inf, t0=t0,
                                           tol=tol, reuse_jacobian=reuse_jacobian)
        self._rates: RateSolver | None = None
        self._rates_at = -1

    def _excitation(self, t: float) -> Excitation:
        tau = t - self._t_k
        if self._root_motion is None:
            root, root_dot = self._root, np.zeros(6)
        else:
            root, root_dot = self._root_motion(t)
        return Excitation(self._w, self._ua0 + tau * self._ua_dot, self._ua_dot, root, root_dot)

    @property
    def dt(self) -> float:
        return self.integrator.dt

    @property
    def t(self) -> float:
        return self.integrator.t

    @property
    def x(self) -> FloatArray:
        """(12N,) unknowns."""
        return self.integrator.z[: self.disc.n_unknowns]

    @property
    def ua(self) -> FloatArray:
        return self._ua0 + (self.t - self._t_k) * self._ua_dot

    @property
    def nodal(self) -> FloatArray:
        """(N+1, 12) nodal (F̂, M̂, V̂, Ω̂), B frame."""
        z = self.integrator.z
        return self.problem.nodal(z, self._excitation(self.t).root)

    def energy(self, reference: FloatArray | None = None) -> float:
        """Kinetic + strain energy (J), of the deviation from ``reference`` if given."""
        t, u = energy(self.disc, self.nodal, reference)
        return t + u

    def step(self, ua_dot: FloatArray | None = None, w: FloatArray | None = None) -> StepReport:
        """Advance one Δt with u̇a (n_act,) and w (N, 6) held over the step."""
        na = self.disc.n_actuators
        new_uad = np.zeros(na) if ua_dot is None else np.asarray(ua_dot, dtype=float)
        new_w = None if w is None else np.asarray(w, dtype=float)
        before = self.problem.input_terms(self._w, self._ua_dot)
        self._ua0 = self.ua
        self._t_k = self.t
        self._ua_dot, self._w = new_uad, new_w
        jump = self.problem.input_terms(new_w, new_uad) - before
        if np.any(jump):
            # the inputs jump at t: so do the rates (R is linear in ż): restart the rate
            # history from the consistent ż(t⁺), else the step is only first-order accurate
            integ = self.integrator
            if self._rates is None or self._rates_at != integ.factorizations:
                self._rates = self.problem.rate_solver(integ.z, self.t)
                self._rates_at = integ.factorizations
            integ.restart_rate(integ.zdot - self._rates.solve(jump))
        return self.integrator.step()


@dataclasses.dataclass(frozen=True)
class DiscreteStateSpace:
    """``s_{k+1} = Ad s_k + Bd u_k``, ``y_k = C s_k``: exact ZOH of a continuous system."""

    Ad: FloatArray
    Bd: FloatArray
    C: FloatArray
    dt: float


def zoh(system: StateSpace, dt: float) -> DiscreteStateSpace:
    """Exact zero-order-hold discretization of ``ẋ = A x + B u`` (Eq. 19 or Eq. 20).

    ``expm([[A, B], [0, 0]] Δt) = [[Ad, Bd], [0, I]]`` (scipy.linalg.expm, scaling and
    squaring). For the modal form (Eq. 20) the 2×2 blocks make this cheap; for the full
    Eq. (19) the stiff extension/shear modes make ‖A Δt‖ large, which expm handles by more
    squarings (accuracy checked against the eigen-decomposition in the tests).
    """
    from .control import zoh as zoh_matrices  # the one implementation (lazy: control is heavy)

    ad, bd = zoh_matrices(system.A, system.B, dt)
    return DiscreteStateSpace(ad, bd, system.C, float(dt))


class LinearPlant:
    """A discrete linear plant stepped like :class:`NonlinearPlant` (ZOH inputs).

    For the Eq. (19) system of :func:`linear_plant` the state is ``[X̂; ua]`` (perturbation
    about the steady state) and the input ``[u̇a; w (6N, element-major)]`` (+ 6 dead tip-load
    perturbation channels when requested).
    """

    def __init__(self, discrete: DiscreteStateSpace, s0: FloatArray | None = None) -> None:
        self.system = discrete
        self.s = np.zeros(discrete.Ad.shape[0]) if s0 is None else np.array(s0, dtype=float)
        self.k = 0

    @property
    def dt(self) -> float:
        return self.system.dt

    @property
    def t(self) -> float:
        return self.k * self.system.dt

    def step(self, u: FloatArray) -> FloatArray:
        """Advance one Δt with input u held; returns the new state."""
        self.s = self.system.Ad @ self.s + self.system.Bd @ u
        self.k += 1
        return self.s

    def output(self) -> FloatArray:
        out: FloatArray = self.system.C @ self.s
        return out


def linear_plant(lin: LinearModel, dt: float, *, damping: StructuralDamping = NONE,
                 tip_load_inputs: bool = False, correction: LinearCorrection | None = None
                 ) -> tuple[LinearPlant, StateSpace]:
    """The exact ZOH plant of the (damped) Eq. (19) model about ``lin.steady``.

    Args:
        lin: linearization (:func:`blade_model.linear.linearize`).
        dt: sample time (s).
        damping: structural damping (only J_Ẋ changes, :func:`damping.damped_linear_model`).
        tip_load_inputs: append 6 inputs: a dead tip force/moment perturbation (b frame),
            entering as ``δ(F̂ᴺ, M̂ᴺ) = Cᴺ δ(P_b, Q_b)`` through ∂f/∂(tip values).
        correction: the nonlinear plant's constant linear term (:class:`LinearCorrection`),
            linearized the same way (``J_X → J_X − G``).

    Returns:
        The plant and the continuous system it discretizes.
    """
    from .damping import damped_linear_model

    lin_d = damped_linear_model(lin, damping)
    system = lin_d.state_space()
    if correction is not None:
        a = system.A.copy()
        a[: lin.n_x, : lin.n_x] += sla.solve(lin_d.JXdot.toarray(), correction.gain)
        system = StateSpace(a, system.B, system.C)
    if tip_load_inputs:
        ss = lin.steady
        c_tip = ss.reference_line().rotation[-1]
        rot = np.zeros((6, 6))
        rot[0:3, 0:3] = c_tip
        rot[3:6, 3:6] = c_tip
        jac = ss.jacobians()
        b_tip = -sla.solve(lin_d.JXdot.toarray(), jac.tip @ rot)
        extra = np.zeros((system.n_states, 6))
        extra[: lin.n_x] = b_tip
        system = StateSpace(system.A, np.hstack([system.B, extra]), system.C)
    return LinearPlant(zoh(system, dt)), system


# --------------------------------------------------------------------------- driver


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated run, samples k = 0..n at t = t0 + k·dt.

    Attributes:
        t: (n+1,) times (s).
        x: (n+1, 12N) unknowns (nonlinear) or states (linear plant).
        energy: (n+1,) kinetic + strain energy (J) (of the deviation from the steady state
            for the linear plant).
        iterations: (n,) Newton iterations per step (zeros for the linear plant).
        factorizations: total Newton-matrix factorizations.
        wall_time_s: wall-clock time of the stepping loop.
    """

    t: FloatArray
    x: FloatArray
    energy: FloatArray
    iterations: NDArray[np.int64]
    factorizations: int
    wall_time_s: float


InputFn = Callable[[int, float], tuple[FloatArray | None, FloatArray | None]]


def simulate(plant: NonlinearPlant, steps: int, inputs: InputFn | None = None, *,
             record_every: int = 1, progress: Callable[[int, int, float], None] | None = None,
             energy_reference: FloatArray | None = None) -> Trajectory:
    """Step ``plant`` ``steps`` times; ``inputs(k, t) -> (ua_dot, w)`` for step k.

    Args:
        plant: the nonlinear plant.
        steps: number of steps.
        inputs: per-step ZOH inputs (default none).
        record_every: keep every k-th sample (the last one always).
        progress: called as ``progress(k, steps, wall_seconds)`` after each step.
        energy_reference: nodal values the energy is measured from (default absolute).
    """
    ts = [plant.t]
    xs = [plant.x.copy()]
    es = [plant.energy(energy_reference)]
    iters = np.zeros(steps, dtype=np.int64)
    facts = 0
    start = time.perf_counter()
    for k in range(steps):
        ua_dot, w = (None, None) if inputs is None else inputs(k, plant.t)
        rep = plant.step(ua_dot, w)
        iters[k] = rep.iterations
        facts += rep.factorizations
        if (k + 1) % record_every == 0 or k + 1 == steps:
            ts.append(plant.t)
            xs.append(plant.x.copy())
            es.append(plant.energy(energy_reference))
        if progress is not None:
            progress(k + 1, steps, time.perf_counter() - start)
    wall = time.perf_counter() - start
    return Trajectory(np.asarray(ts), np.asarray(xs), np.asarray(es), iters, facts, wall)


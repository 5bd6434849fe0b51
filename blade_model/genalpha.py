"""Generalized-α time integration of first-order implicit systems (Jansen, Whiting & Hulbert 2000).

The paper stops at the linearized model (Eq. 19) and notes that simulating the nonlinear
equations needs an energy-decaying algorithm; this is that algorithm, written for any
first-order implicit system (a :class:`Problem`). :mod:`blade_model.nonlinear` poses the
semi-discrete Eq. (15) as one; :class:`LinearProblem` is a constant-matrix test bed.

Scheme, per step:

    ż_{n+αm} = ż_n + αm (ż_{n+1} − ż_n),     z_{n+αf} = z_n + αf (z_{n+1} − z_n),
    z_{n+1} = z_n + Δt ż_n + γ Δt (ż_{n+1} − ż_n),
    R(z_{n+αf}, ż_{n+αm}, t_n + αf Δt) = 0,

    αm = ½ (3 − ρ∞)/(1 + ρ∞),   αf = 1/(1 + ρ∞),   γ = ½ + αm − αf.

It is second-order accurate and A-stable for ρ∞ ∈ [0, 1]; ρ∞ is the spectral radius of the
step map for ωΔt → ∞ (both roots tend to −ρ∞), so ρ∞ < 1 damps the unresolved
extension/shear modes (10⁵-10⁸ rad/s) while the resolved ones keep their amplitude to third
order in ωΔt; ρ∞ = 1 is the trapezoidal rule (no dissipation). The residual form needs no
inverse of J_Ẋ = ∂R/∂ż, so a singular mass/compliance matrix (rigid directions, the
dead-load rows) is fine: such rows are algebraic equations enforced at t_{n+αf}.

Newton: unknown z_{n+1}; ``∂R/∂z_{n+1} = αf (J_X + αm/(αf γ Δt) J_Ẋ)`` with J_X = ∂R/∂z,
factored by the problem (:meth:`Problem.factor`): dense LU (:class:`DenseLU`), banded LU
(:class:`BandedLU`, LAPACK gbtrf) or sparse LU (:class:`SparseLU`, SuperLU). The
factorization is reused across steps while the contraction rate of the simplified Newton
iteration stays below ``theta_refactor`` (measured in ``bench/bench_timeint.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.linalg import lapack

from .errors import ConvergenceError

FloatArray = NDArray[np.float64]

__all__ = [
    "AlphaParameters",
    "BandedLU",
    "DenseLU",
    "Factorization",
    "GeneralizedAlpha",
    "LinearProblem",
    "Problem",
    "RateSolver",
    "SparseLU",
    "StepReport",
]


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
        """α_m = (3 − ρ∞) / (2 (1 + ρ∞))."""
        return 0.5 * (3.0 - self.rho_inf) / (1.0 + self.rho_inf)

    @property
    def alpha_f(self) -> float:
        """α_f = 1 / (1 + ρ∞)."""
        return 1.0 / (1.0 + self.rho_inf)

    @property
    def gamma(self) -> float:
        """Gamma γ = 1/2 + α_m − α_f (second-order accuracy)."""
        return 0.5 + self.alpha_m - self.alpha_f


class Factorization(Protocol):
    """A factorized Newton matrix."""

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solution x of ``A x = rhs`` for the factorized A."""
        ...


class Problem(Protocol):
    """A first-order implicit system R(z, ż, t) = 0 for :class:`GeneralizedAlpha`."""

    @property
    def size(self) -> int:
        """Number of unknowns of z."""
        ...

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


class DenseLU:
    """Dense LU factorization of a Newton matrix (LAPACK getrf)."""

    def __init__(self, mat: FloatArray) -> None:
        self.lu, self.piv, info = lapack.dgetrf(mat)
        if info != 0:
            msg = f"singular Newton matrix (dgetrf info {info})"
            raise np.linalg.LinAlgError(msg)

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solution x of ``A x = rhs`` (LAPACK getrs)."""
        out, _ = lapack.dgetrs(self.lu, self.piv, rhs)
        return np.asarray(out)


class BandedLU:
    """Banded LU factorization (LAPACK gbtrf) of a Newton matrix in LAPACK band storage
    ``ab`` (2 kl + ku + 1 rows) with kl sub- and ku superdiagonals."""

    def __init__(self, ab: FloatArray, kl: int, ku: int) -> None:
        self.kl, self.ku = kl, ku
        self.lu, self.piv, info = lapack.dgbtrf(ab, kl, ku)
        if info != 0:
            msg = f"singular Newton matrix (dgbtrf info {info})"
            raise np.linalg.LinAlgError(msg)

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solution x of ``A x = rhs`` (LAPACK gbtrs)."""
        out, _ = lapack.dgbtrs(self.lu, self.kl, self.ku, rhs, self.piv)
        return np.asarray(out)


class SparseLU:
    """Sparse LU factorization (SuperLU) of a Newton matrix."""

    def __init__(self, mat: sp.csc_matrix) -> None:
        try:
            self.lu = spla.splu(mat)
        except RuntimeError as exc:
            msg = f"singular Newton matrix ({exc})"
            raise np.linalg.LinAlgError(msg) from None

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solution x of ``A x = rhs`` (SuperLU)."""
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
        """Number of unknowns n."""
        return int(self.A.shape[0])

    def residual(self, z: FloatArray, zdot: FloatArray, t: float) -> FloatArray:
        """R = E ż + A z − b(t), (n,)."""
        r: FloatArray = self.E @ zdot + self.A @ z
        if self.forcing is not None:
            r = r - self.forcing(t)
        return r

    def factor(self, z: FloatArray, zdot: FloatArray, t: float, c_z: float,
               c_zdot: float) -> Factorization:
        """Dense LU of ``c_z A + c_zdot E``."""
        del z, zdot, t
        return DenseLU(c_z * self.A + c_zdot * self.E)

    def scale(self, z: FloatArray) -> FloatArray:
        """(n,) the largest |z| (at least 1e-300) for every unknown."""
        return np.full(z.shape, max(float(np.abs(z).max(initial=0.0)), 1e-300))

    def initial_rate(self, z: FloatArray, t: float) -> FloatArray:
        """A consistent ż at (z, t) (see :class:`RateSolver`)."""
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
        """The rate ż with ``E ż = rhs`` on the differential rows and ``A ż = 0`` on the algebraic
        ones (minimum norm if the matrix is singular)."""
        b = np.array(rhs, dtype=float)
        b[self.algebraic] = 0.0
        if self._lu is not None:
            out, _ = lapack.dgetrs(self._lu[0], self._lu[1], b)
            return np.asarray(out)
        assert self._pinv is not None
        return np.asarray(self._pinv @ b)


"""The nonlinear blade in time: Eq. (15) of all elements as an implicit system, and its stepper.

The semi-discrete equations (Eq. 15, all elements, actuation by Eq. 17) form the
first-order implicit system

    R(z, ż, t) = J_Ẋ(z) ż + h(z, w(t), ua(t), u̇a(t), root(t)) = 0,        z = x (12N,)

(J_Ẋ is the mass/compliance matrix, constant without structural damping); with a dead tip
load the six tip values join the unknowns, ``z = [x; (F̂ᴺ, M̂ᴺ)]`` (12N + 6,), with the six
algebraic equations ``(F̂ᴺ, M̂ᴺ) − Cᴺ(x) (P_b, Q_b) = 0`` (Cᴺ from Eq. 5, see
:mod:`blade_model.steady`). :class:`BladeProblem` poses it for the generalized-α scheme of
:mod:`blade_model.genalpha`; its Newton matrix comes from the core's analytic element
Jacobians (:func:`blade_model.fe.element_jacobians`), assembled dense (small N), banded
(LAPACK gbtrf) or sparse (SuperLU, with a dead tip load).

Inputs are evaluated at t_{n+αf}: element loads w (N, 6), actuator voltages ua and rates u̇a
(n_act,), root values (V̂⁰, Ω̂⁰) (Eqs. 6-7) and their rates. :class:`NonlinearStepper`
holds inputs as the sim loop applies them, zero-order hold over each step: w and u̇a
constant, ua integrated (linear). A held input that jumps at t_n makes ż jump too (R is
linear in ż), so the stepper restarts the rate history there, ``ż_n ← ż_n − J_Ẋ⁻¹ ΔR_input``;
without that a scheme that carries ż across the jump is only first-order accurate.

Damping, and how the nonlinear and the linear plant relate: either the physical
Kelvin-Voigt model of :mod:`blade_model.damping` (ζs on chosen modes, ζ rising with
frequency; the raw Eq. 15 model, which it out-damps), or modal damping through
:class:`LinearCorrection` with ζs — the full-order linear plant of the sim loop exactly, at
the linearization (tested). Without either, Eq. (15) as discretized gains energy unless the
numerical dissipation is strong enough (:mod:`blade_model.energy`).

Use from the sim loop (one control period Δt): ``stepper = NonlinearStepper(disc, motion,
dt, damping=...)``, then per period ``stepper.step(ua_dot, w)``; state ``stepper.x``
(12N,), ``stepper.ua``, ``stepper.nodal``. The linear counterpart (Eqs. 19-20, exact ZOH)
is :mod:`blade_model.discrete`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .blade import Motion
from .damping import (
    NONE,
    StructuralDamping,
    element_blocks_rate,
    element_blocks_state,
    mass_blocks,
)
from .energy import energy
from .fe import Discretization, element_jacobians, element_state
from .genalpha import (
    BandedLU,
    DenseLU,
    Factorization,
    GeneralizedAlpha,
    RateSolver,
    SparseLU,
    StepReport,
)
from .linear import LinearModel
from .so3 import expm_so3
from .steady import Loads, SteadyState, dead_load_columns, dead_tip_load, root_values, solve_steady

FloatArray = NDArray[np.float64]

__all__ = [
    "BladeProblem",
    "Excitation",
    "ExcitationFn",
    "LinearCorrection",
    "NonlinearStepper",
    "constant_excitation",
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
    (why: :mod:`blade_model.energy`). The term is dense (12N × 12N); it enters the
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
        """The pole correction (Section 3.2) of ``lin``: poles at ζs, about its steady state."""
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
        kernels: evaluate the residual and the Newton matrix's element blocks with the
            compiled kernels of :mod:`blade_model.kernels` (default); False: the numpy
            reference (:meth:`element_residual`, ``_dead_tip_values``), equal to round-off.
    """

    def __init__(self, disc: Discretization, excitation: ExcitationFn, *,
                 tip_force: FloatArray | None = None, tip_moment: FloatArray | None = None,
                 damping: StructuralDamping = NONE, solver: str = "auto",
                 correction: LinearCorrection | None = None, kernels: bool = True) -> None:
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
        self.kernels = kernels
        if kernels:
            self._init_kernels()

    def _init_kernels(self) -> None:
        """The kernels' operands, float64 and C-contiguous (one compiled signature each)."""
        from . import kernels as kern  # lazy: numba loads only for the nonlinear plant

        def c64(a: FloatArray) -> FloatArray:
            return np.ascontiguousarray(a, dtype=np.float64)

        n = self.disc.n_elements
        self._kern = kern
        self._k_index = np.ascontiguousarray(self.index, dtype=np.intp)
        self._k_dl = c64(self.disc.dl)
        self._k_inv_dl = c64(self.inv_dl)
        self._k_flex = c64(self.flex)
        self._k_mass = c64(self.mass)
        self._k_act = c64(self.act)
        self._k_mom_ref = c64(self._mom_ref)
        self._k_tip_force = c64(self.loads.tip_force)
        self._k_tip_moment = c64(self.loads.tip_moment)
        self._k_zero_w = np.zeros((n, 6))
        self._k_xn = np.empty((n + 1, 12))
        self._k_xd = np.empty((n + 1, 12))

    @property
    def size(self) -> int:
        """Number of unknowns: 12N, + 6 tip values with a dead tip load."""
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
        """R (size,): Eq. (15) of every element (with the correction term), the dead tip rows."""
        exc = self.excitation(t)
        if self.kernels:
            return self._residual_kernel(z, zdot, exc)
        xn = self.nodal(z, exc.root)
        xd = self.nodal(zdot, exc.root_dot, np.zeros(6))
        f = self.element_residual(xn, xd, exc).reshape(-1)
        if self.correction is not None:
            f -= self.correction.gain @ (z[: self.n_x] - self.correction.reference)
        if not self.dead:
            return f
        return np.concatenate([f, z[self.n_x:] - self._dead_tip_values(xn, exc.ua)])

    def _residual_kernel(self, z: FloatArray, zdot: FloatArray, exc: Excitation) -> FloatArray:
        """:meth:`residual` by :func:`blade_model.kernels.problem_residual`."""
        c64 = np.ascontiguousarray
        out = np.empty(self.size)
        w = self._k_zero_w if exc.w is None else c64(exc.w, dtype=np.float64)
        self._kern.problem_residual(
            c64(z, dtype=np.float64), c64(zdot, dtype=np.float64), self._k_index, self.n_x,
            self.dead, c64(exc.root, dtype=np.float64), c64(exc.root_dot, dtype=np.float64),
            c64(exc.ua, dtype=np.float64), c64(exc.ua_dot, dtype=np.float64), w, self._k_dl,
            self._k_inv_dl, self._k_flex, self._k_mass, self._k_act,
            float(self.damping.time_constant), float(self._alpha), self._k_mom_ref,
            self._k_tip_force, self._k_tip_moment, self._k_xn, self._k_xd, out)
        if self.correction is not None:
            out[: self.n_x] -= self.correction.gain @ (z[: self.n_x] - self.correction.reference)
        return out

    def _dead_tip_values(self, xn: FloatArray, ua: FloatArray) -> FloatArray:
        """(6,) ``Cᴺ (P_b, Q_b)`` with Cᴺ from Eq. (5) (as steady.dead_tip_load, without
        the sensitivities)."""
        sig = 0.5 * (xn[1:, 0:6] + xn[:-1, 0:6])
        kap = np.matmul(self.flex[:, 3:6, :], sig[..., None])[..., 0]
        if self.act.shape[2]:
            kap = kap + self.act[:, 3:6, :] @ ua
        steps = expm_so3(-kap * self.disc.dl[:, None])
        c_tip = steps[0]
        for k in range(1, steps.shape[0]):
            c_tip = steps[k] @ c_tip
        return np.concatenate([c_tip @ self.loads.tip_force, c_tip @ self.loads.tip_moment])

    # ---- Jacobian
    def _blocks(self, z: FloatArray, zdot: FloatArray, exc: Excitation, c_z: float,
                c_zdot: float) -> tuple[FloatArray, FloatArray]:
        disc = self.disc
        xn = self.nodal(z, exc.root)
        mu = self.damping.time_constant
        if self.kernels:
            xd = self.nodal(zdot, exc.root_dot, np.zeros(6)) if mu > 0 else xn
            out = np.empty((disc.n_elements, 12, 24))
            self._kern.element_blocks(
                xn, xd, np.ascontiguousarray(exc.ua, dtype=np.float64), self._k_inv_dl,
                self._k_flex, self._k_mass, self._k_act, float(mu), float(self._alpha),
                float(c_z), float(c_zdot), out)
            return out[self._keep], xn
        ej = element_jacobians(disc, xn, exc.ua)
        eye = np.eye(12)[None] * self.inv_dl[:, None, None]
        half = 0.5 * ej.bar
        hm = -0.5 * self.emass
        left = c_z * (half - eye) + c_zdot * hm
        right = c_z * (half + eye) + c_zdot * hm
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
        """Factorization of ``c_z ∂R/∂z + c_zdot ∂R/∂ż`` (dense, banded or sparse: ``solver``)."""
        exc = self.excitation(t)
        vals, xn = self._blocks(z, zdot, exc, c_z, c_zdot)
        size = self.size
        if self.solver == "banded":
            kl, ku = self._kl, self._ku
            ab = np.zeros((2 * kl + ku + 1, size))
            ab[kl + ku + self._rows - self._cols, self._cols] = vals
            return BandedLU(ab, kl, ku)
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
            return DenseLU(mat)
        all_r = np.concatenate([rows, *(e[0] for e in extra)])
        all_c = np.concatenate([cols, *(e[1] for e in extra)])
        all_v = np.concatenate([vals, *(e[2] for e in extra)])
        return SparseLU(sp.csc_matrix((all_v, (all_r, all_c)), shape=(size, size)))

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


# --------------------------------------------------------------------------- the stepper


class NonlinearStepper:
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
        damping: structural damping; rho_inf: ρ∞; tol, reuse_jacobian, solver, correction,
            kernels: see :class:`GeneralizedAlpha` and :class:`BladeProblem`.
    """

    def __init__(self, disc: Discretization, motion: Motion, dt: float, *,
                 initial: SteadyState | None = None, ua0: FloatArray | None = None,
                 tip_force: FloatArray | None = None, tip_moment: FloatArray | None = None,
                 damping: StructuralDamping = NONE, rho_inf: float = 0.5,
                 root_motion: Callable[[float], tuple[FloatArray, FloatArray]] | None = None,
                 tol: float = 1e-10, reuse_jacobian: bool = True, solver: str = "auto",
                 t0: float = 0.0, correction: LinearCorrection | None = None,
                 kernels: bool = True) -> None:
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
                                    correction=correction, kernels=kernels)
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
        """Time step (s)."""
        return self.integrator.dt

    @property
    def t(self) -> float:
        """Time of the current state (s)."""
        return self.integrator.t

    @property
    def x(self) -> FloatArray:
        """(12N,) unknowns."""
        return self.integrator.z[: self.disc.n_unknowns]

    @property
    def ua(self) -> FloatArray:
        """(n_act,) actuator voltages now (V), ramped at u̇a within the step."""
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

"""Steady state by Newton-Raphson (paper Section 2.2.2), with continuation.

The steady equations are Eq. (15) with all time derivatives zero, for a given root motion
(v, ω), element loads w, actuator voltages ua and optional *dead* tip loads (fixed in the
b frame). A dead tip load enters the intrinsic equations through the tip boundary values
``(F̂ᴺ, M̂ᴺ) = Cᴺ (P_b, Q_b)``, where the tip rotation Cᴺ follows from the curvatures (Eq. 5);
those six tip values are then extra unknowns with six extra equations, solved together.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .blade import Motion
from .errors import ConvergenceError
from .fe import (
    Discretization,
    ElementState,
    Jacobians,
    assemble_jacobians,
    element_residual,
    element_state,
    nodal_values,
    unknowns_from_nodal,
)
from .kinematics import ReferenceLine, reference_line, tip_rotation_and_sensitivity

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

DENSE_LIMIT = 48  # elements; below this dense LU beats sparse LU (measured in bench_core)
# Absolute floors (SI) under the relative step test, per variable group F, M, V, Ω.
_STEP_FLOOR = np.array([1e-9, 1e-9, 1e-12, 1e-12])


@dataclasses.dataclass(frozen=True)
class Loads:
    """Static loads and actuation of an operating point.

    Attributes:
        w: (N, 6) element resultant forces/moments, B frame (follower), or None.
        ua: (n_act,) actuator voltages, or None.
        tip_force: (3,) dead tip force, b frame (N).
        tip_moment: (3,) dead tip moment, b frame (N m).
    """

    w: FloatArray | None = None
    ua: FloatArray | None = None
    tip_force: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(3))
    tip_moment: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(3))

    @property
    def has_dead_tip_load(self) -> bool:
        """Whether a dead tip force or moment is set."""
        return bool(np.any(self.tip_force) or np.any(self.tip_moment))

    def scaled(self, lam: float) -> Loads:
        """The loads times ``lam`` (a load-continuation step)."""
        return Loads(
            None if self.w is None else lam * self.w,
            None if self.ua is None else lam * self.ua,
            lam * self.tip_force,
            lam * self.tip_moment,
        )


@dataclasses.dataclass(frozen=True)
class SteadyState:
    """A converged steady solution.

    Attributes:
        disc: the discretization; motion, loads: the operating point.
        x: (12N,) unknowns; tip: (6,) tip (F̂ᴺ, M̂ᴺ), B frame.
        nodal: (N+1, 12) nodal (F̂, M̂, V̂, Ω̂), B frame.
        iterations: total Newton iterations (all continuation steps).
        residual: ∞-norm of the final residual.
        continuation_steps: number of load steps (1 = direct solve).
    """

    disc: Discretization
    motion: Motion
    loads: Loads
    x: FloatArray
    tip: FloatArray
    nodal: FloatArray
    iterations: int
    residual: float
    continuation_steps: int

    @property
    def ua(self) -> FloatArray:
        """(n_act,) actuator voltages of the operating point (V; zeros if none)."""
        return _ua(self.disc, self.loads)

    @property
    def elements(self) -> ElementState:
        """Barred element quantities (forces, strains, momenta) of the steady state."""
        return element_state(self.disc, self.nodal, self.ua)

    def reference_line(self) -> ReferenceLine:
        """Displacement u and rotation C along the span (Eqs. 4-5)."""
        st = self.elements
        return reference_line(self.disc.s, self.disc.dl, np.asarray(st.gamma),
                              np.asarray(st.kappa))

    def jacobians(self) -> Jacobians:
        """Jacobians of the assembled residual at the steady state (Eq. 19)."""
        return assemble_jacobians(self.disc, self.nodal, self.ua)


def _ua(disc: Discretization, loads: Loads) -> FloatArray:
    if loads.ua is None:
        return np.zeros(disc.n_actuators)
    ua = np.asarray(loads.ua, dtype=float)
    if ua.shape != (disc.n_actuators,):
        msg = f"ua must have shape ({disc.n_actuators},), got {ua.shape}"
        raise ValueError(msg)
    return ua


def root_values(motion: Motion) -> FloatArray:
    """(V̂⁰, Ω̂⁰) of the clamped root: Eqs. (6)-(7) with u = 0, C = I, r = 0."""
    return np.concatenate([motion.root_velocity, motion.angular_velocity])


def rigid_guess(disc: Discretization, motion: Motion) -> FloatArray:
    """Unknowns of the undeformed blade moving rigidly: V = v + ω × (s e1), Ω = ω, F = M = 0."""
    xn = np.zeros((disc.n_elements + 1, 12))
    r = np.outer(disc.s, [1.0, 0.0, 0.0])
    xn[:, 6:9] = motion.root_velocity + np.cross(motion.angular_velocity, r)
    xn[:, 9:12] = motion.angular_velocity
    return unknowns_from_nodal(disc, xn)


@dataclasses.dataclass(frozen=True)
class DeadTipLoad:
    """Tip values c = Cᴺ (P_b, Q_b) and their sensitivities, for a dead tip load."""

    c: FloatArray  # (6,)
    d_node: FloatArray  # (N+1, 6, 6): ∂c/∂(F̂ʲ, M̂ʲ)
    d_ua: FloatArray  # (6, n_act)


def dead_tip_load(disc: Discretization, xn: FloatArray, ua: FloatArray,
                  loads: Loads) -> DeadTipLoad:
    """Evaluate the dead-load tip boundary values and their derivatives."""
    st = element_state(disc, xn, ua)
    q, dq = tip_rotation_and_sensitivity(
        disc.dl, np.asarray(st.kappa), np.stack([loads.tip_force, loads.tip_moment])
    )
    dc_dk = dq.reshape(disc.n_elements, 6, 3)  # ∂c/∂κ̄ⁿ
    k_of_sigma = disc.flexibility[:, 3:6, :]  # ∂κ̄ⁿ/∂σ̄ⁿ, (N, 3, 6)
    per_elem = 0.5 * np.einsum("nij,njk->nik", dc_dk, k_of_sigma)  # (N, 6, 6)
    d_node = np.zeros((disc.n_elements + 1, 6, 6))
    d_node[:-1] += per_elem
    d_node[1:] += per_elem
    d_ua = np.einsum("nij,njk->ik", dc_dk, disc.actuation[:, 3:6, :])
    return DeadTipLoad(q.reshape(6), d_node, d_ua)


def dead_load_columns(disc: Discretization, dtl: DeadTipLoad) -> tuple[FloatArray, FloatArray]:
    """∂c/∂x (6, 12N) and ∂c/∂(tip values) (6, 6) from :func:`dead_tip_load`."""
    dcx = np.zeros((6, disc.n_unknowns))
    for j in range(disc.n_elements + 1):
        cols = disc.index[j, 0:6]
        mask = cols >= 0
        dcx[:, cols[mask]] += dtl.d_node[j][:, mask]
    return dcx, dtl.d_node[disc.n_elements]


def _solve(mat: sp.spmatrix, rhs: FloatArray, n_elements: int) -> FloatArray:
    if n_elements < DENSE_LIMIT:
        out: FloatArray = np.linalg.solve(mat.toarray(), rhs)
        return out
    sol: FloatArray = spla.splu(sp.csc_matrix(mat)).solve(rhs)
    return sol


def _step_size(disc: Discretization, dz: FloatArray, z: FloatArray) -> float:
    """Largest Newton correction relative to its variable group's size (F, M, V, Ω)."""
    n = disc.n_unknowns
    dxn = nodal_values(disc, dz[:n], np.zeros(6), np.zeros(6))
    xn = nodal_values(disc, z[:n], np.zeros(6), np.zeros(6))
    worst = 0.0
    for g in range(4):
        scale = max(float(np.abs(xn[:, 3 * g:3 * g + 3]).max()), _STEP_FLOOR[g])
        worst = max(worst, float(np.abs(dxn[:, 3 * g:3 * g + 3]).max()) / scale)
    if dz.shape[0] > n:
        scale = max(float(np.abs(z[n:]).max()), _STEP_FLOOR[0])
        worst = max(worst, float(np.abs(dz[n:]).max()) / scale)
    return worst


def _newton(disc: Discretization, motion: Motion, loads: Loads, x0: FloatArray, tol: float,
            max_iter: int) -> tuple[FloatArray, FloatArray, int, float]:
    """Newton-Raphson on the (possibly extended) steady equations; raises ConvergenceError."""
    n = disc.n_unknowns
    ua = _ua(disc, loads)
    root = root_values(motion)
    dead = loads.has_dead_tip_load
    w = loads.w
    tip = np.zeros(6)
    if dead:
        tip = dead_tip_load(disc, nodal_values(disc, x0, root, tip), ua, loads).c
    z = np.concatenate([x0, tip]) if dead else x0.copy()
    res_norm = np.inf
    for it in range(1, max_iter + 1):
        x = z[:n]
        if dead:
            tip = z[n:]
        xn = nodal_values(disc, x, root, tip)
        f = element_residual(disc, xn, w=w, ua=ua).reshape(-1)
        jac = assemble_jacobians(disc, xn, ua)
        if dead:
            dtl = dead_tip_load(disc, xn, ua, loads)
            dcx, dct = dead_load_columns(disc, dtl)
            f = np.concatenate([f, tip - dtl.c])
            mat = sp.bmat([[jac.X, sp.csc_matrix(jac.tip)],
                           [sp.csc_matrix(-dcx), sp.csc_matrix(np.eye(6) - dct)]], format="csc")
        else:
            mat = jac.X
        res_norm = float(np.abs(f).max())
        if not np.isfinite(res_norm):
            break
        try:
            dz = _solve(mat, -f, disc.n_elements)
        except (np.linalg.LinAlgError, RuntimeError) as exc:
            msg = f"singular steady-state Jacobian ({exc})"
            raise ConvergenceError(msg, it, res_norm) from None
        z = z + dz
        if _step_size(disc, dz, z) < tol:
            x = z[:n]
            tip = z[n:] if dead else tip
            xn = nodal_values(disc, x, root, tip)
            f = element_residual(disc, xn, w=w, ua=ua).reshape(-1)
            res_norm = float(np.abs(f).max())
            return x, tip, it, res_norm
    msg = "steady-state Newton-Raphson did not converge"
    raise ConvergenceError(msg, max_iter, res_norm)


def solve_steady(
    disc: Discretization,
    motion: Motion,
    loads: Loads | None = None,
    *,
    x0: FloatArray | None = None,
    tol: float = 1e-11,
    max_iter: int = 25,
    min_load_step: float = 1e-3,
) -> SteadyState:
    """Steady state for the given root motion and loads (Section 2.2.2).

    Tries a direct Newton solve from ``x0`` (default: the rigidly moving, undeformed blade).
    If that fails, ramps motion and loads together from 0 to 1 (adaptive continuation).

    Raises:
        ConvergenceError: with the iterations and residual reached.
    """
    loads = Loads() if loads is None else loads
    start = rigid_guess(disc, motion) if x0 is None else np.asarray(x0, dtype=float)
    total = 0
    try:
        x, tip, it, res = _newton(disc, motion, loads, start, tol, max_iter)
        total += it
        steps = 1
    except ConvergenceError as first:
        total += first.iterations
        log.info("direct steady solve failed (%s); continuing in load steps", first)
        lam, dlam, steps = 0.0, 0.25, 0
        x = rigid_guess(disc, Motion(0 * motion.angular_velocity, 0 * motion.root_velocity))
        tip = np.zeros(6)
        res = first.residual
        while lam < 1.0:
            trial = min(1.0, lam + dlam)
            mot = Motion(trial * motion.angular_velocity, trial * motion.root_velocity)
            try:
                x_new, tip_new, it, res = _newton(disc, mot, loads.scaled(trial), x, tol,
                                                  max_iter)
            except ConvergenceError as exc:
                total += exc.iterations
                dlam /= 2
                if dlam < min_load_step:
                    msg = (f"steady state: continuation stalled at load factor {lam:.4f} "
                           f"(step {dlam:.1e})")
                    raise ConvergenceError(msg, total, exc.residual) from None
                continue
            total += it
            steps += 1
            lam, x, tip = trial, x_new, tip_new
            dlam *= 1.5
    nodal = nodal_values(disc, x, root_values(motion), tip)
    return SteadyState(disc, motion, loads, x, tip, nodal, total, res, steps)

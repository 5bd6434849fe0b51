"""Linearization about a steady state into the state-space form of Eq. (19).

State ``[X̂; ua]`` (12N + n_act), inputs ``[u̇a; w]`` (n_act + 6N), output ``us``::

    d/dt [X̂; ua] = [[-J_Ẋ⁻¹ J_X, -J_Ẋ⁻¹ J_ua], [0, 0]] [X̂; ua]
                   + [[-J_Ẋ⁻¹ J_u̇a, -J_Ẋ⁻¹ J_w], [I, 0]] [u̇a; w]
    us = [SM  SA] [X̂; ua]

X̂ is the perturbation of the 12N unknowns about the steady state (see :mod:`blade_model.fe`
for their order), w the perturbation of the element loads (N, 6) flattened element-major.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from .steady import SteadyState, dead_load_columns, dead_tip_load

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class StateSpace:
    """A continuous linear system ẋ = A x + B u, y = C x (no feed-through, Eq. 19)."""

    A: FloatArray
    B: FloatArray
    C: FloatArray

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """Jacobians of Eq. (15) at a steady state, with sensors (Eq. 18).

    Attributes:
        steady: the point of linearization.
        JX, JXdot: (12N, 12N) sparse ∂f/∂X̂ and ∂f/∂(dX̂/dt) (dead tip loads eliminated).
        Jw: (12N, 6N) sparse ∂f/∂w.
        Jua, Juadot: (12N, n_act) ∂f/∂ua and ∂f/∂u̇a.
        SM: (n_s, 12N) sensor matrix on X̂; SA: (n_s, n_act) feed-through of ua (Eq. 18).
    """

    steady: SteadyState
    JX: sp.csc_matrix
    JXdot: sp.csc_matrix
    Jw: sp.csc_matrix
    Jua: FloatArray
    Juadot: FloatArray
    SM: FloatArray
    SA: FloatArray

    @property
    def n_x(self) -> int:
        """Number of unknowns, 12N."""
        return int(self.JX.shape[0])

    @property
    def n_actuators(self) -> int:
        """Number of actuator channels."""
        return int(self.Jua.shape[1])

    def input_matrices(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``-J_Ẋ⁻¹ J_ua``, ``-J_Ẋ⁻¹ J_u̇a``, ``-J_Ẋ⁻¹ J_w`` (dense)."""
        lu = sla.lu_factor(self.JXdot.toarray())
        rhs = np.hstack([self.Jua, self.Juadot, self.Jw.toarray()])
        sol = -sla.lu_solve(lu, rhs)
        na = self.n_actuators
        return sol[:, :na], sol[:, na:2 * na], sol[:, 2 * na:]

    def system_matrix(self) -> FloatArray:
        """``-J_Ẋ⁻¹ J_X`` (dense, 12N × 12N)."""
        out: FloatArray = -sla.solve(self.JXdot.toarray(), self.JX.toarray())
        return out

    def state_space(self) -> StateSpace:
        """The full Eq. (19) system (dense)."""
        n, na = self.n_x, self.n_actuators
        b_ua, b_uad, b_w = self.input_matrices()
        a = np.zeros((n + na, n + na))
        a[:n, :n] = self.system_matrix()
        a[:n, n:] = b_ua
        b = np.zeros((n + na, na + b_w.shape[1]))
        b[:n, :na] = b_uad
        b[:n, na:] = b_w
        b[n:, :na] = np.eye(na)
        c = np.hstack([self.SM, self.SA])
        return StateSpace(a, b, c)


def linearize(
    steady: SteadyState,
    SM: FloatArray | None = None,
    SA: FloatArray | None = None,
) -> LinearModel:
    """Linearize Eq. (15) about ``steady`` (Eq. 19).

    A dead tip load makes the tip values depend on the curvatures; that dependence is
    eliminated by the chain rule, adding the load's stiffness to J_X (and to J_Ẋ through
    its rate).
    """
    disc = steady.disc
    jac = steady.jacobians()
    jx, jxd, jua, juad = jac.X, jac.Xdot, jac.ua, jac.ua_dot
    if steady.loads.has_dead_tip_load:
        dtl = dead_tip_load(disc, steady.nodal, steady.ua, steady.loads)
        dcx, dct = dead_load_columns(disc, dtl)
        lu = sla.lu_factor(np.eye(6) - dct)
        g = sla.lu_solve(lu, dcx)  # δ(tip) = G δX̂ + G_u δua
        gu = sla.lu_solve(lu, dtl.d_ua)
        jx = sp.csc_matrix(jx + sp.csc_matrix(jac.tip @ g))
        jxd = sp.csc_matrix(jxd + sp.csc_matrix(jac.tip_dot @ g))
        jua = jua + jac.tip @ gu
        juad = juad + jac.tip_dot @ gu
    n, na = disc.n_unknowns, disc.n_actuators
    sm = np.zeros((0, n)) if SM is None else np.asarray(SM, dtype=float)
    sa = np.zeros((sm.shape[0], na)) if SA is None else np.asarray(SA, dtype=float)
    if sm.shape[1] != n or sa.shape != (sm.shape[0], na):
        msg = f"sensor matrices must be (n_s, {n}) and (n_s, {na}); got {sm.shape}, {sa.shape}"
        raise ValueError(msg)
    return LinearModel(steady, jx, jxd, jac.w, jua, juad, sm, sa)

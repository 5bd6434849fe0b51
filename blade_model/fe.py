"""Finite-element discretization of the intrinsic beam equations (paper Section 2.1.4).

Notation (paper Eqs. 12-16). The beam of span L is cut into N elements; node j = 0..N sits at
``s[j]`` (node 1 of the paper is our index 0). Each node carries the primary variables

    X̂ʲ = (F̂, M̂, V̂, Ω̂)ʲ  (12,)   — Eq. (12), measure numbers in the deformed B frame.

Boundary conditions: the root is clamped to the moving hub, so ``V̂⁰ = v`` and ``Ω̂⁰ = ω``
(Eqs. 6-7 with u = 0, C = I at the root); the tip is free, ``F̂ᴺ = M̂ᴺ = 0`` (or carries a tip
load). That leaves the 12 N unknowns

    x = [F̂⁰, M̂⁰ | X̂¹ | … | X̂ᴺ⁻¹ | V̂ᴺ, Ω̂ᴺ]        (12 N,), node-major,

so the element equations, ordered element-major, give a banded Jacobian (half-bandwidth 18).

Element n (between nodes n and n+1, length Δl) uses the barred quantities
``X̄ = (X̂ⁿ⁺¹ + X̂ⁿ)/2`` (Eq. 16) and ``X' = (X̂ⁿ⁺¹ - X̂ⁿ)/Δl`` (Eq. 13) in Eq. (15):

    f1 = F' + κ̃F + f − Ṗ − Ω̃P
    f2 = M' + κ̃M + (ẽ1 + γ̃)F + m − Ḣ − Ω̃H − ṼP           (Eqs. 1-2)
    f3 = V' + κ̃V + (ẽ1 + γ̃)Ω − γ̇
    f4 = Ω' + κ̃Ω − κ̇                                         (Eqs. 8-9)

with ``(γ, κ) = [[R, S], [Sᵀ, T]] (F, M) + (γa, κa)`` (Eq. 10), ``(γa, κa) = AMⁿ ua`` (Eq. 17)
and ``(P, H) = [[μΔ, −μξ̃], [μξ̃, I]] (V, Ω)`` (Eq. 11).

External loads ``w`` have shape (N, 6): per element n the resultant force (N) and moment (N m)
applied uniformly along the element, B-frame measure numbers (the paper's
``w = {f¹, m¹, …, fᴺ, mᴺ}``, Fig. 3); the distributed loads of Eq. (15) are ``w / Δl``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .blade import Blade, Section
from .so3 import tilde

FloatArray = NDArray[np.float64]
Array = NDArray[Any]

E1 = np.array([1.0, 0.0, 0.0])


@dataclasses.dataclass(frozen=True)
class Discretization:
    """A blade cut into N finite elements, with per-element section data.

    Attributes:
        dl: (N,) element lengths Δl (m).
        s: (N+1,) node positions along the undeformed reference line (m).
        flexibility: (N, 6, 6) ``[[R, S], [Sᵀ, T]]`` per element (Eq. 10).
        mass: (N, 6, 6) ``[[μΔ, −μξ̃], [μξ̃, I]]`` per element (Eq. 11).
        actuation: (N, 6, n_act) actuation matrices AMⁿ, generalized strain per volt (Eq. 17).
        index: (N+1, 12) position of each nodal variable in x, −1 where prescribed.
    """

    dl: FloatArray
    s: FloatArray
    flexibility: FloatArray
    mass: FloatArray
    actuation: FloatArray
    index: NDArray[np.intp]

    @property
    def n_elements(self) -> int:
        """Number of elements N."""
        return int(self.dl.shape[0])

    @property
    def n_unknowns(self) -> int:
        """Number of unknowns, 12N."""
        return 12 * self.n_elements

    @property
    def n_actuators(self) -> int:
        """Number of actuator channels."""
        return int(self.actuation.shape[2])

    @property
    def element_mass(self) -> FloatArray:
        """(N, 12, 12) matrix E with ``f = … − E d(X̄)/dt`` (time-derivative terms of Eq. 15)."""
        n = self.n_elements
        e = np.zeros((n, 12, 12))
        e[:, 0:6, 6:12] = self.mass
        e[:, 6:12, 0:6] = self.flexibility
        return e


def discretize(
    blade: Blade,
    elements: int | None = None,
    actuation: FloatArray | None = None,
    sections: list[Section] | None = None,
) -> Discretization:
    """Cut ``blade`` into equal elements (default ``blade.elements``).

    Args:
        blade: the blade.
        elements: number of elements N (overrides the blade's default).
        actuation: (N, 6, n_act) actuation matrices AMⁿ; none by default.
        sections: optional per-element sections (default: the blade's uniform section).
    """
    n = blade.elements if elements is None else int(elements)
    if n < 1:
        msg = f"need at least one element, got {n}"
        raise ValueError(msg)
    secs = [blade.section] * n if sections is None else sections
    if len(secs) != n:
        msg = f"got {len(secs)} sections for {n} elements"
        raise ValueError(msg)
    dl = np.full(n, blade.span / n)
    s = np.concatenate([[0.0], np.cumsum(dl)])
    flex = np.stack([sec.flexibility for sec in secs])
    mass = np.stack([sec.mass_matrix for sec in secs])
    act = np.zeros((n, 6, 0)) if actuation is None else np.asarray(actuation, dtype=float)
    if act.shape[:2] != (n, 6):
        msg = f"actuation must have shape ({n}, 6, n_act), got {act.shape}"
        raise ValueError(msg)
    return Discretization(dl, s, flex, mass, act, unknown_index(n))


def unknown_index(n: int) -> NDArray[np.intp]:
    """(N+1, 12) map from (node, variable) to the position in x; −1 where prescribed."""
    idx = np.full((n + 1, 12), -1, dtype=np.intp)
    idx[0, 0:6] = np.arange(6)
    for j in range(1, n):
        idx[j] = 6 + 12 * (j - 1) + np.arange(12)
    idx[n, 6:12] = 12 * n - 6 + np.arange(6)
    return idx


def nodal_values(disc: Discretization, x: Array, root: Array, tip: Array) -> Array:
    """(N+1, 12) nodal X̂ from the unknowns x (12N,), root (V̂⁰, Ω̂⁰) and tip (F̂ᴺ, M̂ᴺ)."""
    n = disc.n_elements
    dtype = np.result_type(x, root, tip)
    xn = np.zeros((n + 1, 12), dtype=dtype)
    mask = disc.index >= 0
    xn[mask] = x[disc.index[mask]]
    xn[0, 6:12] = root
    xn[n, 0:6] = tip
    return xn


def unknowns_from_nodal(disc: Discretization, xn: Array) -> Array:
    """Inverse of :func:`nodal_values`: the (12N,) unknowns from nodal values."""
    x = np.zeros(disc.n_unknowns, dtype=xn.dtype)
    mask = disc.index >= 0
    x[disc.index[mask]] = xn[mask]
    return x


@dataclasses.dataclass(frozen=True)
class ElementState:
    """Barred element quantities derived from nodal values (all (N, 3) unless noted)."""

    F: Array
    M: Array
    V: Array
    Omega: Array
    gamma: Array
    kappa: Array
    P: Array
    H: Array
    derivative: Array  # (N, 12) (X̂ⁿ⁺¹ − X̂ⁿ)/Δl, Eq. (13)


def element_state(disc: Discretization, xn: Array, ua: Array) -> ElementState:
    """Barred quantities (Eq. 16), strains (Eq. 10 with Eq. 17) and momenta (Eq. 11)."""
    bar = 0.5 * (xn[1:] + xn[:-1])
    deriv = (xn[1:] - xn[:-1]) / disc.dl[:, None]
    strain = np.einsum("nij,nj->ni", disc.flexibility, bar[:, 0:6])
    if disc.n_actuators:
        strain = strain + np.einsum("nij,j->ni", disc.actuation, ua)
    mom = np.einsum("nij,nj->ni", disc.mass, bar[:, 6:12])
    return ElementState(
        F=bar[:, 0:3], M=bar[:, 3:6], V=bar[:, 6:9], Omega=bar[:, 9:12],
        gamma=strain[:, 0:3], kappa=strain[:, 3:6], P=mom[:, 0:3], H=mom[:, 3:6],
        derivative=deriv,
    )


def element_residual(
    disc: Discretization,
    xn: Array,
    xn_dot: Array | None = None,
    w: Array | None = None,
    ua: Array | None = None,
    ua_dot: Array | None = None,
) -> Array:
    """Element residuals fⁿ(X̂, dX̂/dt, w, ua, dua/dt) of Eq. (15); shape (N, 12).

    Args:
        disc: the discretization.
        xn: (N+1, 12) nodal values (boundary values included).
        xn_dot: (N+1, 12) nodal time derivatives (default zero: steady state).
        w: (N, 6) element resultant loads, B frame (default zero).
        ua: (n_act,) actuator voltages (default zero).
        ua_dot: (n_act,) actuator voltage rates (default zero).
    """
    na = disc.n_actuators
    ua_ = np.zeros(na) if ua is None else ua
    st = element_state(disc, xn, ua_)
    e1g = st.gamma + E1
    cross = np.cross
    dtype = np.result_type(xn, ua_, *(a for a in (xn_dot, w, ua_dot) if a is not None))
    f = np.empty((disc.n_elements, 12), dtype=dtype)
    f[:, 0:3] = cross(st.kappa, st.F) - cross(st.Omega, st.P)
    f[:, 3:6] = (cross(st.kappa, st.M) + cross(e1g, st.F) - cross(st.Omega, st.H)
                 - cross(st.V, st.P))
    f[:, 6:9] = cross(st.kappa, st.V) + cross(e1g, st.Omega)
    f[:, 9:12] = cross(st.kappa, st.Omega)
    f += st.derivative
    if w is not None:
        f[:, 0:6] += w / disc.dl[:, None]
    if xn_dot is not None:
        bar_dot = 0.5 * (xn_dot[1:] + xn_dot[:-1])
        f -= np.einsum("nij,nj->ni", disc.element_mass, bar_dot)
    if ua_dot is not None and na:
        f[:, 6:12] -= np.einsum("nij,j->ni", disc.actuation, ua_dot)
    return f


@dataclasses.dataclass(frozen=True)
class ElementJacobians:
    """Jacobians of the element residual with respect to the barred quantities.

    Attributes:
        bar: (N, 12, 12) ∂fⁿ/∂X̄ (without the X' terms; see :func:`assemble`).
        strain: (N, 12, 6) ∂fⁿ/∂(γ, κ), i.e. with respect to the actuation strains.
    """

    bar: FloatArray
    strain: FloatArray


def element_jacobians(disc: Discretization, xn: FloatArray, ua: FloatArray) -> ElementJacobians:
    """Analytic ∂fⁿ/∂X̄ and ∂fⁿ/∂(γa, κa) of Eq. (15) at nodal values ``xn``."""
    st = element_state(disc, xn, ua)
    n = disc.n_elements
    kt, ft, mt = tilde(st.kappa), tilde(st.F), tilde(st.M)
    vt, wt = tilde(st.V), tilde(st.Omega)
    pt, ht = tilde(st.P), tilde(st.H)
    e1gt = tilde(st.gamma + E1)

    # ∂f/∂(γ, κ) and ∂f/∂(P, H) — the chain through the constitutive laws.
    d_strain = np.zeros((n, 12, 6))
    d_strain[:, 0:3, 3:6] = -ft
    d_strain[:, 3:6, 0:3] = -ft
    d_strain[:, 3:6, 3:6] = -mt
    d_strain[:, 6:9, 0:3] = -wt
    d_strain[:, 6:9, 3:6] = -vt
    d_strain[:, 9:12, 3:6] = -wt
    d_mom = np.zeros((n, 12, 6))
    d_mom[:, 0:3, 0:3] = -wt
    d_mom[:, 3:6, 0:3] = -vt
    d_mom[:, 3:6, 3:6] = -wt

    jac = np.zeros((n, 12, 12))
    # direct dependence on F, M
    jac[:, 0:3, 0:3] = kt
    jac[:, 3:6, 0:3] = e1gt
    jac[:, 3:6, 3:6] = kt
    # direct dependence on V, Ω
    jac[:, 0:3, 9:12] = pt
    jac[:, 3:6, 6:9] = pt
    jac[:, 3:6, 9:12] = ht
    jac[:, 6:9, 6:9] = kt
    jac[:, 6:9, 9:12] = e1gt
    jac[:, 9:12, 9:12] = kt
    jac[:, :, 0:6] += d_strain @ disc.flexibility
    jac[:, :, 6:12] += d_mom @ disc.mass
    return ElementJacobians(jac, d_strain)


@dataclasses.dataclass(frozen=True)
class Assembler:
    """Scatter pattern from element blocks (12 × 24) to global (12N × 12N) sparse matrices."""

    rows: NDArray[np.intp]
    cols: NDArray[np.intp]
    keep: NDArray[np.bool_]
    shape: tuple[int, int]

    @classmethod
    def for_disc(cls, disc: Discretization) -> Assembler:
        """The scatter pattern of ``disc`` (prescribed nodal values left out)."""
        n = disc.n_elements
        cols_e = np.concatenate([disc.index[:-1], disc.index[1:]], axis=1)  # (N, 24)
        rows = np.broadcast_to((12 * np.arange(n))[:, None, None] + np.arange(12)[None, :, None],
                               (n, 12, 24))
        cols = np.broadcast_to(cols_e[:, None, :], (n, 12, 24))
        keep = cols >= 0
        return cls(rows[keep], cols[keep], keep, (12 * n, 12 * n))

    def matrix(self, left: FloatArray, right: FloatArray) -> sp.csc_matrix:
        """Global matrix from per-element blocks ∂fⁿ/∂X̂ⁿ (left) and ∂fⁿ/∂X̂ⁿ⁺¹ (right)."""
        blocks = np.concatenate([left, right], axis=2)  # (N, 12, 24)
        return sp.csc_matrix((blocks[self.keep], (self.rows, self.cols)), shape=self.shape)


@dataclasses.dataclass(frozen=True)
class Jacobians:
    """Jacobians of the assembled residual (12N,) at an operating point (Eq. 19).

    Attributes:
        X: ∂f/∂x (12N, 12N) sparse.
        Xdot: ∂f/∂ẋ (12N, 12N) sparse (constant: the mass/compliance matrix).
        w: ∂f/∂w (12N, 6N) sparse, w flattened element-major (N, 6).
        ua: ∂f/∂ua (12N, n_act).
        ua_dot: ∂f/∂u̇a (12N, n_act).
        tip: ∂f/∂(F̂ᴺ, M̂ᴺ) (12N, 6) — the prescribed tip values.
        tip_dot: ∂f/∂(dF̂ᴺ/dt, dM̂ᴺ/dt) (12N, 6).
    """

    X: sp.csc_matrix
    Xdot: sp.csc_matrix
    w: sp.csc_matrix
    ua: FloatArray
    ua_dot: FloatArray
    tip: FloatArray
    tip_dot: FloatArray


def assemble_jacobians(disc: Discretization, xn: FloatArray, ua: FloatArray) -> Jacobians:
    """All Jacobians of the assembled element residuals at nodal values ``xn`` and ``ua``."""
    n = disc.n_elements
    asm = Assembler.for_disc(disc)
    ej = element_jacobians(disc, xn, ua)
    eye = np.eye(12)[None] / disc.dl[:, None, None]
    half = 0.5 * ej.bar
    jx = asm.matrix(half - eye, half + eye)
    hm = -0.5 * disc.element_mass
    jxd = asm.matrix(hm, hm)
    rows_w = (12 * np.arange(n))[:, None] + np.arange(6)[None, :]
    cols_w = 6 * np.arange(n)[:, None] + np.arange(6)[None, :]
    vals_w = np.broadcast_to(1.0 / disc.dl[:, None], (n, 6))
    jw = sp.csc_matrix((vals_w.ravel(), (rows_w.ravel(), cols_w.ravel())), shape=(12 * n, 6 * n))
    jua = np.einsum("nij,njk->nik", ej.strain, disc.actuation).reshape(12 * n, -1)
    juad = np.zeros((n, 12, disc.n_actuators))
    juad[:, 6:12, :] = -disc.actuation
    tip = np.zeros((12 * n, 6))
    tip[-12:, :] = (half + eye[-1])[-1][:, 0:6]
    tip_dot = np.zeros((12 * n, 6))
    tip_dot[-12:, :] = hm[-1][:, 0:6]
    return Jacobians(jx, jxd, jw, jua, juad.reshape(12 * n, -1), tip, tip_dot)


def assembled_residual(
    disc: Discretization,
    x: Array,
    root: Array,
    tip: Array,
    x_dot: Array | None = None,
    w: Array | None = None,
    ua: Array | None = None,
    ua_dot: Array | None = None,
    tip_dot: Array | None = None,
) -> Array:
    """The (12N,) residual of all elements, element-major, from the unknowns x."""
    xn = nodal_values(disc, x, root, tip)
    xn_dot = None
    if x_dot is not None or tip_dot is not None:
        xd = np.zeros(disc.n_unknowns) if x_dot is None else x_dot
        td = np.zeros(6) if tip_dot is None else tip_dot
        xn_dot = nodal_values(disc, xd, np.zeros(6), td)
    return element_residual(disc, xn, xn_dot, w, ua, ua_dot).reshape(-1)

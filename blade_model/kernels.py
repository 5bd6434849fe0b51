"""Compiled (numba) kernels of the nonlinear blade's hot loops: the residual of Eq. (15) and
the element blocks of its Newton matrix, one element at a time in scalar code.

They compute what :class:`blade_model.nonlinear.BladeProblem` computes with numpy
(``element_residual``, ``_dead_tip_values``, ``_blocks``; the numpy path stays the reference,
``BladeProblem(..., kernels=False)``), equal to round-off: the sums are taken in another
order. Speed comes from doing per call what numpy needs ~40 small calls for (Python and
dispatch overhead dominate at N = 12).

Conventions: every array is float64 (indices intp) and C-contiguous, so that each kernel is
compiled for one signature only (``cache=True``: compiled once per installation, loaded from
the cache afterwards). Absent inputs are passed as zeros (w, u̇a, the viscous time constant
μs, the mass coefficient α), never as None. Outputs are written into the ``out`` arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["dead_tip_values", "element_blocks", "element_residual", "problem_residual"]

_F = TypeVar("_F", bound=Callable[..., Any])

_SMALL = 1e-4  # as blade_model.so3: below this rotation angle the series forms are used


def _jit(fn: _F) -> _F:
    """``numba.njit(cache=True)`` with the function's type kept for mypy."""
    return cast("_F", njit(cache=True)(fn))


@_jit
def element_residual(xn: FloatArray, xd: FloatArray, ua: FloatArray, ua_dot: FloatArray,
                     w: FloatArray, inv_dl: FloatArray, flex: FloatArray, mass: FloatArray,
                     act: FloatArray, mu: float, alpha: float, mom_ref: FloatArray,
                     out: FloatArray) -> None:
    """Element residuals of Eq. (15) with the Kelvin-Voigt and α terms, into ``out`` (N, 12).

    Args:
        xn: (N+1, 12) nodal values X̂; xd: (N+1, 12) their rates.
        ua: (n_act,) actuator voltages; ua_dot: (n_act,) their rates.
        w: (N, 6) element resultant loads (zeros: none).
        inv_dl: (N,) 1/Δl.
        flex: (N, 6, 6) flexibility; mass: (N, 6, 6) mass matrices; act: (N, 6, n_act) AMⁿ.
        mu: Kelvin-Voigt time constant μs (0: none); alpha: mass coefficient α (0: none).
        mom_ref: (N, 6) reference momenta of the α term.
        out: (N, 12) the residuals fⁿ.
    """
    n_el = inv_dl.shape[0]
    na = ua.shape[0]
    bar = np.empty(12)
    bdot = np.empty(12)
    strain = np.empty(6)
    mom = np.empty(6)
    sd = np.empty(6)
    cf = np.empty(6)
    for n in range(n_el):
        idl = inv_dl[n]
        for i in range(12):
            bar[i] = 0.5 * (xn[n + 1, i] + xn[n, i])
            bdot[i] = 0.5 * (xd[n + 1, i] + xd[n, i])
            out[n, i] = (xn[n + 1, i] - xn[n, i]) * idl
        for i in range(6):
            acc_s = 0.0
            acc_m = 0.0
            for j in range(6):
                acc_s += flex[n, i, j] * bar[j]
                acc_m += mass[n, i, j] * bar[6 + j]
            for k in range(na):
                acc_s += act[n, i, k] * ua[k]
            strain[i] = acc_s
            mom[i] = acc_m
        k1, k2, k3 = strain[3], strain[4], strain[5]
        e1, e2, e3 = strain[0] + 1.0, strain[1], strain[2]
        f1, f2, f3 = bar[0], bar[1], bar[2]
        m1, m2, m3 = bar[3], bar[4], bar[5]
        v1, v2, v3 = bar[6], bar[7], bar[8]
        o1, o2, o3 = bar[9], bar[10], bar[11]
        p1, p2, p3 = mom[0], mom[1], mom[2]
        h1, h2, h3 = mom[3], mom[4], mom[5]
        # the equilibrium resultants: elastic plus viscous (σ + μs σ̇, Kelvin-Voigt)
        if mu > 0.0:
            for i in range(6):
                sd[i] = mu * bdot[i]
                out[n, i] += mu * (xd[n + 1, i] - xd[n, i]) * idl
        else:
            for i in range(6):
                sd[i] = 0.0
        g1, g2, g3 = f1 + sd[0], f2 + sd[1], f3 + sd[2]
        q1, q2, q3 = m1 + sd[3], m2 + sd[4], m3 + sd[5]
        # f1 = F' + κ̃F − Ω̃P;  f2 = M' + κ̃M + (ẽ1 + γ̃)F − Ω̃H − ṼP   (F, M with viscous parts)
        cf[0] = (k2 * g3 - k3 * g2) - (o2 * p3 - o3 * p2)
        cf[1] = (k3 * g1 - k1 * g3) - (o3 * p1 - o1 * p3)
        cf[2] = (k1 * g2 - k2 * g1) - (o1 * p2 - o2 * p1)
        cf[3] = ((k2 * q3 - k3 * q2) + (e2 * g3 - e3 * g2)
                 - (o2 * h3 - o3 * h2) - (v2 * p3 - v3 * p2))
        cf[4] = ((k3 * q1 - k1 * q3) + (e3 * g1 - e1 * g3)
                 - (o3 * h1 - o1 * h3) - (v3 * p1 - v1 * p3))
        cf[5] = ((k1 * q2 - k2 * q1) + (e1 * g2 - e2 * g1)
                 - (o1 * h2 - o2 * h1) - (v1 * p2 - v2 * p1))
        for i in range(6):
            out[n, i] += cf[i]
        # f3 = V' + κ̃V + (ẽ1 + γ̃)Ω;  f4 = Ω' + κ̃Ω
        out[n, 6] += (k2 * v3 - k3 * v2) + (e2 * o3 - e3 * o2)
        out[n, 7] += (k3 * v1 - k1 * v3) + (e3 * o1 - e1 * o3)
        out[n, 8] += (k1 * v2 - k2 * v1) + (e1 * o2 - e2 * o1)
        out[n, 9] += k2 * o3 - k3 * o2
        out[n, 10] += k3 * o1 - k1 * o3
        out[n, 11] += k1 * o2 - k2 * o1
        if alpha > 0.0:
            for i in range(6):
                out[n, i] -= alpha * (mom[i] - mom_ref[n, i])
        for i in range(6):
            out[n, i] += w[n, i] * idl
        # − E d(X̄)/dt: E = [[0, mass], [flex, 0]]; − AMⁿ u̇a on f3, f4
        for i in range(6):
            acc_m = 0.0
            acc_f = 0.0
            for j in range(6):
                acc_m += mass[n, i, j] * bdot[6 + j]
                acc_f += flex[n, i, j] * bdot[j]
            acc_a = 0.0
            for k in range(na):
                acc_a += act[n, i, k] * ua_dot[k]
            out[n, i] -= acc_m
            out[n, 6 + i] -= acc_f + acc_a


@_jit
def dead_tip_values(xn: FloatArray, ua: FloatArray, dl: FloatArray, flex: FloatArray,
                    act: FloatArray, tip_force: FloatArray, tip_moment: FloatArray,
                    out: FloatArray) -> None:
    """``Cᴺ (P_b, Q_b)`` (Eq. 5: the tip rotation from the element curvatures) into ``out`` (6,).

    Args:
        xn: (N+1, 12) nodal values; ua: (n_act,) actuator voltages.
        dl: (N,) element lengths; flex: (N, 6, 6) flexibility; act: (N, 6, n_act) AMⁿ.
        tip_force, tip_moment: (3,) dead tip loads, b frame.
        out: (6,) ``(Cᴺ P_b, Cᴺ Q_b)``.
    """
    n_el = dl.shape[0]
    na = ua.shape[0]
    # Cᴺ = exp(φ̃ᴺ⁻¹) ⋯ exp(φ̃⁰), φⁿ = −κ̄ⁿ Δlⁿ; scalar code (no small-array temporaries)
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for n in range(n_el):
        x = 0.0
        y = 0.0
        z = 0.0
        for j in range(6):
            s_j = 0.5 * (xn[n + 1, j] + xn[n, j])
            x += flex[n, 3, j] * s_j
            y += flex[n, 4, j] * s_j
            z += flex[n, 5, j] * s_j
        for k in range(na):
            x += act[n, 3, k] * ua[k]
            y += act[n, 4, k] * ua[k]
            z += act[n, 5, k] * ua[k]
        x, y, z = -x * dl[n], -y * dl[n], -z * dl[n]
        t2 = x * x + y * y + z * z
        if t2 < _SMALL * _SMALL:
            a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
            b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        else:
            t = math.sqrt(t2)
            a = math.sin(t) / t
            b = (1.0 - math.cos(t)) / t2
        # exp(φ̃) = I + a φ̃ + b φ̃² (Rodrigues), φ̃² = φ φᵀ − |φ|² I
        s00 = 1.0 + b * (x * x - t2)
        s11 = 1.0 + b * (y * y - t2)
        s22 = 1.0 + b * (z * z - t2)
        s01 = -a * z + b * x * y
        s10 = a * z + b * x * y
        s02 = a * y + b * x * z
        s20 = -a * y + b * x * z
        s12 = -a * x + b * y * z
        s21 = a * x + b * y * z
        c00, c01, c02, c10, c11, c12, c20, c21, c22 = (
            s00 * c00 + s01 * c10 + s02 * c20, s00 * c01 + s01 * c11 + s02 * c21,
            s00 * c02 + s01 * c12 + s02 * c22,
            s10 * c00 + s11 * c10 + s12 * c20, s10 * c01 + s11 * c11 + s12 * c21,
            s10 * c02 + s11 * c12 + s12 * c22,
            s20 * c00 + s21 * c10 + s22 * c20, s20 * c01 + s21 * c11 + s22 * c21,
            s20 * c02 + s21 * c12 + s22 * c22)
    pf, pm = tip_force, tip_moment
    out[0] = c00 * pf[0] + c01 * pf[1] + c02 * pf[2]
    out[1] = c10 * pf[0] + c11 * pf[1] + c12 * pf[2]
    out[2] = c20 * pf[0] + c21 * pf[1] + c22 * pf[2]
    out[3] = c00 * pm[0] + c01 * pm[1] + c02 * pm[2]
    out[4] = c10 * pm[0] + c11 * pm[1] + c12 * pm[2]
    out[5] = c20 * pm[0] + c21 * pm[1] + c22 * pm[2]


@_jit
def _nodal(z: FloatArray, index: IntArray, root: FloatArray, out: FloatArray) -> None:
    """Nodal values from z: ``out[j, i] = z[index[j, i]]``, root (V̂⁰, Ω̂⁰) at node 0, 0
    elsewhere where prescribed."""
    for j in range(index.shape[0]):
        for i in range(12):
            k = index[j, i]
            out[j, i] = z[k] if k >= 0 else 0.0
    for i in range(6):
        out[0, 6 + i] = root[i]


@_jit
def problem_residual(z: FloatArray, zdot: FloatArray, index: IntArray, n_x: int, dead: bool,
                     root: FloatArray, root_dot: FloatArray, ua: FloatArray,
                     ua_dot: FloatArray, w: FloatArray, dl: FloatArray, inv_dl: FloatArray,
                     flex: FloatArray, mass: FloatArray, act: FloatArray, mu: float,
                     alpha: float, mom_ref: FloatArray, tip_force: FloatArray,
                     tip_moment: FloatArray, xn: FloatArray, xd: FloatArray,
                     out: FloatArray) -> None:
    """The residual R (size,) of :meth:`blade_model.nonlinear.BladeProblem.residual` without
    the correction term: Eq. (15) of every element, then (dead tip load) the six rows
    ``(F̂ᴺ, M̂ᴺ) − Cᴺ (P_b, Q_b)``.

    Args:
        z, zdot: (size,) unknowns and rates; index: (N+1, 12) their positions (−1:
            prescribed); n_x: 12N; dead: whether the tip values are unknowns.
        root, root_dot: (6,) root values (V̂⁰, Ω̂⁰) and rates.
        ua, ua_dot, w, inv_dl, flex, mass, act, mu, alpha, mom_ref: see
            :func:`element_residual`; dl: (N,) element lengths.
        tip_force, tip_moment: (3,) dead tip loads (used if ``dead``).
        xn, xd: (N+1, 12) work arrays, filled with the nodal values and rates.
        out: (size,) R.
    """
    n_el = dl.shape[0]
    _nodal(z, index, root, xn)
    _nodal(zdot, index, root_dot, xd)
    f = out[:n_x].reshape((n_el, 12))
    element_residual(xn, xd, ua, ua_dot, w, inv_dl, flex, mass, act, mu, alpha, mom_ref, f)
    if dead:
        tip = np.empty(6)
        dead_tip_values(xn, ua, dl, flex, act, tip_force, tip_moment, tip)
        for i in range(6):
            out[n_x + i] = z[n_x + i] - tip[i]


# The cross-product (tilde) blocks of the Newton matrix's element blocks, as a table: the
# entries of ṽ (row, column, component of v, sign), and per block (first row, first column
# in the work array, offset of v in the element's operand vector u, sign). The operands
# u = (F, M, V, Ω | γ, κ | P, H | μs σ̄̇) (30,); the work array (12, 36) holds ∂f/∂X̄ (columns
# 0-11, without the constitutive chains), ∂f/∂(γ, κ) (12-17), ∂f/∂(P, H) (18-23), the
# Kelvin-Voigt ∂/∂σ̄̇ operator (24-29) and ∂/∂σ̄ of the viscous resultants (30-35).
_TILDE = np.array([[0, 1, 2, -1], [0, 2, 1, 1], [1, 0, 2, 1],
                   [1, 2, 0, -1], [2, 0, 1, -1], [2, 1, 0, 1]], dtype=np.int64)
_F_, _M_, _V_, _W_, _G_, _K_, _P_, _H_, _SF_, _SM_ = 0, 3, 6, 9, 12, 15, 18, 21, 24, 27
_BLOCKS = np.array([
    # ∂f/∂X̄ direct: κ̃ on F, M, V, Ω; γ̃ (of ẽ1 + γ̃) on F (f2) and Ω (f3); P̃, H̃ on V, Ω
    [0, 0, _K_, 1], [3, 3, _K_, 1], [6, 6, _K_, 1], [9, 9, _K_, 1],
    [3, 0, _G_, 1], [6, 9, _G_, 1], [0, 9, _P_, 1], [3, 6, _P_, 1], [3, 9, _H_, 1],
    # ∂f/∂(γ, κ): −F̃, −F̃, −M̃, −Ω̃, −Ṽ, −Ω̃
    [0, 15, _F_, -1], [3, 12, _F_, -1], [3, 15, _M_, -1],
    [6, 12, _W_, -1], [6, 15, _V_, -1], [9, 15, _W_, -1],
    # ∂f/∂(P, H): −Ω̃, −Ṽ, −Ω̃
    [0, 18, _W_, -1], [3, 18, _V_, -1], [3, 21, _W_, -1],
], dtype=np.int64)
_BLOCKS_KV = np.array([
    # Kelvin-Voigt: [[κ̃, 0], [γ̃, κ̃]] (ẽ1 added apart); −F̃_v, −F̃_v, −M̃_v through the strains
    [0, 24, _K_, 1], [3, 27, _K_, 1], [3, 24, _G_, 1],
    [0, 33, _SF_, -1], [3, 30, _SF_, -1], [3, 33, _SM_, -1],
], dtype=np.int64)


@_jit
def _add_tildes(work: FloatArray, blocks: IntArray, u: FloatArray) -> None:
    """``work[r:r+3, c:c+3] += sign · ũ[o:o+3]`` for every block (r, c, o, sign)."""
    for b in range(blocks.shape[0]):
        r0, c0, off, sgn = blocks[b, 0], blocks[b, 1], blocks[b, 2], blocks[b, 3]
        for t in range(6):
            work[r0 + _TILDE[t, 0], c0 + _TILDE[t, 1]] += sgn * _TILDE[t, 3] * u[off + _TILDE[t, 2]]


@_jit
def element_blocks(xn: FloatArray, xd: FloatArray, ua: FloatArray, inv_dl: FloatArray,
                   flex: FloatArray, mass: FloatArray, act: FloatArray, mu: float,
                   alpha: float, c_z: float, c_zdot: float, out: FloatArray) -> None:
    """Element blocks of ``c_z ∂R/∂z + c_zdot ∂R/∂ż`` into ``out`` (N, 12, 24): columns 0-11
    ∂fⁿ/∂X̂ⁿ, 12-23 ∂fⁿ/∂X̂ⁿ⁺¹ (as :meth:`blade_model.nonlinear.BladeProblem._blocks`).

    Args:
        xn: (N+1, 12) nodal values; xd: (N+1, 12) nodal rates (the viscous terms' state
            dependence; not read if mu = 0).
        ua: (n_act,) actuator voltages; inv_dl: (N,) 1/Δl.
        flex, mass: (N, 6, 6); act: (N, 6, n_act).
        mu: Kelvin-Voigt time constant (0: none); alpha: mass coefficient (0: none).
        c_z, c_zdot: the weights of ∂R/∂z and ∂R/∂ż.
        out: (N, 12, 24) the blocks.
    """
    n_el = inv_dl.shape[0]
    na = ua.shape[0]
    u = np.empty(30)
    work = np.empty((12, 36))
    for n in range(n_el):
        idl = inv_dl[n]
        for i in range(12):
            u[i] = 0.5 * (xn[n + 1, i] + xn[n, i])
        for i in range(6):
            acc_s = 0.0
            acc_m = 0.0
            for j in range(6):
                acc_s += flex[n, i, j] * u[j]
                acc_m += mass[n, i, j] * u[6 + j]
            for k in range(na):
                acc_s += act[n, i, k] * ua[k]
            u[12 + i] = acc_s
            u[18 + i] = acc_m
            u[24 + i] = mu * 0.5 * (xd[n + 1, i] + xd[n, i]) if mu > 0.0 else 0.0
        for i in range(12):
            for j in range(36):
                work[i, j] = 0.0
        _add_tildes(work, _BLOCKS, u)
        work[4, 2] -= 1.0  # ẽ1 of (ẽ1 + γ̃), on F (f2) and Ω (f3)
        work[5, 1] += 1.0
        work[7, 11] -= 1.0
        work[8, 10] += 1.0
        # the constitutive chains: ∂f/∂X̄ += ∂f/∂(γ, κ) flex (on F, M), ∂f/∂(P, H) mass (V, Ω)
        for i in range(12):
            for j in range(6):
                acc_s = 0.0
                acc_m = 0.0
                for k in range(6):
                    acc_s += work[i, 12 + k] * flex[n, k, j]
                    acc_m += work[i, 18 + k] * mass[n, k, j]
                work[i, j] += acc_s
                work[i, 6 + j] += acc_m
        for i in range(12):
            for j in range(12):
                h = 0.5 * c_z * work[i, j]
                out[n, i, j] = h
                out[n, i, 12 + j] = h
            out[n, i, i] -= c_z * idl
            out[n, i, 12 + i] += c_z * idl
        # − ½ E on both nodes (E = [[0, mass], [flex, 0]])
        for i in range(6):
            for j in range(6):
                out[n, i, 6 + j] -= 0.5 * c_zdot * mass[n, i, j]
                out[n, i, 18 + j] -= 0.5 * c_zdot * mass[n, i, j]
                out[n, 6 + i, j] -= 0.5 * c_zdot * flex[n, i, j]
                out[n, 6 + i, 12 + j] -= 0.5 * c_zdot * flex[n, i, j]
        if mu > 0.0:
            # ∂/∂σ̇ of μs (σ̇' + [[κ̃, 0], [ẽ1 + γ̃, κ̃]] σ̄̇) on f1, f2 (damping.element_blocks_rate)
            # and the viscous resultants through the strains (damping.element_blocks_state)
            _add_tildes(work, _BLOCKS_KV, u)
            work[4, 26] -= 1.0
            work[5, 25] += 1.0
            cm = c_zdot * mu
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for k in range(6):
                        acc += work[i, 30 + k] * flex[n, k, j]
                    d = cm * 0.5 * work[i, 24 + j] + 0.5 * c_z * acc
                    out[n, i, j] += d
                    out[n, i, 12 + j] += d
                out[n, i, i] -= cm * idl
                out[n, i, 12 + i] += cm * idl
        if alpha > 0.0:
            # the α term − α M (v̄ − v̄_ref) on f1, f2 (damping.mass_blocks)
            for i in range(6):
                for j in range(6):
                    d = c_z * (-0.5 * alpha * mass[n, i, j])
                    out[n, i, 6 + j] += d
                    out[n, i, 18 + j] += d

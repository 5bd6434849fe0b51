"""Recovery of displacement u and rotation C from the generalized strains (Eqs. 4-5).

The intrinsic solution has no displacement or rotation variables; they follow from the strains
by integrating ``C' = −κ̃ C`` (Eq. 5) and ``u' = Cᵀ(e1 + γ) − e1`` (Eq. 4) from the clamped
root (u = 0, C = I). Within element n the strains are the constant barred values, so the
integration is exact per element:

    Cⁿ⁺¹ = exp(−κ̃ Δl) Cⁿ,        rⁿ⁺¹ = rⁿ + Δl Cⁿᵀ J_l(κ Δl) (e1 + γ),

with r = s e1 + u the position of the reference line in the b frame and J_l the SO(3) left
Jacobian (∫₀¹ exp(tφ̃) dt).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .so3 import expm_so3, left_jacobian, tilde

FloatArray = NDArray[np.float64]

E1 = np.array([1.0, 0.0, 0.0])


@dataclasses.dataclass(frozen=True)
class ReferenceLine:
    """Deformed reference line at the nodes.

    Attributes:
        position: (N+1, 3) r = s e1 + u, b frame (m).
        displacement: (N+1, 3) u, b frame (m).
        rotation: (N+1, 3, 3) C, maps b-frame measure numbers to B-frame ones.
    """

    position: FloatArray
    displacement: FloatArray
    rotation: FloatArray


def reference_line(
    s: FloatArray, dl: FloatArray, gamma: FloatArray, kappa: FloatArray
) -> ReferenceLine:
    """Integrate Eqs. (4)-(5) element by element.

    Args:
        s: (N+1,) node positions; dl: (N,) element lengths.
        gamma, kappa: (N, 3) element strains and curvatures (barred values).
    """
    n = dl.shape[0]
    step = expm_so3(-kappa * dl[:, None])
    jl = left_jacobian(kappa * dl[:, None])
    rot = np.empty((n + 1, 3, 3))
    pos = np.empty((n + 1, 3))
    rot[0] = np.eye(3)
    pos[0] = 0.0
    for k in range(n):
        pos[k + 1] = pos[k] + dl[k] * rot[k].T @ (jl[k] @ (E1 + gamma[k]))
        rot[k + 1] = step[k] @ rot[k]
    disp = pos - s[:, None] * E1
    return ReferenceLine(pos, disp, rot)


def tip_rotation_and_sensitivity(
    dl: FloatArray, kappa: FloatArray, vectors_b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """B-frame measure numbers at the tip of b-frame-fixed vectors, and their κ sensitivity.

    Used for dead (b-frame-fixed) tip loads: ``q = Cᴺ q_b`` with ``Cᴺ`` from Eq. (5).

    Args:
        dl: (N,) element lengths.
        kappa: (N, 3) element curvatures.
        vectors_b: (m, 3) vectors fixed in the b frame.

    Returns:
        q: (m, 3) tip B-frame measure numbers; dq: (N, m, 3, 3) with ``dq[n] = ∂q/∂κ̄ⁿ``.
    """
    n = dl.shape[0]
    phi = -kappa * dl[:, None]
    step = expm_so3(phi)
    jl = left_jacobian(phi)
    rot = np.empty((n + 1, 3, 3), dtype=step.dtype)
    rot[0] = np.eye(3)
    for k in range(n):
        rot[k + 1] = step[k] @ rot[k]
    c_tip = rot[n]
    q = vectors_b @ c_tip.T
    dq = np.empty((n, vectors_b.shape[0], 3, 3), dtype=step.dtype)
    for k in range(n):
        # δ(Cᴺ q_b) = Δl · Cᴺ (Cᵏ⁺¹)ᵀ · (Cᵏ⁺¹ q_b)~ · J_l(φᵏ) δκ̄ᵏ
        left = c_tip @ rot[k + 1].T
        qk = vectors_b @ rot[k + 1].T  # (m, 3)
        dq[k] = dl[k] * np.einsum("ij,mjk,kl->mil", left, tilde(qk), jl[k])
    return q, dq

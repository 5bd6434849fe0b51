"""Rotation helpers: the tilde operator (Eq. 3), the SO(3) exponential and its left Jacobian.

All functions are vectorized over leading axes: a vector argument has shape ``(..., 3)``,
a matrix result ``(..., 3, 3)``. They accept complex input (for complex-step checks).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[Any]

_SMALL = 1e-4  # below this rotation angle the series forms are used (error < 1e-17)


def tilde(a: Array) -> Array:
    """Cross-product matrix ``ã`` with ``ã b = a × b`` (paper Eq. 3); shape (..., 3, 3)."""
    a = np.asarray(a)
    out = np.zeros((*a.shape[:-1], 3, 3), dtype=a.dtype)
    out[..., 0, 1] = -a[..., 2]
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = a[..., 2]
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 0] = -a[..., 1]
    out[..., 2, 1] = a[..., 0]
    return out


def _coefficients(phi: Array) -> tuple[Array, Array, Array]:
    """The coefficients sin θ/θ, (1-cos θ)/θ², (θ - sin θ)/θ³ for θ = |φ|, with series near
    zero."""
    t2 = np.einsum("...i,...i->...", phi, phi)
    small = np.abs(t2) < _SMALL**2
    t2s = np.where(small, 1.0, t2)
    t = np.sqrt(t2s)
    a = np.where(small, 1 - t2 / 6 + t2**2 / 120, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24 + t2**2 / 720, (1 - np.cos(t)) / t2s)
    c = np.where(small, 1 / 6 - t2 / 120 + t2**2 / 5040, (t - np.sin(t)) / (t2s * t))
    return a, b, c


def expm_so3(phi: Array) -> Array:
    """Rotation matrix ``exp(φ̃)`` (Rodrigues); shape (..., 3, 3)."""
    phi = np.asarray(phi)
    a, b, _ = _coefficients(phi)
    k = tilde(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    out: Array = eye + a[..., None, None] * k + b[..., None, None] * (k @ k)
    return out


def left_jacobian(phi: Array) -> Array:
    """``J_l(φ) = Σ φ̃^k/(k+1)! = ∫₀¹ exp(tφ̃) dt``; ``exp((φ+δ)~) ≈ exp((J_l δ)~) exp(φ̃)``."""
    phi = np.asarray(phi)
    _, b, c = _coefficients(phi)
    k = tilde(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    out: Array = eye + b[..., None, None] * k + c[..., None, None] * (k @ k)
    return out


def rotation_vector(C: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector φ (axis·angle, angle in [0, π]) of rotation matrices; shape (..., 3)."""
    C = np.asarray(C, dtype=float)
    cos = np.clip((np.trace(C, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    axis2s = np.stack(
        [C[..., 2, 1] - C[..., 1, 2], C[..., 0, 2] - C[..., 2, 0], C[..., 1, 0] - C[..., 0, 1]],
        axis=-1,
    )
    s = np.sin(angle)
    small = s < 1e-8
    factor = np.where(small, 0.5, angle / (2 * np.where(small, 1.0, s)))
    out: NDArray[np.float64] = axis2s * factor[..., None]
    return out

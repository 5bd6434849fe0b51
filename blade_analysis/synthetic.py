"""Known linear systems for checking the identification (synthetic truth).

A continuous modal system with chosen natural frequencies and damping ratios, random real
mode shapes at the outputs and random input participations, discretized exactly (ZOH) and
simulated with white inputs, unmeasured process noise and output noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla
import scipy.signal as ss
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["ModalTruth", "SyntheticRun", "modal_truth", "simulate"]


@dataclasses.dataclass(frozen=True)
class ModalTruth:
    """A discrete modal system x_{k+1} = A x_k + B u_k, y_k = C x_k (no feed-through).

    Attributes:
        frequency_hz: (n_modes,) natural frequencies; damping_ratio: (n_modes,).
        A: (2n, 2n); B: (2n, n_in); C: (n_out, 2n) — discrete, ZOH at dt.
        shapes: (n_out, n_modes) real mode shapes at the outputs.
        dt: sampling period (s).
    """

    frequency_hz: FloatArray
    damping_ratio: FloatArray
    A: FloatArray
    B: FloatArray
    C: FloatArray
    shapes: FloatArray
    dt: float


def modal_truth(frequency_hz: Sequence[float], damping_ratio: Sequence[float], n_out: int,
                n_in: int, dt: float = 1e-3, seed: int = 0) -> ModalTruth:
    """A modal system: mode i is ``q̈ + 2ζω q̇ + ω² q = bᵢᵀ u``, outputs ``y = Σ φᵢ qᵢ ω``.

    Outputs are scaled by ω so that every mode contributes comparably (strain-like sensors).
    """
    rng = np.random.default_rng(seed)
    f = np.asarray(frequency_hz, dtype=float)
    z = np.asarray(damping_ratio, dtype=float)
    n = f.shape[0]
    w = 2 * np.pi * f
    a = np.zeros((2 * n, 2 * n))
    b = np.zeros((2 * n, n_in))
    c = np.zeros((n_out, 2 * n))
    shapes = rng.normal(size=(n_out, n))
    for i in range(n):
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 2 * i] = -w[i] ** 2
        a[2 * i + 1, 2 * i + 1] = -2 * z[i] * w[i]
        b[2 * i + 1] = rng.normal(size=n_in)
        c[:, 2 * i] = shapes[:, i] * w[i]
    aug = np.zeros((2 * n + n_in, 2 * n + n_in))
    aug[:2 * n, :2 * n] = a * dt
    aug[:2 * n, 2 * n:] = b * dt
    e = sla.expm(aug)
    return ModalTruth(f, z, e[:2 * n, :2 * n], e[:2 * n, 2 * n:], c, shapes, dt)


@dataclasses.dataclass(frozen=True)
class SyntheticRun:
    """A simulated record: u (n_samples, n_in) measured input, y (n_samples, n_out)."""

    u: FloatArray
    y: FloatArray
    dt: float


def _filter(a: FloatArray, b: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    """y_k = C x_k with x_{k+1} = A x_k + B u_k, x_0 = 0, via the eigenbasis of A."""
    lam, v = np.linalg.eig(a)
    bm = np.linalg.solve(v, b)  # (n, n_in)
    cm = c @ v  # (n_out, n)
    y = np.zeros((u.shape[0], c.shape[0]))
    for i in range(lam.shape[0]):
        drive = u @ bm[i]
        q = ss.lfilter([0.0, 1.0], [1.0, -lam[i]], drive)  # q_k = λ q_{k-1} + drive_{k-1}
        y += np.real(np.outer(q, cm[:, i]))
    return y


def simulate(truth: ModalTruth, seconds: float, *, seed: int = 1,
             process_noise: float = 0.1, output_noise: float = 0.05) -> SyntheticRun:
    """White unit-variance inputs u; unmeasured white process noise on the same input paths
    (std ``process_noise``); white output noise with ``output_noise`` × the output's RMS."""
    rng = np.random.default_rng(seed)
    n = round(seconds / truth.dt)
    n_in = truth.B.shape[1]
    u = rng.normal(size=(n, n_in))
    drive = u + process_noise * rng.normal(size=(n, n_in))
    y = _filter(truth.A, truth.B, truth.C, drive)
    rms = np.sqrt(np.mean(y**2, axis=0))
    y = y + output_noise * rms[None, :] * rng.normal(size=y.shape)
    return SyntheticRun(u, y, truth.dt)

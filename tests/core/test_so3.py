"""Rotations (blade_model.so3): the cross-product matrix, the exponential map against scipy's
expm, its left Jacobian against complex-step derivatives."""

from __future__ import annotations

import numpy as np

from blade_model.so3 import expm_so3, left_jacobian, tilde

H = 1e-30


def test_so3_helpers() -> None:
    rng = np.random.default_rng(3)
    phi = rng.normal(size=3)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(tilde(a) @ b, np.cross(a, b), rtol=1e-15)
    rot = expm_so3(phi)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    import scipy.linalg as sla

    np.testing.assert_allclose(rot, sla.expm(tilde(phi)), rtol=1e-13)
    # exp((φ+δ)~) ≈ exp((J_l δ)~) exp(φ̃) — the left Jacobian, via complex step per column
    num = np.stack([expm_so3(phi + 1j * H * np.eye(3)[i]).imag / H for i in range(3)], -1)
    for i in range(3):
        expected = tilde(left_jacobian(phi)[:, i]) @ rot
        np.testing.assert_allclose(num[:, :, i], expected, rtol=1e-12, atol=1e-14)
    # series branch near zero agrees with the closed form
    small = np.array([1e-6, -2e-6, 3e-6])
    np.testing.assert_allclose(expm_so3(small), sla.expm(tilde(small)), rtol=1e-15, atol=1e-18)

"""Recovery of the deformed line (blade_model.kinematics): the tip rotation's sensitivity to
the curvatures against complex-step derivatives (what the dead tip loads' Jacobian uses)."""

from __future__ import annotations

import numpy as np

from blade_model.kinematics import tip_rotation_and_sensitivity

H = 1e-30


def test_dead_load_tip_sensitivity_against_complex_step() -> None:
    rng = np.random.default_rng(5)
    n = 6
    dl = np.full(n, 0.3)
    kappa = rng.normal(size=(n, 3))
    vecs = rng.normal(size=(2, 3))
    _, dq = tip_rotation_and_sensitivity(dl, kappa, vecs)
    for k in range(n):
        for i in range(3):
            kc = kappa.astype(complex)
            kc[k, i] += 1j * H
            qc, _ = tip_rotation_and_sensitivity(dl, kc, vecs)
            np.testing.assert_allclose(dq[k][:, :, i], qc.imag / H, rtol=1e-12, atol=1e-14)

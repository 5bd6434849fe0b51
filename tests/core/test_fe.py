"""The FE equations (blade_model.fe, Eqs. 13-16): the analytic Jacobians of Eq. (15) against
complex-step derivatives (exact to round-off)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from blade_model.blade import load_blade
from blade_model.fe import Discretization, assemble_jacobians, assembled_residual, discretize

H = 1e-30
N_EL, N_ACT = 5, 3


@pytest.fixture(scope="module")
def setup() -> dict[str, NDArray[np.float64]]:
    rng = np.random.default_rng(42)
    return {
        "x": rng.normal(size=12 * N_EL) * 3,
        "xdot": rng.normal(size=12 * N_EL),
        "root": rng.normal(size=6),
        "tip": rng.normal(size=6),
        "w": rng.normal(size=(N_EL, 6)),
        "ua": rng.normal(size=N_ACT) * 100,
        "uad": rng.normal(size=N_ACT) * 1e3,
    }


@pytest.fixture(scope="module")
def disc() -> Discretization:
    """A fully coupled section (random SPD flexibility, mass offset) with actuators."""
    rng = np.random.default_rng(7)
    blade = load_blade("table1")
    a = rng.normal(size=(6, 6)) * 1e-3
    flex = a @ a.T + 1e-4 * np.eye(6)
    sec = dataclasses.replace(blade.section, flexibility=flex,
                              mass_center_offset=np.array([0.0, 0.02, -0.01]),
                              inertia=np.array([[0.1, 0, 0], [0, 0.01, 0.002], [0, 0.002, 0.05]]))
    act = rng.normal(size=(N_EL, 6, N_ACT)) * 1e-5
    return discretize(blade, N_EL, act, [sec] * N_EL)


def _complex_step(fun: Callable[[NDArray[np.complex128]], NDArray[np.generic]],
                  x0: NDArray[np.float64]) -> NDArray[np.float64]:
    cols = []
    for i in range(x0.size):
        dx = np.zeros(x0.size, dtype=complex)
        dx[i] = 1j * H
        cols.append(np.asarray(fun(x0.astype(complex) + dx.reshape(x0.shape))).imag / H)
    return np.stack(cols, axis=-1)


def _res(disc: Discretization, s: dict[str, NDArray[np.float64]], **kw: object) -> NDArray[
        np.generic]:
    args: dict[str, object] = {"x": s["x"], "root": s["root"], "tip": s["tip"],
                               "x_dot": s["xdot"], "w": s["w"], "ua": s["ua"],
                               "ua_dot": s["uad"]}
    args.update(kw)
    return assembled_residual(disc, args.pop("x"), args.pop("root"), args.pop("tip"),  # type: ignore[arg-type]
                              **args)  # type: ignore[arg-type]


def test_jacobians_against_complex_step(disc: Discretization,
                                        setup: dict[str, NDArray[np.float64]]) -> None:
    from blade_model.fe import nodal_values

    s = setup
    jac = assemble_jacobians(disc, nodal_values(disc, s["x"], s["root"], s["tip"]), s["ua"])
    checks = {
        "X": (jac.X.toarray(), lambda z: _res(disc, s, x=z), s["x"]),
        "Xdot": (jac.Xdot.toarray(), lambda z: _res(disc, s, x_dot=z), s["xdot"]),
        "w": (jac.w.toarray(), lambda z: _res(disc, s, w=z.reshape(N_EL, 6)), s["w"].ravel()),
        "ua": (jac.ua, lambda z: _res(disc, s, ua=z), s["ua"]),
        "ua_dot": (jac.ua_dot, lambda z: _res(disc, s, ua_dot=z), s["uad"]),
        "tip": (jac.tip, lambda z: _res(disc, s, tip=z), s["tip"]),
        "tip_dot": (jac.tip_dot, lambda z: _res(disc, s, tip_dot=z), np.zeros(6)),
    }
    for name, (analytic, fun, x0) in checks.items():
        numeric = _complex_step(fun, x0)
        scale = max(np.abs(numeric).max(), 1e-300)
        err = np.abs(analytic - numeric).max() / scale
        assert err < 1e-13, f"d f/d {name}: relative error {err:.2e}"
        assert np.abs(numeric).max() > 0 or name == "tip_dot"

"""Closed-form frequencies of a uniform cantilever (not the Table 1 blade)."""

from __future__ import annotations

import numpy as np
import pytest

from blade_model.blade import blade_from_dict
from blade_model.fe import discretize
from blade_model.linear import linearize
from blade_model.modal import compute_modes
from blade_model.steady import solve_steady

EA, GJ, EI2, EI3 = 2.0e8, 5.0e3, 1.0e4, 2.0e5
MU, I11, L = 10.0, 0.05, 2.0
BETA = (1.8751, 4.6941, 7.8548)  # the rounded Euler-Bernoulli roots


@pytest.fixture(scope="module")
def modes() -> object:
    blade = blade_from_dict({
        "name": "closed-form-cantilever", "span": L, "elements": 200,
        "section": {
            "stiffness": {"EA": EA, "GA2": 1e13, "GA3": 1e13, "GJ": GJ, "EI2": EI2, "EI3": EI3},
            "mass_per_length": MU,
            "inertia": {"I11": I11, "I22": 1e-9, "I33": 1e-9},
        },
    })
    disc = discretize(blade)
    return compute_modes(linearize(solve_steady(disc, blade.motion)), 40)


def _check(modes: object, label: str, expected: float) -> None:
    got = modes.frequency_rad_s[modes.index_of(label)]  # type: ignore[attr-defined]
    assert got == pytest.approx(expected, rel=1e-3), (label, got, expected)


def test_euler_bernoulli_bending_both_planes(modes: object) -> None:
    for k, beta in enumerate(BETA, 1):
        _check(modes, f"bf{k}", beta**2 * np.sqrt(EI2 / (MU * L**4)))
        _check(modes, f"bc{k}", beta**2 * np.sqrt(EI3 / (MU * L**4)))


def test_uniform_torsion(modes: object) -> None:
    for k in (1, 2, 3):
        _check(modes, f"tors{k}", (2 * k - 1) * np.pi / 2 * np.sqrt(GJ / (I11 * L**2)))


def test_axial(modes: object) -> None:
    for k in (1, 2):
        _check(modes, f"ext{k}", (2 * k - 1) * np.pi / 2 * np.sqrt(EA / (MU * L**2)))

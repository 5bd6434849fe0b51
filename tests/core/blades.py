"""Variants of the Table 1 blade shared by the linear and modal tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from blade_model.blade import Blade, load_blade
from blade_model.fe import discretize
from blade_model.steady import Loads, SteadyState, solve_steady


def coupled_blade() -> Blade:
    """Table 1 blade with bending-extension and shear-torsion couplings and a mass offset."""
    blade = load_blade("table1")
    flex = blade.section.flexibility.copy()
    flex[0, 4] = flex[4, 0] = 0.3 * np.sqrt(flex[0, 0] * flex[4, 4])  # extension-flap
    flex[1, 3] = flex[3, 1] = 0.2 * np.sqrt(flex[1, 1] * flex[3, 3])  # shear-torsion
    sec = dataclasses.replace(blade.section, flexibility=flex,
                              mass_center_offset=np.array([0.0, 0.05, 0.0]),
                              inertia=np.diag([0.1, 1e-4, 3e-3]))  # I33 > μ ξ2²
    return dataclasses.replace(blade, section=sec)


def steady(blade: Blade, loads: Loads | None = None, omega: float = 0.0) -> SteadyState:
    motion = blade.motion.replace(np.array([0.0, 0.0, omega]))
    return solve_steady(discretize(blade, 8), motion, loads)

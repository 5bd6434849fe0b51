"""Prints the figures behind the core's acceptance criteria (issues: core / Table 2, ATR /
control design), so closing notes and docs quote a script, not a memory.

    python bench/acceptance_core.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from scipy.optimize import brentq

from blade_model.blade import blade_from_dict, load_blade
from blade_model.control import DesignParameters, controllability, design, spillover
from blade_model.fe import discretize
from blade_model.linear import linearize
from blade_model.modal import compute_modes
from blade_model.plant import build_plant
from blade_model.steady import Loads, solve_steady
from blade_model.validation import TABLE2_CASES, blade_modes, mode_label, paper_tables, table3


def table2() -> None:
    t2 = paper_tables()["table2_frequencies_rad_s"]
    blade = load_blade("table1")
    for n, col, name in ((10, 0, "present (10 el.)"), (80, 1, "exact (80 el.)")):
        worst = 0.0
        for key, _l, om, v in TABLE2_CASES:
            m = blade_modes(blade, n, om, v)
            for mode, vals in t2[key].items():
                got = m.frequency_rad_s[m.index_of(mode_label(mode))]
                worst = max(worst, abs(got / vals[col] - 1) * 100)
        print(f"Table 2 vs paper {name}: worst |diff| = {worst:.4f} %")


def convergence() -> None:
    blade = load_blade("table1")
    beta = [brentq(lambda b: np.cos(b) * np.cosh(b) + 1, (k - .5) * np.pi - 1,
                   (k - .5) * np.pi + 1) for k in (1, 2, 3)]
    w0 = np.sqrt(2e4 / (0.75 * 16.0**4))
    exact = {f"bf{k + 1}": b**2 * w0 for k, b in enumerate(beta)}
    exact["tors1"] = np.pi / 2 * np.sqrt(1e4 / (0.1 * 256))
    grid = (10, 20, 40, 80, 160)
    errs = {c: [] for c in exact}
    for n in grid:
        m = blade_modes(blade, n, 0.0, 0.0, count=10)
        for c, ref in exact.items():
            errs[c].append(abs(m.frequency_rad_s[m.index_of(c)] / ref - 1))
    for c, e in errs.items():
        orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        print(f"convergence {c}: errors {', '.join(f'{x:.2e}' for x in e)}; orders "
              f"{', '.join(f'{o:.3f}' for o in orders)}")


def closed_forms() -> None:
    ea, gj, ei2, ei3, mu, i11, span = 2e8, 5e3, 1e4, 2e5, 10.0, 0.05, 2.0
    blade = blade_from_dict({"name": "cf", "span": span, "elements": 200, "section": {
        "stiffness": {"EA": ea, "GA2": 1e13, "GA3": 1e13, "GJ": gj, "EI2": ei2, "EI3": ei3},
        "mass_per_length": mu, "inertia": {"I11": i11, "I22": 1e-9, "I33": 1e-9}}})
    m = compute_modes(linearize(solve_steady(discretize(blade), blade.motion)), 40)
    worst = 0.0
    for k, b in enumerate((1.8751, 4.6941, 7.8548), 1):
        for cls, ei in (("bf", ei2), ("bc", ei3)):
            ref = b**2 * np.sqrt(ei / (mu * span**4))
            worst = max(worst, abs(m.frequency_rad_s[m.index_of(f"{cls}{k}")] / ref - 1))
    for k in (1, 2, 3):
        ref = (2 * k - 1) * np.pi / 2 * np.sqrt(gj / (i11 * span**2))
        worst = max(worst, abs(m.frequency_rad_s[m.index_of(f"tors{k}")] / ref - 1))
    for k in (1, 2):
        ref = (2 * k - 1) * np.pi / 2 * np.sqrt(ea / (mu * span**2))
        worst = max(worst, abs(m.frequency_rad_s[m.index_of(f"ext{k}")] / ref - 1))
    print(f"closed forms at 200 elements (bf/bc 1-3, tors 1-3, ext 1-2): worst |diff| = "
          f"{100 * worst:.4f} %")


def large_deflection() -> None:
    blade = load_blade("table1")
    d = discretize(blade, 40)
    ss = solve_steady(d, blade.motion, Loads(tip_moment=np.array([0, 2 * np.pi * 2e4 / 16, 0])))
    print(f"full circle: |tip position| / L = "
          f"{np.linalg.norm(ss.reference_line().position[-1]) / 16:.2e}")
    for pl, w, u in ((1, 0.30172, -0.05643), (2, 0.49346, -0.16064)):
        ss = solve_steady(d, blade.motion, Loads(tip_force=np.array([0, 0, pl * 2e4 / 256])))
        t = ss.reference_line().displacement[-1] / 16
        print(f"elastica PL^2/EI={pl}: w/L {t[2]:.5f} ({100 * (t[2] / w - 1):+.3f} %), "
              f"u/L {t[0]:.5f} ({100 * (t[0] / u - 1):+.3f} %)")
    zmax = 0.0
    for n in (10, 40, 80):
        m = compute_modes(linearize(solve_steady(discretize(blade, n), blade.motion)))
        zmax = max(zmax, float(np.abs(m.damping_ratio).max()))
    print(f"non-rotating Table 1 blade, N = 10/40/80, all modes: max |zeta| = {zmax:.2e}")


def atr() -> None:
    rows = table3()
    z = max(abs(r.diff_pct) for r in rows if r.omega == 0 and r.index <= 8)
    r72 = [r for r in rows if r.omega == 72]
    w72 = max(abs(r.diff_pct) for r in r72[:6])
    order = [r.ours_class_at_index for r in r72[:6]]
    print(f"Table 3: 0 rad/s first 8 worst {z:.3f} %; 72 rad/s first 6 worst {w72:.3f} %, "
          f"order {order}")
    plant = build_plant(load_blade("atr"))
    print(f"ATR steady root tension at 72 rad/s: {plant.steady.nodal[0, 0]:.1f} N; "
          f"min uncorrected damping ratio {plant.modes.damping_ratio.min():.3e}")
    sweep = []
    for om in np.linspace(0, 72, 7):
        c = controllability(build_plant(load_blade("atr"), np.array([0, 0, om])), 6)
        sweep.append(c.measure[c.classes.index("bf1")])
    c72 = controllability(plant, 13)
    ps = c72.per_station[c72.classes.index("bf1")]
    print("bf1 controllability 0..72 rad/s: " + ", ".join(f"{x:.2e}" for x in sweep)
          + f"; per station at 72 (root first): {', '.join(f'{x / ps.max():.3f}' for x in ps)}")
    des = design(plant)
    print("closed loop (13-mode, 1 kHz): " + ", ".join(
        f"{c} {zz:.4f}" for c, zz in zip(des.kept.classes, des.closed_loop_damping,
                                         strict=True)))
    for zs in (0.0, 0.008):
        d = des if zs == 0 else design(plant, DesignParameters(structural_damping=zs))
        s = spillover(d, plant)
        print(f"spillover, full plant, zeta_s = {zs}: worst damping {s.worst_damping_ratio:.5f}"
              f" at {s.worst_damping_frequency_hz:.1f} Hz, spectral radius {s.spectral_radius:.7f}")


if __name__ == "__main__":
    table2()
    convergence()
    closed_forms()
    large_deflection()
    atr()

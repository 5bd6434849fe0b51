"""Calibrate the ATR-equivalent uniform blade to the paper's Table 3 (0 rad/s column).

The paper's ATR cross-sectional data are not published. This script fits the five stiffness
values that the 0 rad/s frequencies determine — EI2, EI3, GJ, GA2, GA3 — with the paper's own
12-element discretization, to all 11 modes of Table 3's 0 rad/s column (least squares on the
log of the frequency ratios). Everything else is fixed beforehand from the paper's geometry
and its Fig. 5 / Table 4 (see the comments in ``blade_model/blades/atr.yaml``). The 72 rad/s
column is not used: it is the independent check (``blade validate`` prints both).

    python scripts/calibrate_atr.py        # prints the fitted values and both columns
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from blade_model.blade import Blade, blade_from_dict, load_blade
from blade_model.validation import blade_modes, paper_tables

FIT = ("EI2", "EI3", "GJ", "GA2", "GA3")


def with_stiffness(base: Blade, values: dict[str, float]) -> Blade:
    data = dict(base.data)
    section = dict(data["section"])
    stiffness = dict(section["stiffness"])
    stiffness.update(values)
    section["stiffness"] = stiffness
    data["section"] = section
    return blade_from_dict(data, "calibration")


def frequencies(blade: Blade, omega: float) -> dict[str, float]:
    modes = blade_modes(blade, 12, omega, 0.0, count=16)
    return dict(zip(modes.classes, (float(w) for w in modes.frequency_rad_s), strict=True))


def main() -> None:
    base = load_blade("atr")  # everything but the fitted values comes from the file
    t3 = paper_tables()["table3_atr_frequencies"]
    target = t3["omega0"]

    def residual(p: np.ndarray) -> np.ndarray:
        f = frequencies(with_stiffness(base, dict(zip(FIT, np.exp(p), strict=True))), 0.0)
        return np.array([np.log(f.get(cls, 1e9) / w) for cls, _hz, w in target])

    start = np.log([float(base.data["section"]["stiffness"][k]) for k in FIT])
    sol = least_squares(residual, start, diff_step=1e-4)
    fitted = dict(zip(FIT, np.exp(sol.x), strict=True))
    print("fitted stiffness (4 significant digits, as in atr.yaml):")
    for k, v in fitted.items():
        print(f"  {k}: {v:.4g}")
    blade = with_stiffness(base, {k: float(f"{v:.4g}") for k, v in fitted.items()})
    for omega, col in ((0.0, "omega0"), (72.0, "omega72")):
        f = frequencies(blade, omega)
        print(f"\n{omega:g} rad/s ({'fitted' if omega == 0 else 'independent check'})")
        for cls, _hz, w in t3[col]:
            got = f.get(cls, float("nan"))
            diff = 100 * (got / w - 1)
            print(f"  {cls:<6} paper {w:>8.2f}  ours {got:>8.2f}  diff {diff:+6.2f} %")


if __name__ == "__main__":
    main()

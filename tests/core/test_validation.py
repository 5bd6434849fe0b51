"""The paper's tables (blade_model.validation): Table 2 and its convergence to the exact
values, both columns of Table 3."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq

from blade_model.blade import load_blade
from blade_model.validation import TABLE2_CASES, blade_modes, mode_label, table3


def _ours(elements: int) -> dict[tuple[str, str], float]:
    blade = load_blade("table1")
    out = {}
    for key, _label, om, v in TABLE2_CASES:
        modes = blade_modes(blade, elements, om, v, count=12)
        for cls, w in zip(modes.classes, modes.frequency_rad_s, strict=True):
            out[key, cls] = float(w)
    return out


def test_table2_present_column_10_elements(paper: dict[str, Any]) -> None:
    """Every one of the 11 'present: 10 elem' values within 0.05 % (4-digit rounding)."""
    ours = _ours(10)
    t2 = paper["table2_frequencies_rad_s"]
    checked = 0
    for key, _label, _om, _v in TABLE2_CASES:
        for name, (present, _exact, _pct) in t2[key].items():
            got = ours[key, mode_label(name)]
            assert got == pytest.approx(present, rel=5e-4), (key, name, got, present)
            checked += 1
    assert checked == 11


def test_table2_exact_column_80_elements(paper: dict[str, Any]) -> None:
    """With 80 elements every 'exact' value (Hodges & Rutkowski) within 0.5 %."""
    ours = _ours(80)
    t2 = paper["table2_frequencies_rad_s"]
    for key, _label, _om, _v in TABLE2_CASES:
        for name, (_present, exact, _pct) in t2[key].items():
            got = ours[key, mode_label(name)]
            assert got == pytest.approx(exact, rel=5e-3), (key, name, got, exact)


def _euler_bernoulli_roots(count: int) -> list[float]:
    """Roots of cos β cosh β = −1 (clamped-free Euler-Bernoulli beam)."""
    f = lambda b: np.cos(b) * np.cosh(b) + 1  # noqa: E731
    return [brentq(f, (k - 0.5) * np.pi - 1.0, (k - 0.5) * np.pi + 1.0)
            for k in range(1, count + 1)]


def test_convergence_is_second_order() -> None:
    """N = 10, 20, 40, 80, 160 against closed forms: error ratio ≈ 4 per halving."""
    blade = load_blade("table1")
    ei, gj, mu, i11, span = 2e4, 1e4, 0.75, 0.1, 16.0
    beta = _euler_bernoulli_roots(3)
    exact = {f"bf{k + 1}": b**2 * np.sqrt(ei / (mu * span**4)) for k, b in enumerate(beta)}
    exact |= {f"tors{k}": (2 * k - 1) * np.pi / 2 * np.sqrt(gj / (i11 * span**2))
              for k in (1, 2)}
    errors: dict[str, list[float]] = {k: [] for k in exact}
    grid = (10, 20, 40, 80, 160)
    for n in grid:
        modes = blade_modes(blade, n, 0.0, 0.0, count=10)
        for cls, ref in exact.items():
            errors[cls].append(abs(modes.frequency_rad_s[modes.index_of(cls)] - ref) / ref)
    for cls, errs in errors.items():
        orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(np.abs(orders - 2.0) < 0.1), (cls, orders)


def test_table3_both_columns() -> None:
    rows = table3()
    zero = [r for r in rows if r.omega == 0.0]
    rot = [r for r in rows if r.omega == 72.0]
    assert len(zero) == len(rot) == 11
    for r in zero[:8]:  # the fitted column: first 8 within 3 %
        assert abs(r.diff_pct) < 3.0, r
    for r in rot[:6]:  # the independent check: first 6 within 5 %, paper's class order
        assert abs(r.diff_pct) < 5.0, r
        assert r.ours_class_at_index == r.paper_class
    assert [r.ours_class_at_index for r in rot[:6]] == ["bf1", "bc1", "bf2", "tors1", "bf3",
                                                        "bc2"]

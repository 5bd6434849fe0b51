"""The ATR's identified damping against the design: a 60 s closed-loop run of the ATR (linear
plant, ζs = 0.008) and a 60 s open-loop baseline, identified input–output (w → us) and
compared with the design.

Direct-call loop (the same plant, estimator and LQR classes the nodes run); the ROS
recording path is covered by test_report.py and `blade analyze` on `blade loop --record`.
"""

from __future__ import annotations

import pytest

from blade_analysis.compute import analyze
from blade_analysis.recording import RunData
from blade_analysis.tables import mode_rows
from blade_loop.direct import run_direct
from blade_model.control import Design
from blade_model.plant import Plant

from .conftest import NOISE

UP_TO_BC2 = ("bf1", "bc1", "bf2", "tors1", "bf3", "bc2")


@pytest.mark.slow
def test_closed_and_open_loop_damping_60s(atr_plant: Plant, atr_design_zs008: Design) -> None:
    closed = run_direct(atr_plant, atr_design_zs008, 60_000, 7, noise=NOISE)
    opened = run_direct(atr_plant, atr_design_zs008, 60_000, 8, open_loop=True, noise=NOISE)
    assert closed.clamp_count == 0
    assert abs(closed.ua).max() < 1500.0
    an = analyze(RunData.from_loop(closed, 1e-3, open_loop=False),
                 RunData.from_loop(opened, 1e-3, open_loop=True),
                 plant=atr_plant, design=atr_design_zs008)
    for key, z_tol, f_tol in (("closed io", 0.15, 0.01), ("open io", 0.20, 0.01)):
        rows = {r["class"]: r for r in mode_rows(an, key) if r["class"] is not None}
        for cls in UP_TO_BC2:
            assert cls in rows, f"{key}: {cls} not identified (found {sorted(rows)})"
            r = rows[cls]
            ef = r["frequency_hz"] / r["predicted_frequency_hz"] - 1
            ez = r["damping_ratio"] / r["predicted_damping_ratio"] - 1
            assert abs(ef) < f_tol, f"{key} {cls}: f {r['frequency_hz']:.3f} Hz ({ef:+.2%})"
            assert abs(ez) < z_tol, f"{key} {cls}: ζ {r['damping_ratio']:.5f} ({ez:+.1%})"
            if key == "open io":
                assert r["predicted_damping_ratio"] == pytest.approx(0.008)

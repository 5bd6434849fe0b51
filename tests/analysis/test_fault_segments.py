"""A run with a fault: `blade analyze` identifies before and after it apart (issue 25 item 3).

The ATR's ζs = 0.008 design in the direct-call loop, the controller switched off halfway
(``controller:off@T``): before the fault the loop's damping is the closed loop's, after it
the plant's own. The references are the two loops' poles (`blade_analysis.predict.loop_model`:
the sampled closed loop with the design's controller, and the plant without one), not the
identification; the tolerance is the identification's (12 s of ambient response,
output-only).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blade_analysis import compute, tables
from blade_analysis.figures import time_histories
from blade_analysis.identify import Settings
from blade_analysis.page import report_page
from blade_analysis.predict import loop_model
from blade_analysis.recording import RunData, loop_info
from blade_loop.direct import run_direct
from blade_loop.faults import parse_fault
from blade_model.control import Design
from blade_model.plant import Plant

from .conftest import NOISE

ONSET_S = 12.0
FAST = Settings(max_order=60, segments=2, ssi_max_order=60)


@pytest.fixture(scope="module")
def faulted(atr_plant: Plant, atr_design_zs008: Design) -> RunData:
    spec = f"controller:off@{ONSET_S:g}"
    fault = parse_fault(spec, 24, 24)
    res = run_direct(atr_plant, atr_design_zs008, round(2 * ONSET_S / 1e-3) + 2000, 5,
                     noise=NOISE, faults=[fault])
    meta = {"plant": "linear", "structural_damping": "0.008", "seed": "5",
            "design_digest": atr_design_zs008.digest, "faults": spec}
    return RunData.from_loop(res, 1e-3, open_loop=False, loop=meta)


def test_faults_are_read_from_the_run_metadata_with_their_onsets(faulted: RunData) -> None:
    bad = dataclasses.replace(faulted, metadata={"blade_run": {
        "loop.faults": "gain:0.5@3; controller:off@1;actuator:dead:1@soon"}})
    inf = loop_info(bad)
    assert inf.faults == (("controller:off@1", 1.0), ("gain:0.5@3", 3.0))
    assert any("actuator:dead:1@soon" in n and "not marked" in n for n in inf.notes)
    assert "faults controller:off@1; gain:0.5@3" in inf.describe()


# slow since the default run's 6 min budget; covered there by the faulted run and its segments:
# test_faults_are_read_from_the_run_metadata_with_their_onsets
@pytest.mark.slow
def test_before_and_after_the_fault_have_the_closed_and_the_open_loops_damping(
        faulted: RunData, atr_plant: Plant, atr_design_zs008: Design) -> None:
    an = compute.analyze(faulted, plant=atr_plant, design=atr_design_zs008, settings=FAST)
    fs = an.faults
    assert fs is not None
    assert fs.before == (0.0, ONSET_S)
    assert fs.after == (ONSET_S + compute.FAULT_SETTLE_S, faulted.duration_s)
    des = atr_design_zs008
    closed = loop_model(atr_plant, des, "linear", 0.008, 1e-3, des.params.modes, des.filter)
    opened = loop_model(atr_plant, None, "linear", 0.008, 1e-3, des.params.modes, des.filter)
    rows = {r["class"]: r for r in tables.fault_rows(an)}
    err_before, err_after = [], []
    assert an.predictions is not None
    for c in an.predictions.closed_classes:
        r = rows.get(c)
        if r is None or r["before_damping_ratio"] is None or r["after_damping_ratio"] is None:
            continue
        zc, zo = closed.physical[c].damping_ratio, opened.physical[c].damping_ratio
        if zc < 2 * zo:  # a mode the design does not damp: before and after alike
            continue
        # every damped design mode loses its damping at the fault ...
        assert r["after_damping_ratio"] < 0.5 * r["before_damping_ratio"], (c, r)
        err_before.append(abs(r["before_damping_ratio"] - zc) / zc)
        err_after.append(abs(r["after_damping_ratio"] - zo) / zo)
    # ... and the two segments have the two loops' damping: the median error is the
    # method's on 12 s of ambient response (a single mode, e.g. bc1 at ζ = 0.05 over 12 s,
    # can be off by 2-4 of its standard errors)
    assert len(err_before) >= 6, rows
    assert np.median(err_before) < 0.2, err_before
    assert np.median(err_after) < 0.25, err_after
    doc = tables.json_summary(an)["faults"]
    assert doc["faults"] == [{"spec": f"controller:off@{ONSET_S:g}", "onset_s": ONSET_S}]
    assert doc["modes"] == tables.fault_rows(an)
    page = report_page(an, [])
    assert "Before and after the faults" in page
    assert "controller:off@12 (from 12 s)" in page


# slow since the default run's 6 min budget; covered there by the faulted run and its segments:
# test_faults_are_read_from_the_run_metadata_with_their_onsets
@pytest.mark.slow
def test_a_segment_too_short_is_not_identified_and_says_so(
        faulted: RunData, atr_plant: Plant, atr_design_zs008: Design) -> None:
    late = dataclasses.replace(faulted, metadata={"blade_run": {
        **faulted.metadata["blade_run"], "loop.faults": f"gain:0.5@{faulted.duration_s - 5:g}"}})
    an = compute.analyze(late, plant=atr_plant, design=atr_design_zs008, settings=FAST)
    assert an.faults is not None
    assert set(an.faults.identified) == {"before"}
    assert any(n.startswith("after the faults: 3 s") for n in an.faults.notes), an.faults.notes


def test_the_time_histories_mark_the_onset(faulted: RunData) -> None:
    fig = time_histories(None, faulted, faults=[("controller:off@12", ONSET_S)])
    lines = [ln for ax in fig.axes for ln in ax.get_lines()
             if len(ln.get_xdata()) == 2 and np.allclose(ln.get_xdata(), ONSET_S)]
    assert len(lines) == 1  # the whole-run panel (the first second is before the onset)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "fault controller:off@12" in texts

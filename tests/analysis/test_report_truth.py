"""What the report compares with, and what identification may read (issue: 'predicted' is
not the loop that ran).

Acceptance 1: no identification path reads the disturbance w or the plant state, except the
simulation check (input–output from w), labelled as such. Guarded two ways: a run whose w
and plant state raise on access from anywhere but the simulation check, and the measured
identification unchanged when w and the plant state are replaced by garbage.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_analysis import compute, tables
from blade_analysis.identify import Settings, identify_io, identify_output_only
from blade_analysis.recording import RunData
from blade_loop.direct import LoopResult
from blade_model.control import Design
from blade_model.plant import Plant

FAST = Settings(max_order=60, segments=2, ssi_max_order=60)
ALLOWED = {"_simulation_check"}  # the only reader of w (labelled in the report and JSON)


class GuardedRun(RunData):
    """A run whose disturbance and plant state fail the test when read from anywhere but
    the simulation check."""

    reads: list[str]

    def __getattribute__(self, name: str) -> Any:
        if name in ("w", "node_states"):
            caller = sys._getframe(1).f_code.co_name
            if caller not in ALLOWED:
                msg = f"identification path {caller}() read run.{name}"
                raise AssertionError(msg)
        return super().__getattribute__(name)


def _guarded(run: RunData) -> GuardedRun:
    return GuardedRun(**{f.name: getattr(run, f.name) for f in dataclasses.fields(RunData)})


@pytest.fixture(scope="module")
def runs(short_runs: tuple[LoopResult, LoopResult]) -> tuple[RunData, RunData]:
    closed, opened = short_runs
    meta = {"plant": "linear", "structural_damping": "0.008", "seed": "3"}
    return (RunData.from_loop(closed, 1e-3, open_loop=False, loop=meta),
            RunData.from_loop(opened, 1e-3, open_loop=True, loop=meta))


def test_identification_reads_no_disturbance_or_plant_state(
        runs: tuple[RunData, RunData], atr_plant: Plant, atr_design_zs008: Design,
        monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[str, str, bool]] = []
    real_io, real_oo = identify_io, identify_output_only
    closed, opened = runs

    def spy_io(y: np.ndarray, u: np.ndarray, *a: Any, **k: Any) -> Any:
        caller = sys._getframe(1).f_code.co_name
        calls.append(("io", caller, any(np.shares_memory(u, r.w) for r in runs
                                        if r.w is not None)))
        return real_io(y, u, *a, **k)

    def spy_oo(y: np.ndarray, *a: Any, **k: Any) -> Any:
        caller = sys._getframe(1).f_code.co_name
        calls.append(("output-only", caller, any(np.shares_memory(y, r.us) for r in runs)))
        return real_oo(y, *a, **k)

    monkeypatch.setattr(compute, "identify_io", spy_io)
    monkeypatch.setattr(compute, "identify_output_only", spy_oo)
    an = compute.analyze(_guarded(closed), _guarded(opened), plant=atr_plant,
                        design=atr_design_zs008, settings=FAST)
    assert {c[0] for c in calls} == {"io", "output-only"}
    for method, caller, from_own_data in calls:
        assert from_own_data  # output-only from us, io from w
        if method == "io":
            assert caller in ALLOWED, f"identify_io (reads w) called from {caller}()"
    doc = tables.json_summary(an)
    assert doc["modes"]
    assert all(m["method"] == "output-only" for m in doc["modes"])
    assert doc["input"] == "measured sensor voltages only"
    assert "disturbance" in doc["simulation_check"]["input"]
    assert "simulation check" in an.provenance["identification"]

    # the measured identification does not change when w and the plant state are garbage
    rng = np.random.default_rng(0)

    def scrambled(r: RunData) -> RunData:
        assert r.w is not None
        assert r.node_states is not None
        return dataclasses.replace(r, w=rng.standard_normal(r.w.shape) * r.w.std(),
                                   node_states=rng.standard_normal(r.node_states.shape))

    again = compute.analyze(scrambled(closed), scrambled(opened), plant=atr_plant,
                           design=atr_design_zs008, settings=FAST)
    for key, res in an.identified.items():
        got = again.identified[key]
        f0 = [m.frequency_hz for m in res.modes]
        f1 = [m.frequency_hz for m in got.modes]
        if key.endswith(compute.SIMULATION_CHECK):
            assert f0 != f1  # this test would see a path that reads w
        else:
            assert f0 == f1, f"{key} depends on the disturbance or the plant state"
            assert [m.damping_ratio for m in res.modes] == [m.damping_ratio for m in got.modes]


def test_the_loop_that_ran_labels_every_mode_below_nyquist(atr_plant: Plant,
                                                          atr_design_zs008: Design) -> None:
    """Each physical mode below Nyquist has its own pole of the sampled closed loop, next to
    the design's figure for design modes (bf5 included); estimator poles are labelled."""
    from blade_analysis.predict import loop_model

    loop = loop_model(atr_plant, atr_design_zs008, "linear", 0.008, 1e-3,
                      atr_design_zs008.params.modes)
    below = [c for c, f in zip(atr_plant.modes.classes, atr_plant.modes.frequency_hz,
                               strict=True) if f < 500.0]
    assert set(loop.physical) == set(below)
    for i, cls in enumerate(atr_design_zs008.kept.classes):
        p = loop.physical[cls]
        f_d = atr_design_zs008.closed_loop_freq[i] / (2 * np.pi)
        assert p.frequency_hz == pytest.approx(f_d, rel=0.02), cls
    assert any(p.kind == "estimator" for p in loop.poles)
    residual = [c for c in below if c not in atr_design_zs008.kept.classes]
    for cls in residual:  # the residual modes keep (about) ζs
        assert loop.physical[cls].damping_ratio == pytest.approx(0.008, abs=0.004), cls
    reduced = loop_model(atr_plant, atr_design_zs008, "reduced", 0.008, 1e-3,
                         atr_design_zs008.params.modes)
    assert set(reduced.physical) == set(atr_design_zs008.kept.classes)


def test_the_recording_metadata_says_what_ran(tmp_path: Path, atr_plant: Plant,
                                              atr_design_zs008: Design) -> None:
    from blade_bringup.config import LoopConfig
    from blade_model.designfile import save_design

    f = save_design(atr_design_zs008, atr_plant.blade, tmp_path / "d.npz")
    meta = dict(m.split("=", 1) for m in LoopConfig(str(f)).recorder_parameters()["metadata"])
    assert meta["loop.plant"] == "linear"
    assert meta["loop.structural_damping"] == "0.008"  # -1 resolved: the design's
    assert meta["loop.design_digest"] == atr_design_zs008.digest
    cfg = LoopConfig(str(f), sim={"plant": "reduced", "plant_structural_damping": 0.02})
    meta = dict(m.split("=", 1) for m in cfg.recorder_parameters()["metadata"])
    assert (meta["loop.plant"], meta["loop.structural_damping"]) == ("reduced", "0.02")

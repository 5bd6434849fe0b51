"""The study table (parts, the table, resume bookkeeping) and the report, on rows made here
with known numbers."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from blade_study.errors import StudyError
from blade_study.report import summary_lines
from blade_study.store import ResultStore, read_rows
from blade_study.summary import fault_effects, identification_stats, stable_ranges

from .conftest import blade

SPEEDS = [0.9, 0.95, 1.0, 1.05, 1.1]
#: (ζs, speed ratio) → stable: at ζs 0 only 0.95 … 1.05, at 0.008 everywhere
STABLE = {(0.0, s): 0.95 <= s <= 1.05 for s in SPEEDS} | {(0.008, s): True for s in SPEEDS}


def _rows() -> list[dict[str, Any]]:
    rows = []
    for i, (zs, s) in enumerate(STABLE):
        ok = STABLE[(zs, s)]
        rows.append({"case": i, "case_id": f"id{i}", "zeta_s": zs, "speed_ratio": s,
                     "status": "ok", "error": None, "stable": ok,
                     "growth_rate": -0.01 if ok else 0.2, "cl.bf1.f_hz": 10.0,
                     "cl.bf1.zeta": 0.05, "cl.min_zeta": 0.05, "rms.F1": 1.0,
                     "pred_rms.F1": 1.1, "elapsed_s": 0.5})
    return rows


def _spec_record() -> dict[str, Any]:
    return {"study": "synthetic", "axes": {"zeta_s": [0.0, 0.008], "speed_ratio": SPEEDS},
            "fixed": {}, "compute": ["stability", "poles"]}


def test_parts_and_the_table(tmp_path: Path) -> None:
    store = ResultStore(tmp_path, "synthetic", _spec_record())
    rows = _rows()
    for r in reversed(rows):  # finished in any order
        store.append([r])
    assert len(list((tmp_path / "parts").glob("*.parquet"))) == len(rows)
    assert set(store.rows()) == {r["case_id"] for r in rows}
    store.consolidate()
    assert not list((tmp_path / "parts").glob("*.parquet"))
    assert read_rows(store.path) == rows  # in case order, every value as written
    again = dict(rows[3], status="error", error="RuntimeError: x", stable=None)
    ResultStore(tmp_path, "synthetic", _spec_record()).append([again])
    assert ResultStore(tmp_path, "synthetic", _spec_record()).rows()["id3"]["status"] == "error"


def test_a_folder_holds_one_study(tmp_path: Path) -> None:
    ResultStore(tmp_path, "synthetic", _spec_record())
    with pytest.raises(StudyError, match="holds the study 'synthetic', not 'other'"):
        ResultStore(tmp_path, "other", _spec_record())


def test_the_stable_range_along_the_sweep() -> None:
    ranges = {r.group["zeta_s"]: r for r in stable_ranges(_rows(), "speed_ratio", ["zeta_s"])}
    assert (ranges[0.0].lo, ranges[0.0].hi) == (0.95, 1.05)
    assert (ranges[0.0].below, ranges[0.0].above) == (0.9, 1.1)
    assert ranges[0.0].describe() == ("zeta_s = 0: stable for speed_ratio 0.95 … 1.05 "
                                      "(unstable at 0.9 and 1.1)")
    assert (ranges[0.008].lo, ranges[0.008].hi) == (0.9, 1.1)
    assert math.isnan(ranges[0.008].below)


def test_identification_bias_sigma_and_coverage() -> None:
    rows = []
    # truth ζ 0.05 at 20 Hz; identified +10 % with σ 0.001 (not covered) and −2 % with
    # σ 0.002 (covered); one record where the mode was not found
    for i, (z, sz) in enumerate([(0.055, 0.001), (0.049, 0.002), (math.nan, math.nan)]):
        rows.append({"case": i, "case_id": f"i{i}", "status": "ok", "cl.bf2.f_hz": 20.0,
                     "cl.bf2.zeta": 0.05, "id.dither.found": 0 if math.isnan(z) else 1,
                     "id.dither.bf2.f_hz": math.nan if math.isnan(z) else 20.2,
                     "id.dither.bf2.zeta": z, "id.dither.bf2.f_std_hz": 0.1,
                     "id.dither.bf2.zeta_std": sz})
    (st,) = identification_stats(rows, "dither")
    assert (st.found, st.records) == (2, 3)
    assert st.bias_zeta == pytest.approx((0.10 - 0.02) / 2)
    assert st.rms_zeta == pytest.approx(math.sqrt((0.10**2 + 0.02**2) / 2))
    assert st.sigma_zeta == pytest.approx((0.02 + 0.04) / 2)
    assert st.coverage_zeta == 0.5
    assert st.coverage_f == 1.0  # 0.2 Hz off with σ 0.1 Hz: at the edge of 2σ
    assert st.bias_f == pytest.approx(0.01)


def test_the_faults_effects_over_seeds(tmp_path: Path) -> None:
    rows = []
    for i, (f, seed, rms, after, trip) in enumerate([
            ("none", 1, 1.0, math.nan, None), ("none", 2, 2.0, math.nan, None),
            ("gain:0.5@5", 1, 1.5, 3.0, None), ("gain:0.5@5", 2, 2.5, 5.0, 1200)]):
        rows.append({"case": i, "case_id": f"f{i}", "status": "ok", "faults": f, "seed": seed,
                     "rms.F3": rms, "pred_rms.F3": 1.2, "clamp_count": 0,
                     "monitor_trip_step": trip, "fault_rms.F3": after,
                     "fault_onset_s": math.nan if f == "none" else 5.0})
    clean, half = fault_effects(rows)
    assert (clean.faults, clean.seeds, clean.rms, clean.trips) == ("none", 2, 1.5, 0)
    assert math.isnan(clean.after)
    assert (half.onset_s, half.rms, half.after, half.ratio) == (5.0, 2.0, 4.0, 2.75)
    assert half.trips == 1
    store = ResultStore(tmp_path, "f", {"study": "f", "axes": {"faults": ["none", "gain:0.5@5"],
                                                             "seed": [1, 2]}})
    store.append(rows)
    store.consolidate()
    lines = summary_lines(tmp_path)
    assert lines[0] == "4 cases, 4 ok"
    assert lines[-1] == "| `gain:0.5@5` | 5 | 2 | 2 | 4 | 1.2 | 2.75 | 1/2 | 0 |"


@pytest.mark.multiprocess
def test_the_report_page(tmp_path: Path, study_env: dict[str, str]) -> None:
    store = ResultStore(tmp_path, "synthetic", _spec_record())
    store.append(_rows())
    store.consolidate()
    done = blade("study", "report", str(tmp_path), env=study_env, timeout=120)
    assert done.returncode == 0, done.stderr
    page = (tmp_path / "report" / "index.html").read_text()
    assert "zeta_s = 0: stable for speed_ratio 0.95 … 1.05 (unstable at 0.9 and 1.1)" in page
    for png in ("stability.png", "damping_map.png", "rms.png"):
        assert (tmp_path / "report" / png).stat().st_size > 10_000
        assert f"src='{png}'" in page
    missing = blade("study", "report", str(tmp_path / "none"), env=study_env, timeout=60)
    assert missing.returncode == 2
    assert "no results.parquet" in missing.stderr

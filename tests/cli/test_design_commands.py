"""`blade design` / `blade controllability` / `blade validate` on the ATR: CLI contract."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from blade_cli.main import main
from blade_model.designfile import load_design


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> Any:
    code = main([*argv, "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_design_json_contract_and_file(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    out = tmp_path / "atr.npz"
    data = _json(capsys, "design", "-o", str(out))
    assert {"closed_loop", "open_loop", "worst_spillover_damping_ratio",
            "controllability"} <= set(data)
    assert len(data["closed_loop"]) == 13
    assert set(data["closed_loop"][0]) >= {"class", "frequency_hz", "damping_ratio"}
    assert data["controllability"][0]["class"] == "bf1"
    assert len(data["controllability"][0]["per_station"]) == 6
    assert data["worst_spillover_damping_ratio"] >= -0.0021
    loaded = load_design(out)
    assert loaded.digest == data["digest"]


# slow since the default run's 6 min budget; covered there by spillover:
# tests/core/test_control.py::test_spillover_on_the_full_plant; the command:
# test_design_json_contract_and_file
@pytest.mark.slow
def test_design_structural_damping_makes_spillover_stable(
        capsys: pytest.CaptureFixture[str]) -> None:
    data = _json(capsys, "design", "--structural-damping", "0.008")
    assert data["spillover"]["stable"] is True
    assert all(m["damping_ratio"] == 0.008 for m in data["open_loop"])


def test_controllability_sweep(capsys: pytest.CaptureFixture[str]) -> None:
    data = _json(capsys, "controllability", "--omega-sweep", "0:72:3", "--modes", "3")
    assert data["omega"] == [0.0, 36.0, 72.0]
    bf1 = next(m for m in data["modes"] if m["class"] == "bf1")
    assert bf1["measure"][0] > bf1["measure"][-1]


def test_design_rejects_a_blade_without_actuators(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["design", "table1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "actuators" in err


# slow since the default run's 6 min budget; covered there by Tables 3 and 4:
# tests/core/test_validation.py, tests/core/test_control.py
@pytest.mark.slow
def test_validate_has_tables_3_and_4(capsys: pytest.CaptureFixture[str]) -> None:
    data = _json(capsys, "validate", "--converged-elements", "20")
    assert len(data["table3"]) == 22
    assert len(data["table4"]) == 13


@pytest.mark.multiprocess
def test_the_loop_parser_imports_neither_the_loop_numerics_nor_rclpy() -> None:
    """`blade loop --help` stays fast: its choices come from blade_model.names."""
    import subprocess
    import sys

    code = ("import argparse, sys, blade_cli.loop_commands as m; "
            "m.register(argparse.ArgumentParser().add_subparsers()); "
            "print(sorted(k for k in sys.modules if k.split('.')[0] in "
            "('scipy', 'control', 'rclpy', 'blade_loop') "
            "or k in ('blade_model.simplant', 'blade_model.feedback')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


def test_an_unstable_design_is_refused_by_design_and_loop(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """The paper's controller without a sensor filter at zeta_s = 0: `blade design` exits 3
    naming the growing mode and its growth rate, and writes nothing; with --allow-unstable
    it writes the file; `blade loop` refuses that file unless --allow-unstable (before any
    node starts)."""
    out = tmp_path / "unstable.npz"
    argv = ["design", "--sensor-filter", "none", "--controller-modes", "13",
            "--structural-damping", "0", "-o", str(out)]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "UNSTABLE on the linear plant" in err
    assert "bf9" in err
    assert "1/s" in err
    assert "Remedies" in err
    assert not out.exists()
    assert main([*argv, "--allow-unstable"]) == 0
    assert out.exists()
    capsys.readouterr()
    assert main(["loop", "--design", str(out), "--duration", "0.01"]) == 3
    err = capsys.readouterr().err
    assert "refusing to close the loop" in err
    assert "bf9" in err

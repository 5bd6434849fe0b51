"""`blade modes|steady|validate`: the CLI contract (output shape, JSON keys, errors)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_cli.main import main
from tests.commands import BLADE


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> Any:
    code, out, err = _run(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out)


def test_modes_json_contract(capsys: pytest.CaptureFixture[str], paper: dict[str, Any]) -> None:
    data = _json(capsys, "modes", "table1", "--omega", "0,0,3.189", "--root-velocity",
                 "0,51.03,0", "--count", "5")
    modes = data["modes"]
    assert len(modes) == 5
    assert set(modes[0]) == {"class", "frequency_rad_s", "frequency_hz", "damping_ratio"}
    freqs = [m["frequency_rad_s"] for m in modes]
    assert freqs == sorted(freqs)
    assert modes[0]["class"] == "bf1"
    present = paper["table2_frequencies_rad_s"]["rotating_omega3.189_v51.03"]["bending1"][0]
    assert modes[0]["frequency_rad_s"] == pytest.approx(present, rel=5e-4)
    assert modes[0]["frequency_hz"] == pytest.approx(modes[0]["frequency_rad_s"] / (2 * np.pi))
    assert data["steady_state"]["iterations"] >= 1
    assert data["steady_state"]["residual"] < 1e-8


def test_modes_table_default_count(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "modes", "table1")
    assert code == 0
    rows = [ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert len(rows) == 12
    assert "bf1" in rows[0]


def test_steady_json_elastica(capsys: pytest.CaptureFixture[str]) -> None:
    """PL²/EI = 1 through the CLI: dead tip force along b3."""
    p = 2e4 / 16.0**2
    data = _json(capsys, "steady", "table1", "--elements", "40", "--tip-force", f"0,0,{p}")
    nodes = data["nodes"]
    assert len(nodes) == 41
    assert nodes[0]["s"] == 0.0
    assert nodes[-1]["s"] == pytest.approx(16.0)
    assert set(nodes[0]) == {"s", "F", "M", "V", "Omega", "u", "rotation_matrix"}
    tip = nodes[-1]
    assert tip["u"][2] / 16.0 == pytest.approx(0.30172, rel=5e-3)
    c = np.array(tip["rotation_matrix"])
    np.testing.assert_allclose(c.T @ np.array(tip["F"]), [0, 0, p], atol=1e-6)


def test_steady_rotating_root_tension(capsys: pytest.CaptureFixture[str]) -> None:
    """Centrifugal root tension μ ω² L² / 2 (rigid extension) at ω = 3.189 rad/s."""
    data = _json(capsys, "steady", "table1", "--omega", "0,0,3.189")
    assert data["nodes"][0]["F"][0] == pytest.approx(0.75 * 3.189**2 * 16.0**2 / 2, rel=1e-6)


def test_validate_prints_table2(capsys: pytest.CaptureFixture[str]) -> None:
    data = _json(capsys, "validate", "--converged-elements", "80")
    rows = data["table2"]
    assert len(rows) == 11
    assert max(abs(r["diff_present_pct"]) for r in rows) < 0.05
    assert max(abs(r["diff_exact_pct"]) for r in rows) < 0.5


def test_bad_blade_file_is_a_clear_error(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nspan: 1.0\nelements: 0\n")
    code, _, err = _run(capsys, "modes", str(bad))
    assert code == 2
    assert "bad.yaml" in err
    assert "'elements'" in err


def test_bad_vector_argument(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["modes", "table1", "--omega", "1,2"])
    assert info.value.code == 2
    assert "three" in capsys.readouterr().err


@pytest.mark.multiprocess
def test_closed_pipe_ends_quietly() -> None:
    """``blade modes table1 --json | true``: the reader is gone before the output (``true``
    exits at once, the command needs a second to start); the command stops without a
    traceback, with the shell's SIGPIPE status (128 + 13)."""
    import subprocess

    res = subprocess.run(f"'{BLADE}' modes table1 --count 30 --json | true; "
                         "echo \" ${PIPESTATUS[0]}\"", shell=True, executable="/bin/bash",
                         capture_output=True, text=True, timeout=120, check=False)
    assert "Traceback" not in res.stderr, res.stderr
    assert "BrokenPipe" not in res.stderr, res.stderr
    assert res.stdout.endswith(" 141\n"), res.stdout


def test_readme_blade_example_is_the_packaged_table1() -> None:
    """The README's blade-file example is the packaged `table1`, value for value (it once
    rotated while the file does not, so `blade steady table1` surprised with zeros)."""
    import re

    import yaml

    root = Path(__file__).resolve().parents[2]
    readme = (root / "README.md").read_text()
    block = re.search(r"## Blade files.*?```yaml\n(.*?)```", readme, re.S)
    assert block is not None
    example = yaml.safe_load(block.group(1))
    packaged = yaml.safe_load((root / "blade_model" / "blades" / "table1.yaml").read_text())
    assert example == packaged


def test_controllability_names_a_dropped_mode(capsys: pytest.CaptureFixture[str]) -> None:
    """A mode among the first --modes at some speeds only is left out with a note naming it
    and the speeds; the JSON lists it under "dropped"."""
    code, out, err = _run(capsys, "controllability", "atr", "--omega-sweep", "0:72:2",
                          "--modes", "8")
    assert code == 0
    notes = [line for line in err.splitlines() if line.startswith("note: ")]
    assert notes, err
    header = out.splitlines()[1].split()[1:]
    assert len(header) + len(notes) >= 8
    data = _json(capsys, "controllability", "atr", "--omega-sweep", "0:72:2", "--modes", "8")
    dropped = {d["class"] for d in data["dropped"]}
    assert dropped
    assert dropped.isdisjoint({m["class"] for m in data["modes"]})
    for d in data["dropped"]:
        assert f"note: {d['class']} is among the first 8 modes" in err
        assert sorted(d["omega_present"] + d["omega_absent"]) == [0.0, 72.0]

"""`blade simulate` (blade_cli.simulate_commands)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blade_cli.main import main
from blade_cli.simulate_commands import default_blade
from blade_model.blade import packaged_blades


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict[str, object]:
    assert main(argv) == 0
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


def test_json_summary_at_rest(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys, ["simulate", "table1", "--omega", "0,0,3.189", "--elements", "6",
                         "--duration", "0.1", "--dt", "0.002", "--json", "--no-progress"])
    assert set(out) == {"steps", "wall_time_s", "real_time_factor", "newton_iterations_mean",
                        "energy"}
    assert out["steps"] == 50
    e0, e1 = out["energy"]  # type: ignore[misc]
    # at the steady state nothing moves: T of the rigid rotation with element-midpoint
    # velocities (Eq. 16), ½ μ ω² Σ Δl s̄², plus ½ I33 ω² L; U ≈ 0 (tension ~ 1e-6 J)
    w, dl = 3.189, 16.0 / 6
    s_mid = dl * (np.arange(6) + 0.5)
    assert e0 == pytest.approx(0.5 * 0.75 * w**2 * dl * np.sum(s_mid**2)
                               + 0.5 * 1e-6 * w**2 * 16.0, rel=1e-6)
    assert e1 == pytest.approx(e0, rel=1e-12)
    assert 1.0 <= out["newton_iterations_mean"] <= 2.0  # type: ignore[operator]


def test_linear_and_nonlinear_plants_agree_for_a_small_tip_load(tmp_path: Path) -> None:
    files = {}
    for plant in ("nonlinear", "linear"):
        files[plant] = tmp_path / f"{plant}.npz"
        assert main(["simulate", "table1", "--omega", "0,0,3.189", "--elements", "6",
                     "--duration", "0.5", "--dt", "0.002", "--tip-force", "0,0,0.5",
                     "--plant", plant, "-o", str(files[plant]), "--no-progress"]) == 0
    nl, li = (np.load(files[p]) for p in ("nonlinear", "linear"))
    assert nl["x"].shape == li["x"].shape == (251, 72)
    w_nl, w_li = nl["tip_displacement"][:, 2], li["tip_displacement"][:, 2]
    assert np.abs(w_nl).max() > 1e-3  # it did move
    assert np.sqrt(np.mean((w_nl - w_li) ** 2)) < 0.01 * np.sqrt(np.mean(w_li**2))


def test_release_starts_deflected(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "table1", "--elements", "6", "--duration", "0.05", "--dt",
                 "0.005", "--tip-force", "0,0,5", "--release", "--zeta", "0",
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "damping: none" in text
    assert "tip displacement" in text


def test_default_blade_follows_the_packaged_atr() -> None:
    assert default_blade() == ("atr" if "atr" in packaged_blades() else "table1")


@pytest.mark.parametrize("argv", [["--rho-inf", "1.5"], ["--dt", "-1"],
                                  ["--damping-anchors", "0,1,2"]])
def test_bad_arguments_are_refused(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "table1", *argv])
    assert exc.value.code == 2


def test_impossible_damping_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "table1", "--omega", "0,0,72", "--elements", "12",
                 "--damping-anchors", "0,5", "--duration", "0.01", "--no-progress"])
    assert code == 2
    assert "Rayleigh" in capsys.readouterr().err


def test_modal_damping_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--damping modal: pole correction, then --zeta on every mode. Released ATR tip load,
    0.3 s: with ζ = 0.05 the tip swing of the last 0.1 s is well below the undamped one
    (bf1, 76 rad/s: e^(−0.05·76·0.25) ≈ 0.39), and the summary names the model."""
    if "atr" not in packaged_blades():
        pytest.skip("no packaged ATR blade")
    swing = {}
    for zeta in ("0", "0.05"):
        out = tmp_path / f"z{zeta}.npz"
        assert main(["simulate", "atr", "--duration", "0.3", "--tip-force", "0,0,2",
                     "--release", "--zeta", zeta, "--damping", "modal", "-o", str(out),
                     "--no-progress"]) == 0
        w = np.load(out)["tip_displacement"][:, 2]
        swing[zeta] = float(np.ptp(w[-100:]))
    assert "damping: modal, pole-corrected, zeta = 0.05 on every mode" in \
        capsys.readouterr().out
    assert 0.2 < swing["0.05"] / swing["0"] < 0.6

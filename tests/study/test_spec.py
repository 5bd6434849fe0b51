"""Study specs: every bad key is one line naming the file and the key (exit 2) before any
task starts; a good spec expands into the grid of its axes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from blade_study.errors import SpecError
from blade_study.spec import load_spec, parse_spec, presets

from .conftest import blade

BASE = "study: s\ncompute: [run]\n"
ATR = Path(__file__).resolve().parents[2] / "blade_model" / "blades" / "atr.yaml"

BAD = [
    ("axes: {seed: []}", "axes.seed", "empty axis"),
    ("axes: {rotor_rpm: [600]}", "axes.rotor_rpm", "unknown case parameter"),
    ("axes: {seed: [1, two]}", "axes.seed[1]", "expected an integer"),
    ("axes: {seed: [1, true]}", "axes.seed[1]", "expected an integer"),
    ("axes: {zeta_s: [0.0, 1.5]}", "axes.zeta_s[1]", "expected a number in [0, 1)"),
    ("axes: {speed_ratio: 0.9}", "axes.speed_ratio", "expected a list"),
    ("axes: {plant: [linear, quantum]}", "axes.plant[1]", "expected one of"),
    ("axes: {dither: [350@8]}", "axes.dither[0]", "dither"),
    ("axes: {design.modes: [13, 0]}", "axes.design.modes[1]", "expected an integer >= 1"),
    ("axes: {design.modal_weights: [[1.0, 2.0]]}", "axes.design.modal_weights",
     "out of range"),
    ("fixed: {seed: 1}\naxes: {seed: [1, 2]}", "fixed.seed", "also an axis"),
    ("axes: {speed_ratio: [1.0]}\nfixed: {rotor_speed: 70.0}", "fixed.rotor_speed",
     "either speed_ratio or rotor_speed"),
    ("noise: {disturbance: 1.0}", "noise.disturbance", "unknown key"),
    ("identification: {methods: [magic]}", "identification.methods[0]", "expected one of"),
    ("colour: red", "colour", "unknown key"),
    ("axes: {faults: [none, 'actuator:dead:4-30@10']}", "axes.faults[1]",
     "actuator channels 4-30 outside 0..23"),
    ("fixed: {faults: 'gain:0.5@ten'}", "fixed.faults", "expected KIND[:ARGS]@T"),
    ("axes: {faults: ['sensor:dead:0@1+warp:9@2']}", "axes.faults[0]", "unknown kind"),
]


@pytest.mark.parametrize(("extra", "key", "problem"), BAD)
def test_a_bad_spec_is_one_line_naming_file_and_key(tmp_path: Path, extra: str, key: str,
                                                     problem: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(BASE + extra + "\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert str(info.value).startswith(f"{path}: key '{key}': ")
    assert problem in str(info.value)


@pytest.mark.multiprocess
def test_the_cli_refuses_a_bad_spec_before_any_task(tmp_path: Path,
                                                    study_env: dict[str, str]) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(BASE + "axes: {seed: [1, 2], zeta_s: []}\n")
    out = tmp_path / "never"
    done = blade("study", str(path), "-o", str(out), env=study_env, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip() == (f"blade: error: {path}: key 'axes.zeta_s': empty axis "
                                   "(give at least one value)")
    assert not out.exists()  # nothing started, not even the folder


@pytest.mark.multiprocess
def test_a_missing_spec_or_preset_is_named(study_env: dict[str, str]) -> None:
    done = blade("study", "no-such-preset", "-o", "x", env=study_env, timeout=60)
    assert done.returncode == 2
    assert "no-such-preset: no such spec file or preset" in done.stderr


def test_the_grid_is_the_product_of_the_axes_last_fastest() -> None:
    spec = parse_spec(yaml.safe_load(BASE + "axes: {zeta_s: [0.0, 0.008], seed: [3, 4, 5]}"),
                      "grid")
    cases = spec.cases()
    assert [(c.params["zeta_s"], c.params["seed"]) for c in cases] == [
        (0.0, 3), (0.0, 4), (0.0, 5), (0.008, 3), (0.008, 4), (0.008, 5)]
    assert [c.index for c in cases] == list(range(6))
    assert len({c.case_id for c in cases}) == 6
    # the design's damping follows the plant's unless given
    assert [c.design.structural_damping for c in cases] == [0.0] * 3 + [0.008] * 3
    again = parse_spec(yaml.safe_load(BASE + "axes: {zeta_s: [0.0, 0.008], seed: [3, 4, 5]}"),
                       "grid")
    assert [c.case_id for c in again.cases()] == [c.case_id for c in cases]
    other = parse_spec(yaml.safe_load("study: s\ncompute: [stability]\n"
                                      "axes: {zeta_s: [0.0, 0.008], seed: [3, 4, 5]}"), "grid")
    assert not {c.case_id for c in other.cases()} & {c.case_id for c in cases}


def test_the_rotor_speed_is_the_ratio_times_the_blades() -> None:
    nominal = yaml.safe_load(ATR.read_text())["motion"]["angular_velocity"][2]
    spec = parse_spec(yaml.safe_load(BASE + "axes: {speed_ratio: [0.85, 1.1]}\n"
                                     "fixed: {design.structural_damping: 0.008}"), "speeds")
    c0, c1 = spec.cases()
    assert c0.params["rotor_speed"] == pytest.approx(0.85 * nominal, rel=1e-15)
    assert c1.params["rotor_speed"] == pytest.approx(1.1 * nominal, rel=1e-15)
    assert c0.design.omega is None  # the design stays at the blade's speed
    assert c0.design.structural_damping == 0.008
    by_speed = parse_spec(yaml.safe_load(BASE + "axes: {rotor_speed: [65.0]}"), "speed")
    assert by_speed.cases()[0].params["speed_ratio"] == pytest.approx(65.0 / nominal)


@pytest.mark.multiprocess
def test_the_presets_are_valid_and_listed(study_env: dict[str, str]) -> None:
    names = set(presets())
    assert {"identification-mc", "rotor-speed-robustness", "delay-tolerance",
            "faults"} <= names
    for name in names:
        assert load_spec(name).cases()
    assert len(load_spec("identification-mc").cases()) == 40  # 20 seeds x ambient, dithered
    done = blade("study", "--list", env=study_env, timeout=60)
    assert done.returncode == 0
    assert {line.split()[0] for line in done.stdout.splitlines()} == names


@pytest.mark.multiprocess
def test_blade_help_names_study_and_the_forms(study_env: dict[str, str]) -> None:
    assert "study" in blade("--help", env=study_env, timeout=60).stdout
    text = blade("study", "--help", env=study_env, timeout=60).stdout
    for form in ("--scheduler ADDRESS", "--workers N", "report DIR", "--list",
                 "dask-jobqueue"):
        assert form in text


def test_the_readme_example_is_a_valid_spec() -> None:
    import re

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = re.search(r"## Studies.*?```yaml\n(.*?)```", readme, re.S)
    assert block is not None
    spec = parse_spec(yaml.safe_load(block.group(1)), "README")
    assert len(spec.cases()) == 3 * 2 * 2

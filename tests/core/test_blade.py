"""Blade files: schema, validation errors that name the key, packaged resources."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from blade_model.blade import blade_from_dict, load_blade, packaged_blades
from blade_model.errors import BladeFileError
from tests.conftest import shared_tables

ISSUE_EXAMPLE = """
name: table1-validation
span: 16.0                 # m
elements: 10
section:
  stiffness: {EA: 1.0e10, GA2: 1.0e10, GA3: 1.0e10, GJ: 1.0e4, EI2: 2.0e4, EI3: 4.0e6}
  mass_per_length: 0.75
  mass_center_offset: [0.0, 0.0]
  inertia: {I11: 0.1, I22: 1.0e-6, I33: 1.0e-6}
motion:
  angular_velocity: [0.0, 0.0, 3.189]
  root_velocity: [0.0, 51.03, 0.0]
"""


def _base() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(ISSUE_EXAMPLE.replace("e10", "e+10")
                                          .replace("e4", "e+4").replace("e6", "e+6")
                                          .replace("e-6", "e-06"))
    return data


def test_issue_example_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "b.yaml"
    path.write_text(ISSUE_EXAMPLE)
    blade = load_blade(path)
    assert blade.name == "table1-validation"
    assert blade.elements == 10
    assert blade.span == 16.0
    # 1.0e10 (YAML 1.2 float syntax) must be a number, not a string
    np.testing.assert_allclose(np.diag(blade.section.flexibility),
                               1 / np.array([1e10, 1e10, 1e10, 1e4, 2e4, 4e6]))
    np.testing.assert_allclose(blade.motion.angular_velocity, [0, 0, 3.189])
    np.testing.assert_allclose(blade.motion.root_velocity, [0, 51.03, 0])
    mm = blade.section.mass_matrix
    np.testing.assert_allclose(np.diag(mm), [0.75, 0.75, 0.75, 0.1, 1e-6, 1e-6])


def test_packaged_table1_matches_paper_table1(paper: dict[str, Any]) -> None:
    t1 = paper["table1_validation_blade"]
    blade = load_blade("table1")
    assert "table1" in packaged_blades()
    assert blade.span == t1["span_m"]
    assert blade.section.mass_per_length == t1["mass_per_length_kg_m"]
    k = blade.section.stiffness
    assert k[4, 4] == pytest.approx(t1["bending_rigidity_flap_N_m2"])
    assert k[5, 5] == pytest.approx(t1["bending_rigidity_chord_N_m2"])
    assert k[3, 3] == pytest.approx(t1["torsional_rigidity_N_m2"])
    assert blade.section.inertia[0, 0] == t1["mass_moment_of_inertia_kg_m"]


def test_packaged_tables_are_the_papers() -> None:
    from blade_model.validation import paper_tables

    shared = shared_tables()
    if shared is None:
        pytest.skip("../shared/paper/tables.json not beside this checkout")
    assert paper_tables() == shared


def test_flexibility_matrix_alternative() -> None:
    data = _base()
    k = data["section"].pop("stiffness")
    data["section"]["flexibility"] = np.diag(
        [1 / k[n] for n in ("EA", "GA2", "GA3", "GJ", "EI2", "EI3")]).tolist()
    blade = blade_from_dict(data)
    assert blade.section.stiffness[4, 4] == pytest.approx(2e4)


def test_digest_ignores_formatting_but_not_content() -> None:
    a = blade_from_dict(_base())
    b = blade_from_dict(copy.deepcopy(_base()))
    data = _base()
    data["section"]["mass_per_length"] = 0.76
    assert a.digest() == b.digest()
    assert blade_from_dict(data).digest() != a.digest()


def _mutate(path: str, value: Any) -> dict[str, Any]:
    data = _base()
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


_DELETE = object()
_NONSYM = np.diag([1e-10, 1e-10, 1e-10, 1e-4, 5e-5, 2.5e-7]).tolist()
_NONSYM[0][1] = 1e-11
_NONPD = np.diag([1e-10, 1e-10, 1e-10, 1e-4, 5e-5, -2.5e-7]).tolist()


@pytest.mark.parametrize(
    ("path", "value", "key", "expected"),
    [
        ("span", _DELETE, "span", "missing"),
        ("elements", 0, "elements", "positive integer"),
        ("elements", 2.5, "elements", "positive integer"),
        ("section.mass_per_length", -0.75, "section.mass_per_length", "positive"),
        ("section.stiffness.EI2", _DELETE, "section.stiffness.EI2", "missing"),
        ("section.stiffness.EI2", "stiff", "section.stiffness.EI2", "number"),
        ("section.stiffness.EJ", 1.0, "section.stiffness.EJ", "unknown key"),
        ("section.mass_center_offset", [0.0, 0.0, 0.0], "section.mass_center_offset",
         "shape (2,)"),
        ("section.inertia", [[1.0, 0.0], [0.0, 1.0]], "section.inertia", "shape (3, 3)"),
        ("motion.angular_velocity", [0.0, 72.0], "motion.angular_velocity", "shape (3,)"),
        ("section.flexibility", _NONSYM, "section", "exactly one"),
        # unknown keys are refused (a typo is lost data), with the nearest valid key
        ("section.mass_centre_offset", [1e-3, 0.0], "section.mass_centre_offset",
         "did you mean 'mass_center_offset'?"),
        ("extra_key", 1, "extra_key", "unknown key; expected one of name, span"),
        ("motion.angular_velocty", [0.0, 0.0, 1.0], "motion.angular_velocty",
         "did you mean 'angular_velocity'?"),
        ("section.inertia.I12", 0.0, "section.inertia.I12", "unknown key"),
    ],
)
def test_bad_files_name_the_key(path: str, value: Any, key: str, expected: str) -> None:
    with pytest.raises(BladeFileError) as info:
        blade_from_dict(_mutate(path, value), "bad.yaml")
    assert info.value.key == key
    assert expected in str(info.value)
    assert "bad.yaml" in str(info.value)


@pytest.mark.parametrize(("matrix", "expected"), [(_NONSYM, "symmetric"),
                                                  (_NONPD, "positive definite")])
def test_flexibility_must_be_spd(matrix: list[list[float]], expected: str) -> None:
    data = _base()
    del data["section"]["stiffness"]
    data["section"]["flexibility"] = matrix
    with pytest.raises(BladeFileError, match=expected) as info:
        blade_from_dict(data, "bad.yaml")
    assert info.value.key == "section.flexibility"


def test_mass_offset_needs_enough_inertia() -> None:
    data = _base()
    data["section"]["mass_center_offset"] = [0.5, 0.0]  # mu xi^2 = 0.19 > I33
    with pytest.raises(BladeFileError, match="mass matrix"):
        blade_from_dict(data, "bad.yaml")


def test_unknown_blade_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(BladeFileError, match="not a packaged blade"):
        load_blade("no-such-blade")
    bad = tmp_path / "broken.yaml"
    bad.write_text("span: [1, 2\n")
    with pytest.raises(BladeFileError, match="not valid YAML") as info:
        load_blade(bad)
    assert str(bad) in str(info.value)

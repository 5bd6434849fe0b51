"""Blade definitions: cross-section properties, root motion, and the YAML blade file.

A blade file (SI units) describes one straight blade of span L::

    name: table1-validation
    span: 16.0
    elements: 10
    section:
      stiffness: {EA: 1.0e10, GA2: 1.0e10, GA3: 1.0e10, GJ: 1.0e4, EI2: 2.0e4, EI3: 4.0e6}
      # or a full 6x6 stiffness matrix, or `flexibility:` 6x6 [[R, S], [S^T, T]] (Eq. 10)
      mass_per_length: 0.75
      mass_center_offset: [0.0, 0.0]          # xi2, xi3
      inertia: {I11: 0.1, I22: 1.0e-6, I33: 1.0e-6}   # or a 3x3 matrix (kg m)
    motion:
      angular_velocity: [0.0, 0.0, 3.189]     # omega, b frame (rad/s)
      root_velocity: [0.0, 51.03, 0.0]        # v, b frame (m/s)

Axes as in the paper: b1 along the span, b2 chordwise, b3 flapwise (the rotor shaft); EI2 is
flap bending, EI3 chord bending. Optional keys added by later features are documented where
they are read (e.g. ``actuators:``).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from numpy.typing import NDArray

from .errors import BladeFileError
from .so3 import tilde

if TYPE_CHECKING:
    from .actuators import ActuatorLayout, SensorSpec

FloatArray = NDArray[np.float64]

STIFFNESS_KEYS = ("EA", "GA2", "GA3", "GJ", "EI2", "EI3")
INERTIA_KEYS = ("I11", "I22", "I33")
#: The keys a blade file may have, per mapping (anything else is refused: a typo is lost
#: data); the actuators' and sensors' are in `blade_model.actuators`.
TOP_KEYS = ("name", "span", "elements", "section", "motion", "actuators", "sensors")
SECTION_KEYS = ("stiffness", "flexibility", "mass_per_length", "mass_center_offset", "inertia")
MOTION_KEYS = ("angular_velocity", "root_velocity")


@dataclasses.dataclass(frozen=True)
class Section:
    """Cross-sectional properties of one element (Eqs. 10-11).

    Attributes:
        flexibility: (6, 6) ``[[R, S], [S^T, T]]`` mapping (F, M) to (γ, κ), Eq. (10).
        mass_per_length: μ (kg/m).
        mass_center_offset: ξ = (0, ξ2, ξ3) (m), reference axis to mass centre.
        inertia: (3, 3) mass moment of inertia per unit length I (kg m) about the reference axis.
    """

    flexibility: FloatArray
    mass_per_length: float
    mass_center_offset: FloatArray
    inertia: FloatArray

    @property
    def mass_matrix(self) -> FloatArray:
        """(6, 6) ``[[μΔ, -μξ̃], [μξ̃, I]]`` mapping (V, Ω) to (P, H), Eq. (11)."""
        mu = self.mass_per_length
        xt = tilde(self.mass_center_offset)
        out = np.zeros((6, 6))
        out[:3, :3] = mu * np.eye(3)
        out[:3, 3:] = -mu * xt
        out[3:, :3] = mu * xt
        out[3:, 3:] = self.inertia
        return out

    @property
    def stiffness(self) -> FloatArray:
        """(6, 6) inverse of the flexibility."""
        return np.asarray(np.linalg.inv(self.flexibility), dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class Motion:
    """Constant rigid-body motion of the blade root, b-frame measure numbers (Eqs. 6-7)."""

    angular_velocity: FloatArray  # ω (rad/s)
    root_velocity: FloatArray  # v (m/s)

    def replace(
        self,
        angular_velocity: FloatArray | None = None,
        root_velocity: FloatArray | None = None,
    ) -> Motion:
        """A copy with the given parts overridden."""
        return Motion(
            self.angular_velocity if angular_velocity is None else _vec3(angular_velocity),
            self.root_velocity if root_velocity is None else _vec3(root_velocity),
        )


@dataclasses.dataclass(frozen=True)
class Blade:
    """One straight blade: geometry, uniform section, default discretization and root motion.

    Attributes:
        name: human-readable name.
        span: blade length L (m).
        elements: default number of finite elements N.
        section: cross-section properties (uniform along the span).
        motion: default root motion.
        source: where the blade came from (file path or packaged resource name).
        data: the validated raw mapping (for hashing and for later feature keys).
    """

    name: str
    span: float
    elements: int
    section: Section
    motion: Motion
    source: str = "<dict>"
    data: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    actuators: ActuatorLayout | None = None
    sensors: SensorSpec | None = None

    def digest(self) -> str:
        """SHA-256 of the blade's canonical content (independent of file formatting)."""
        text = json.dumps(_jsonable(self.data), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _vec3(v: Any) -> FloatArray:
    return np.asarray(v, dtype=float).reshape(3)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


# --------------------------------------------------------------------------- parsing helpers


class _Yaml12FloatLoader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as ``1.0e10`` and ``2e4`` as numbers.

    (PyYAML follows YAML 1.1, where an exponent needs a sign and ``1.0e10`` is a string.)
    """


_Yaml12FloatLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def parse_yaml(text: str) -> Any:
    """Parse YAML text with YAML 1.2 float syntax (see :class:`_Yaml12FloatLoader`)."""
    return yaml.load(text, Loader=_Yaml12FloatLoader)  # a SafeLoader subclass


class _Reader:
    """Typed access to a nested mapping with errors that name the file and key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, expected: str) -> BladeFileError:
        return BladeFileError(self.source, key, expected)

    def mapping(self, data: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(data, Mapping):
            raise self.fail(key, f"expected a mapping, got {type(data).__name__}")
        return data

    def known_keys(self, data: Mapping[str, Any], allowed: Sequence[str], path: str) -> None:
        """Refuse a key of ``data`` not in ``allowed`` (a typo would be lost data), naming
        the nearest valid key; ``path``: the mapping's key path ("" for the top level)."""
        for key in data:
            if key in allowed:
                continue
            near = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise self.fail(f"{path}.{key}" if path else str(key),
                            f"unknown key; {hint}expected one of {', '.join(allowed)}")

    def require(self, data: Mapping[str, Any], key: str, path: str) -> Any:
        if key not in data:
            raise self.fail(path, "missing (required)")
        return data[key]

    def number(self, value: Any, key: str, *, positive: bool = False,
               nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {value!r}")
        x = float(value)
        if not np.isfinite(x):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        if positive and x <= 0:
            raise self.fail(key, f"expected a positive number, got {value!r}")
        if nonneg and x < 0:
            raise self.fail(key, f"expected a non-negative number, got {value!r}")
        return x

    def array(self, value: Any, key: str, shape: tuple[int, ...]) -> FloatArray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, f"expected numbers of shape {shape}, got {value!r}") from None
        if arr.shape != shape:
            raise self.fail(key, f"expected shape {shape}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "expected finite numbers")
        return arr

    def spd(self, mat: FloatArray, key: str, what: str) -> FloatArray:
        if not np.allclose(mat, mat.T, rtol=1e-9, atol=0.0):
            raise self.fail(key, f"{what} must be symmetric")
        try:
            np.linalg.cholesky(mat)
        except np.linalg.LinAlgError:
            raise self.fail(key, f"{what} must be positive definite") from None
        return 0.5 * (mat + mat.T)


def offset_stiffness(diag: FloatArray, tension_center: FloatArray,
                     shear_center: FloatArray) -> FloatArray:
    """6x6 stiffness about the reference line of a section whose axial and bending stiffness
    act about the tension centre and whose shear acts at the shear centre.

    ``diag`` = (EA, GA2, GA3, GJ, EI2, EI3) about those centres; ``tension_center`` = (e2, e3)
    and ``shear_center`` = (d2, d3) are their positions in the cross-section (m). The strains
    there are ``γ1ᶜ = γ1 + e3 κ2 − e2 κ3``, ``γ2ᶜ = γ2 − d3 κ1``, ``γ3ᶜ = γ3 + d2 κ1``
    (κ unchanged), i.e. ``εᶜ = T ε``, so by energy ``K = Tᵀ diag T``: an offset tension centre
    couples extension with bending, an offset shear centre couples shear with torsion.
    """
    t = np.eye(6)
    t[0, 4] = tension_center[1]
    t[0, 5] = -tension_center[0]
    t[1, 3] = -shear_center[1]
    t[2, 3] = shear_center[0]
    out: FloatArray = t.T @ np.diag(diag) @ t
    return 0.5 * (out + out.T)


def _parse_flexibility(r: _Reader, sec: Mapping[str, Any]) -> FloatArray:
    has_k = "stiffness" in sec
    has_f = "flexibility" in sec
    if has_k == has_f:
        raise r.fail("section", "give exactly one of 'stiffness' or 'flexibility'")
    if has_f:
        flex = r.array(sec["flexibility"], "section.flexibility", (6, 6))
        return r.spd(flex, "section.flexibility", "the 6x6 flexibility [[R, S], [S^T, T]]")
    k = sec["stiffness"]
    if isinstance(k, Mapping):
        r.known_keys(k, (*STIFFNESS_KEYS, "tension_center", "shear_center"),
                     "section.stiffness")
        diag = [
            r.number(r.require(k, name, f"section.stiffness.{name}"),
                     f"section.stiffness.{name}", positive=True)
            for name in STIFFNESS_KEYS
        ]
        tc = r.array(k.get("tension_center", [0.0, 0.0]), "section.stiffness.tension_center",
                     (2,))
        sc = r.array(k.get("shear_center", [0.0, 0.0]), "section.stiffness.shear_center", (2,))
        return np.asarray(np.linalg.inv(offset_stiffness(np.asarray(diag), tc, sc)), dtype=float)
    stiff = r.array(k, "section.stiffness", (6, 6))
    stiff = r.spd(stiff, "section.stiffness", "the 6x6 stiffness matrix")
    inv = np.asarray(np.linalg.inv(stiff), dtype=np.float64)
    return 0.5 * (inv + inv.T)


def _parse_inertia(r: _Reader, sec: Mapping[str, Any]) -> FloatArray:
    value = r.require(sec, "inertia", "section.inertia")
    if isinstance(value, Mapping):
        r.known_keys(value, (*INERTIA_KEYS, "I23"), "section.inertia")
        i11, i22, i33 = (
            r.number(r.require(value, n, f"section.inertia.{n}"), f"section.inertia.{n}",
                     positive=True)
            for n in INERTIA_KEYS
        )
        i23 = r.number(value.get("I23", 0.0), "section.inertia.I23")
        mat = np.array([[i11, 0.0, 0.0], [0.0, i22, i23], [0.0, i23, i33]])
    else:
        mat = r.array(value, "section.inertia", (3, 3))
    return r.spd(mat, "section.inertia", "the 3x3 inertia matrix")


def parse_section(r: _Reader, sec_any: Any) -> Section:
    """Validate a ``section:`` mapping into a :class:`Section`."""
    sec = r.mapping(sec_any, "section")
    r.known_keys(sec, SECTION_KEYS, "section")
    flex = _parse_flexibility(r, sec)
    mu = r.number(r.require(sec, "mass_per_length", "section.mass_per_length"),
                  "section.mass_per_length", positive=True)
    xi23 = r.array(sec.get("mass_center_offset", [0.0, 0.0]), "section.mass_center_offset", (2,))
    inertia = _parse_inertia(r, sec)
    xi = np.array([0.0, xi23[0], xi23[1]])
    # The 6x6 mass matrix of Eq. (11) must be positive definite (kinetic energy > 0).
    section = Section(flex, mu, xi, inertia)
    r.spd(section.mass_matrix, "section.inertia",
          "the 6x6 mass matrix [[mu, -mu xi~], [mu xi~, I]] (inertia too small for the offset)")
    return section


def blade_from_dict(data: Any, source: str = "<dict>") -> Blade:
    """Validate a blade mapping (as read from YAML) into a :class:`Blade`.

    Raises:
        BladeFileError: naming the source, the key and what was expected.
    """
    r = _Reader(source)
    top = r.mapping(data, "<top level>")
    r.known_keys(top, TOP_KEYS, "")
    name = top.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise r.fail("name", "expected a non-empty string")
    span = r.number(r.require(top, "span", "span"), "span", positive=True)
    elements_raw = r.require(top, "elements", "elements")
    if isinstance(elements_raw, bool) or not isinstance(elements_raw, int) or elements_raw < 1:
        raise r.fail("elements", f"expected a positive integer, got {elements_raw!r}")
    section = parse_section(r, r.require(top, "section", "section"))
    motion_map = r.mapping(top.get("motion", {}), "motion")
    r.known_keys(motion_map, MOTION_KEYS, "motion")
    motion = Motion(
        r.array(motion_map.get("angular_velocity", [0.0, 0.0, 0.0]), "motion.angular_velocity",
                (3,)),
        r.array(motion_map.get("root_velocity", [0.0, 0.0, 0.0]), "motion.root_velocity", (3,)),
    )
    from .actuators import parse_actuators, parse_sensors

    actuators = parse_actuators(r, top["actuators"]) if "actuators" in top else None
    sensors = parse_sensors(r, top["sensors"]) if "sensors" in top else None
    if sensors is not None and actuators is None:
        raise r.fail("sensors", "sensors are co-located with the actuators: add 'actuators'")
    if actuators is not None:
        try:
            actuators.station_of_elements(int(elements_raw))
        except ValueError as exc:
            raise r.fail("elements", str(exc)) from None
    return Blade(name, span, int(elements_raw), section, motion, source, dict(top),
                 actuators, sensors)


def packaged_blades() -> list[str]:
    """Names of the blades shipped with the package (usable instead of a path)."""
    folder = resources.files("blade_model") / "blades"
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir()
                  if p.name.endswith(".yaml"))


def load_blade(name_or_path: str | Path) -> Blade:
    """Load a blade from a YAML file path or a packaged name (``table1``, ``atr``, ...).

    Raises:
        BladeFileError: unreadable file, YAML syntax error, or invalid content.
    """
    path = Path(name_or_path)
    if path.is_file():
        source = str(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise BladeFileError(source, "<file>", f"cannot read: {exc.strerror}") from None
    else:
        name = str(name_or_path)
        res = resources.files("blade_model") / "blades" / f"{name}.yaml"
        if not res.is_file():
            known = ", ".join(packaged_blades())
            raise BladeFileError(
                name, "<file>", f"no such file, and not a packaged blade (known: {known})"
            )
        source = f"packaged:{name}"
        text = res.read_text()
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        raise BladeFileError(source, "<yaml>", f"not valid YAML: {exc}") from None
    return blade_from_dict(data, source)

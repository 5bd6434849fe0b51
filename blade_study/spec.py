"""Study specs: what a study varies (its axes), what it holds fixed, what each case computes;
checked in full before any task starts, and expanded into cases.

A spec is a YAML mapping (``blade study SPEC.yaml``) or a packaged preset (``blade study
rotor-speed-robustness``; ``blade study --list``)::

    study: rotor-speed-robustness        # name: letters, digits, - and _
    description: ...                     # optional
    blade: atr                           # packaged name or YAML file (default atr)
    compute: [stability, poles, run]     # per case, see COMPUTE
    axes:                                # the grid: every combination is one case
      speed_ratio: [0.85, 0.9, 1.0]
      zeta_s: [0.0, 0.008]
    fixed: {seed: 1, duration: 10.0}     # case parameters every case shares
    noise: design                        # or a mapping of NoiseSpec fields
    identification: {methods: [dither, output-only]}
    node: 6                              # node of the RMS figures

Case parameters (:data:`PARAMETERS`; an axis or a fixed value, each at most once):
``seed``, ``duration`` (s of the direct-call loop), ``speed_ratio`` (the plant's rotor speed
over the design's) or ``rotor_speed`` (rad/s), ``zeta_s`` (the plant's structural damping;
the design's too unless ``design.structural_damping`` is given), ``plant`` (linear, reduced,
nonlinear), ``loop`` (closed, or open: no feedback), ``dither`` (``none`` or
``AMP@LO-HI/TILT``; its phases seeded by the case's seed), ``faults`` (``none`` or fault
specs of :mod:`blade_loop.faults` joined by ``+``, e.g. ``actuator:dead:4-7@20`` or
``gain:0.5@10+sensor:dead:0@10``: they act in the run's plant; the stability, the poles and
the prediction are the unfaulted loop's),
``extra_delay`` (loop delay in steps beyond the design's ``delay_steps``: late commands the
design does not know of) and ``design.FIELD`` for any field of
:class:`blade_model.control.DesignParameters` (``design.modes``, ``design.modal_weights``,
``design.delay_steps``, ...). The design is computed at the design's rotor speed (the blade's
or ``design.omega``), the plant at the case's.

Cases are the Cartesian product of the axes in the order written (the last axis varies
fastest); each has an id, a digest of its blade, its parameters and what it computes, so a
changed spec never reuses a row computed for another.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from blade_model.control import DesignParameters
from blade_model.dither import parse_dither
from blade_model.names import PLANT_KINDS

from .errors import SpecError

__all__ = ["COMPUTE", "METHODS", "PARAMETERS", "Case", "Spec", "fault_specs", "load_spec",
           "parse_spec", "preset_data", "presets"]

#: What a case can compute: the sampled loop's worst pole (``stability``), the loop's pole of
#: each design mode (``poles``: frequency and damping), the node RMS predicted from the loop's
#: covariance over the run's length (``predicted_rms``), the direct-call loop itself (``run``:
#: measured node RMS, clamps, the monitor), and the identification of its record
#: (``identification``, which implies ``run`` and ``poles``: the truth is the loop's pole).
COMPUTE = ("stability", "poles", "predicted_rms", "run", "identification")

#: Identification methods (:mod:`blade_analysis.identify`): ``dither`` on a dithered record;
#: ``output-only``, ``output-only-legacy`` (unwhitened, 8 references) and ``io`` (the
#: disturbance-based simulation check) on an ambient one.
METHODS = ("dither", "output-only", "output-only-legacy", "io")

TOP_KEYS = ("study", "description", "blade", "compute", "axes", "fixed", "noise",
            "identification", "node")
NOISE_KEYS = ("disturbance_std", "disturbance_bandwidth_hz", "elements", "directions",
              "command_std", "sensor_std")


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A case parameter: its default and a checker (value in, checked value out or a
    ``ValueError`` saying what was expected)."""

    default: Any
    check: Callable[[Any], Any]
    doc: str


def _integer(lo: int) -> Callable[[Any], int]:
    def check(v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            msg = f"expected an integer >= {lo}, got {v!r} ({type(v).__name__})"
            raise TypeError(msg)
        if v < lo:
            msg = f"expected an integer >= {lo}, got {v}"
            raise ValueError(msg)
        return v
    return check


def _number(lo: float, hi: float = math.inf, *, lo_open: bool = False,
            hi_open: bool = True) -> Callable[[Any], float]:
    span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def check(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            msg = f"expected a number in {span}, got {v!r} ({type(v).__name__})"
            raise TypeError(msg)
        x = float(v)
        ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (
            x < hi if hi_open else x <= hi)
        if not ok:
            msg = f"expected a number in {span}, got {v!r}"
            raise ValueError(msg)
        return x
    return check


def _choice(options: Iterable[str]) -> Callable[[Any], str]:
    opts = tuple(options)

    def check(v: Any) -> str:
        if not isinstance(v, str):
            msg = f"expected one of {', '.join(opts)}, got {v!r} ({type(v).__name__})"
            raise TypeError(msg)
        if v not in opts:
            msg = f"expected one of {', '.join(opts)}, got {v!r}"
            raise ValueError(msg)
        return v
    return check


def _dither(v: Any) -> str:
    if not isinstance(v, str):
        msg = f"expected 'none' or a dither AMP@LO-HI/TILT, got {v!r} ({type(v).__name__})"
        raise TypeError(msg)
    if v != "none":
        parse_dither(v)
    return v


def _faults(v: Any) -> str:
    """``none`` or fault specs joined by ``+`` (their channels are checked against the
    blade in :func:`parse_spec`)."""
    from blade_loop.faults import FaultError, parse_fault

    if not isinstance(v, str):
        msg = f"expected 'none' or fault specs joined by '+', got {v!r} ({type(v).__name__})"
        raise TypeError(msg)
    if v != "none":
        try:
            for part in fault_specs(v):
                parse_fault(part, 1 << 30, 1 << 30)
        except FaultError as exc:
            raise ValueError(str(exc)) from None
    return v


def fault_specs(value: str) -> list[str]:
    """The fault specs of a ``faults`` value (none for ``none``)."""
    return [] if value == "none" else [p.strip() for p in value.split("+")]


def _optional(check: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda v: None if v is None else check(v)


def _floats(count: int | None) -> Callable[[Any], tuple[float, ...]]:
    def check(v: Any) -> tuple[float, ...]:
        n = "a list of numbers" if count is None else f"a list of {count} numbers"
        if not isinstance(v, list) or (count is not None and len(v) != count):
            msg = f"expected {n}, got {v!r}"
            raise TypeError(msg)
        return tuple(_number(-math.inf)(x) for x in v)
    return check


def _string(v: Any) -> str:
    if not isinstance(v, str):
        msg = f"expected a string, got {v!r} ({type(v).__name__})"
        raise TypeError(msg)
    return v


#: The type of each design parameter (``design.FIELD``); the ranges are
#: :meth:`DesignParameters.validate`'s.
_DESIGN_TYPES: dict[str, Callable[[Any], Any]] = {
    "modes": _integer(1), "rate_hz": _number(0.0, lo_open=True),
    "omega": _optional(_floats(3)), "structural_damping": _number(0.0, 1.0),
    "target_damping": _number(0.0, 1.0, lo_open=True), "ua_weight": _number(0.0, lo_open=True),
    "uadot_weight": _number(0.0, lo_open=True),
    "disturbance_std": _number(0.0, lo_open=True), "command_noise_std": _number(0.0),
    "sensor_noise_std": _optional(_number(0.0)),
    "residual_damping": _number(0.0, 1.0, lo_open=True),
    "modal_weights": _optional(_floats(None)), "tuning_iterations": _integer(0),
    "max_modal_weight": _number(0.0, lo_open=True), "delay_steps": _integer(0),
    "sensor_filter": _optional(_string), "controller_modes": _optional(_integer(1)),
    "residual_weight": _number(0.0, lo_open=True),
}
assert set(_DESIGN_TYPES) == {f.name for f in dataclasses.fields(DesignParameters)}

#: The case parameters (module docstring); ``design.FIELD`` come on top.
PARAMETERS: dict[str, Parameter] = {
    "seed": Parameter(1, _integer(0), "seed of the run's noise (and of the dither's phases)"),
    "duration": Parameter(10.0, _number(0.0, lo_open=True), "s of the direct-call loop"),
    "speed_ratio": Parameter(1.0, _number(0.0, lo_open=True),
                             "the plant's rotor speed over the design's"),
    "rotor_speed": Parameter(None, _number(0.0, lo_open=True),
                             "the plant's rotor speed (rad/s; instead of speed_ratio)"),
    "zeta_s": Parameter(0.0, _number(0.0, 1.0), "the plant's structural damping"),
    "plant": Parameter("linear", _choice(PLANT_KINDS), "the simulated plant"),
    "loop": Parameter("closed", _choice(("closed", "open")),
                      "closed loop, or open (zero command; a dither alone)"),
    "dither": Parameter("none", _dither, "the dither added to the commands"),
    "extra_delay": Parameter(0, _integer(0),
                             "loop delay (steps) beyond the design's delay_steps"),
    "faults": Parameter("none", _faults, "faults in the run's plant (blade_loop.faults)"),
}


def _check_name(name: str) -> Callable[[Any], Any] | None:
    if name in PARAMETERS:
        return PARAMETERS[name].check
    if name.startswith("design."):
        return _DESIGN_TYPES.get(name.removeprefix("design."))
    return None


@dataclasses.dataclass(frozen=True)
class Case:
    """One case of a study: its position in the grid, its id and every parameter resolved.

    Attributes:
        index: position in the expansion (0-based).
        case_id: 16 hex digits, a digest of the blade, the parameters and what is computed.
        params: every case parameter (defaults filled; ``rotor_speed`` and ``speed_ratio``
            both resolved) and the spec's ``design.FIELD`` values.
        design: the design parameters of the case (ζs follows ``zeta_s`` unless given).
    """

    index: int
    case_id: str
    params: dict[str, Any]
    design: DesignParameters


@dataclasses.dataclass(frozen=True)
class Spec:
    """A checked study spec (module docstring).

    Attributes:
        name, description, source: the study's name, what it is about, where it came from.
        blade: the blade's name or file; blade_data, blade_digest, nominal_omega: the loaded
            blade's content, digest and rotor speed vector (rad/s, b frame).
        compute: what each case computes (:data:`COMPUTE`, implied steps added).
        axes: name → values (in order); fixed: name → value.
        noise: None (the design's noise) or the fields of a NoiseSpec.
        methods: identification methods (:data:`METHODS`).
        node: the node of the RMS figures.
    """

    name: str
    description: str
    source: str
    blade: str
    blade_data: dict[str, Any]
    blade_digest: str
    nominal_omega: tuple[float, float, float]
    compute: tuple[str, ...]
    axes: dict[str, tuple[Any, ...]]
    fixed: dict[str, Any]
    noise: dict[str, Any] | None
    methods: tuple[str, ...]
    node: int

    def settings(self) -> dict[str, Any]:
        """What every case computes and how (part of each case's id)."""
        return {"compute": list(self.compute), "noise": self.noise,
                "methods": list(self.methods), "node": self.node}

    def cases(self) -> list[Case]:
        """Every case, in grid order (module docstring)."""
        names = list(self.axes)
        out = []
        for i, combo in enumerate(itertools.product(*(self.axes[n] for n in names))):
            given = {**self.fixed, **dict(zip(names, combo, strict=True))}
            out.append(self._case(i, given))
        return out

    def _case(self, index: int, given: dict[str, Any]) -> Case:
        params = {k: given.get(k, p.default) for k, p in PARAMETERS.items()}
        nominal = math.sqrt(sum(x * x for x in self._design_omega(given)))
        if given.get("rotor_speed") is not None:
            params["speed_ratio"] = params["rotor_speed"] / nominal
        else:
            params["rotor_speed"] = params["speed_ratio"] * nominal
        design_values = {k.removeprefix("design."): v for k, v in sorted(given.items())
                         if k.startswith("design.")}
        params.update({f"design.{k}": v for k, v in design_values.items()})
        design_values.setdefault("structural_damping", params["zeta_s"])
        des = DesignParameters(**design_values)
        text = json.dumps({"blade": self.blade_digest, "params": params,
                           "settings": self.settings()}, sort_keys=True)
        case_id = hashlib.sha256(text.encode()).hexdigest()[:16]
        return Case(index, case_id, params, des)

    def _design_omega(self, given: dict[str, Any]) -> tuple[float, ...]:
        omega = given.get("design.omega")
        return self.nominal_omega if omega is None else tuple(omega)


def presets() -> dict[str, str]:
    """The packaged presets: name → the first clause of the description."""
    out = {}
    for entry in sorted(resources.files("blade_study").joinpath("presets").iterdir(),
                        key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = yaml.safe_load(entry.read_text())
            desc = " ".join(str(data.get("description", "")).split())
            first = re.split(r"(?<=[.:;])\s", desc, maxsplit=1)[0]
            out[entry.name.removesuffix(".yaml")] = first.rstrip(":;")
    return out


def preset_data(name: str) -> dict[str, Any]:
    """The YAML mapping of preset ``name`` (to edit before :func:`parse_spec`).

    Raises:
        SpecError: no such preset.
    """
    entry = resources.files("blade_study").joinpath("presets", f"{name}.yaml")
    if not entry.is_file():
        raise SpecError(name, "", f"no such spec file or preset (presets: "
                        f"{', '.join(presets())})")
    data: dict[str, Any] = yaml.safe_load(entry.read_text())
    return data


def load_spec(name_or_path: str | Path) -> Spec:
    """The spec in YAML file ``name_or_path`` or the preset of that name.

    Raises:
        SpecError: unreadable file, YAML error, or a bad key (naming file and key).
    """
    path = Path(name_or_path)
    if path.is_file():
        src = str(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError) as exc:
            raise SpecError(src, "", f"cannot read it ({exc})") from None
        except yaml.YAMLError as exc:
            line = getattr(getattr(exc, "problem_mark", None), "line", None)
            where = f" at line {line + 1}" if line is not None else ""
            raise SpecError(src, "", f"not YAML{where}") from None
        return parse_spec(data, src)
    if path.suffix in (".yaml", ".yml") or "/" in str(name_or_path):
        raise SpecError(str(name_or_path), "", "no such spec file")
    return parse_spec(preset_data(str(name_or_path)), f"preset {name_or_path}")


def parse_spec(data: Any, source: str) -> Spec:
    """Check a spec mapping (every key, type and range; every design of the grid) and
    return it as a :class:`Spec`.

    Raises:
        SpecError: naming ``source`` and the first bad key.
    """
    if not isinstance(data, dict):
        raise SpecError(source, "", "expected a mapping of study keys")
    for key in data:
        if key not in TOP_KEYS:
            raise SpecError(source, str(key), f"unknown key (known: {', '.join(TOP_KEYS)})")
    name = data.get("study")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise SpecError(source, "study", f"expected a name of letters, digits, - and _, got "
                        f"{name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SpecError(source, "description", "expected a string")
    blade_name, blade_data, blade_digest, omega, channels = _blade(source,
                                                                   data.get("blade", "atr"))
    compute = _compute(source, data.get("compute"))
    axes = _axes(source, data.get("axes", {}))
    fixed = _fixed(source, data.get("fixed", {}), axes)
    _check_faults(source, axes, fixed, channels)
    if {"speed_ratio", "rotor_speed"} <= set(axes) | set(fixed):
        raise SpecError(source, "axes.rotor_speed" if "rotor_speed" in axes else
                        "fixed.rotor_speed", "give either speed_ratio or rotor_speed")
    spec = Spec(name, description.strip(), source, blade_name, blade_data, blade_digest,
                omega, compute, axes, fixed, _noise(source, data.get("noise", "design")),
                _methods(source, data.get("identification")), _node(source, data.get("node", 6)))
    _check_designs(spec)
    return spec


def _blade(source: str, value: Any) -> tuple[str, dict[str, Any], str,
                                              tuple[float, float, float], tuple[int, int]]:
    from blade_model.blade import load_blade
    from blade_model.errors import BladeError

    if not isinstance(value, str):
        raise SpecError(source, "blade", f"expected a blade name or file, got {value!r}")
    try:
        blade = load_blade(value)
    except BladeError as exc:
        raise SpecError(source, "blade", str(exc)) from None
    if blade.actuators is None or blade.sensors is None:
        raise SpecError(source, "blade", f"{value}: a study needs a blade with actuators and "
                        "sensors (e.g. atr)")
    data = json.loads(json.dumps(dict(blade.data), default=float))
    w = blade.motion.angular_velocity
    n_act = blade.actuators.n_actuators  # the sensors are co-located: one per actuator
    return value, data, blade.digest(), (float(w[0]), float(w[1]), float(w[2])), (n_act, n_act)


def _check_faults(source: str, axes: Mapping[str, tuple[Any, ...]], fixed: Mapping[str, Any],
                  channels: tuple[int, int]) -> None:
    """Every fault's channels exist on the blade (the key of the first that does not)."""
    from blade_loop.faults import FaultError, parse_fault

    given = [(f"axes.faults[{i}]", v) for i, v in enumerate(axes.get("faults", ()))]
    if "faults" in fixed:
        given.append(("fixed.faults", fixed["faults"]))
    for key, value in given:
        try:
            for part in fault_specs(value):
                parse_fault(part, *channels)
        except FaultError as exc:
            raise SpecError(source, key, str(exc)) from None


def _compute(source: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError(source, "compute", f"expected a non-empty list of {', '.join(COMPUTE)}")
    for i, item in enumerate(value):
        if item not in COMPUTE:
            raise SpecError(source, f"compute[{i}]", f"expected one of {', '.join(COMPUTE)}, "
                            f"got {item!r}")
    wanted = set(value)
    if "identification" in wanted:
        wanted |= {"run", "poles"}
    return tuple(c for c in COMPUTE if c in wanted)


def _checked(source: str, key: str, name: str, value: Any) -> Any:
    check = _check_name(name)
    assert check is not None
    try:
        return check(value)
    except (TypeError, ValueError) as exc:
        raise SpecError(source, key, str(exc)) from None


def _known(source: str, key: str, name: Any) -> str:
    if not isinstance(name, str) or _check_name(name) is None:
        known = [*PARAMETERS, *(f"design.{f}" for f in _DESIGN_TYPES)]
        raise SpecError(source, key, f"unknown case parameter (known: {', '.join(known)})")
    return name


def _axes(source: str, value: Any) -> dict[str, tuple[Any, ...]]:
    if not isinstance(value, dict):
        raise SpecError(source, "axes", "expected a mapping of case parameter → list of values")
    out = {}
    for name, values in value.items():
        key = f"axes.{name}"
        _known(source, key, name)
        if not isinstance(values, list):
            raise SpecError(source, key, f"expected a list of values, got {values!r}")
        if not values:
            raise SpecError(source, key, "empty axis (give at least one value)")
        out[name] = tuple(_checked(source, f"{key}[{i}]", name, v)
                          for i, v in enumerate(values))
        if len(set(map(repr, out[name]))) != len(values):
            raise SpecError(source, key, "a value appears twice")
    return out


def _fixed(source: str, value: Any, axes: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SpecError(source, "fixed", "expected a mapping of case parameter → value")
    out = {}
    for name, v in value.items():
        key = f"fixed.{name}"
        _known(source, key, name)
        if name in axes:
            raise SpecError(source, key, f"also an axis (axes.{name})")
        out[name] = _checked(source, key, name, v)
    return out


def _noise(source: str, value: Any) -> dict[str, Any] | None:
    if value == "design":
        return None
    if not isinstance(value, dict):
        raise SpecError(source, "noise", "expected 'design' or a mapping of "
                        f"{', '.join(NOISE_KEYS)}")
    checks: dict[str, Callable[[Any], Any]] = {
        "disturbance_std": _number(0.0), "command_std": _number(0.0),
        "sensor_std": _number(0.0),
        "disturbance_bandwidth_hz": _optional(_number(0.0, lo_open=True)),
        "elements": _optional(lambda v: _ints(v, 1)),
        "directions": lambda v: _ints(v, 0, 5),
    }
    out = {}
    for key, v in value.items():
        if key not in checks:
            raise SpecError(source, f"noise.{key}", f"unknown key (known: {', '.join(NOISE_KEYS)})")
        try:
            out[key] = checks[key](v)
        except (TypeError, ValueError) as exc:
            raise SpecError(source, f"noise.{key}", str(exc)) from None
    return out


def _ints(v: Any, lo: int, hi: int | None = None) -> list[int]:
    if not isinstance(v, list) or not v:
        msg = f"expected a non-empty list of integers, got {v!r}"
        raise TypeError(msg)
    out = [_integer(lo)(x) for x in v]
    if hi is not None and max(out) > hi:
        msg = f"expected integers in {lo}..{hi}, got {max(out)}"
        raise ValueError(msg)
    return out


def _methods(source: str, value: Any) -> tuple[str, ...]:
    if value is None:
        return ("dither", "output-only")
    if not isinstance(value, dict) or set(value) - {"methods"}:
        raise SpecError(source, "identification", "expected a mapping with the key 'methods'")
    methods = value.get("methods")
    if not isinstance(methods, list) or not methods:
        raise SpecError(source, "identification.methods",
                        f"expected a non-empty list of {', '.join(METHODS)}")
    for i, m in enumerate(methods):
        if m not in METHODS:
            raise SpecError(source, f"identification.methods[{i}]",
                            f"expected one of {', '.join(METHODS)}, got {m!r}")
    return tuple(m for m in METHODS if m in methods)


def _node(source: str, value: Any) -> int:
    try:
        return _integer(1)(value)
    except (TypeError, ValueError) as exc:
        raise SpecError(source, "node", str(exc)) from None


def _check_designs(spec: Spec) -> None:
    """Every distinct design of the grid is valid (the key of the first bad value)."""
    design_axes = [n for n in spec.axes if n.startswith("design.") or n == "zeta_s"]
    seen: set[str] = set()
    for combo in itertools.product(*(spec.axes[n] for n in design_axes)):
        given = {**spec.fixed, **dict(zip(design_axes, combo, strict=True))}
        case = spec._case(0, given)
        key = repr(case.design)
        if key in seen:
            continue
        seen.add(key)
        try:
            case.design.validate()
        except ValueError as exc:
            bad = str(exc).split("=")[0].removeprefix("design parameter ")
            where = next((f"{sect}.design.{bad}" for sect, names in
                          (("axes", spec.axes), ("fixed", spec.fixed))
                          if f"design.{bad}" in names), "axes.zeta_s")
            raise SpecError(spec.source, where, str(exc)) from None

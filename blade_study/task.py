"""The two kinds of task of a study: a design (:func:`compute_design`, once per distinct
design, cached by digest as :func:`blade_model.designfile.design_for` caches) and a case
(:func:`run_case`: the design's controller on the case's plant). Both are plain functions of
their arguments — what a Dask worker runs and what a serial run calls — and a case is
deterministic from its parameters and seed.

**The controller on another plant.** The design is made at the design's rotor speed (the
blade's, or ``design.omega``) and ζs; the case's plant is built at the case's rotor speed
(:func:`blade_model.plant.build_plant`) with the case's ζs. The loop layer's
:func:`blade_loop.direct.run_direct` takes the two apart already — its ``plant`` argument is
the simulated plant's model, the design only gives the controller (K, the Kalman filter's
Ad, Bd, C, M) — except for two things it reads from the design's parameters: the simulated
plant's ζs (``params.structural_damping``) and the loop delay (``params.delay_steps``, the
controller's register and the plant's delay line). :class:`LoopController` is the design's
controller with those two set to the case's plant (ζs = ``zeta_s``; delay = the design's +
``extra_delay``, the LQR gain padded with zeros on the commands in flight it does not know
of: the estimator still predicts with the applied command, which the plant reports), so
that :func:`run_direct`, :func:`blade_model.sampled_loop.loop_stability` and
:func:`blade_analysis.predict.loop_model` all see the same loop.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from blade_model import __version__
from blade_model.control import DesignParameters
from blade_model.control import digest as design_digest

if TYPE_CHECKING:
    from blade_analysis.predict import LoopModel
    from blade_loop.faults import Fault
    from blade_model.designfile import DesignFile
    from blade_model.noise import NoiseSpec
    from blade_model.plant import Plant
    from blade_model.sensorchain import AntiAliasFilter

    from .spec import Case, Spec

__all__ = ["DesignRequest", "LoopController", "compute_design", "design_request", "run_case"]

FloatArray = NDArray[np.float64]
QUANTITIES = ("F1", "F2", "F3", "M1", "M2", "M3")


@dataclasses.dataclass(frozen=True)
class DesignRequest:
    """What a design task needs: the blade's content and the design parameters."""

    blade_data: dict[str, Any]
    blade_source: str
    params: DesignParameters
    digest: str


def design_request(spec: Spec, case: Case) -> DesignRequest:
    """The design of ``case`` (its digest is the design cache's key)."""
    return DesignRequest(spec.blade_data, spec.blade, case.design,
                         design_digest(spec.blade_digest, case.design))


def compute_design(req: DesignRequest) -> bytes:
    """The design file of ``req`` as bytes: read from the design cache
    (:func:`blade_model.designfile.design_cache_dir`) when it holds the digest, else
    computed and stored there."""
    from blade_model.blade import blade_from_dict
    from blade_model.control import design
    from blade_model.designfile import DesignFileError, design_cache_dir, load_design, save_design
    from blade_model.plant import build_plant

    path = design_cache_dir() / f"{req.digest}.npz"
    if path.is_file():
        try:
            if load_design(path).digest == req.digest:
                return path.read_bytes()
        except DesignFileError:
            pass  # a damaged cache entry is recomputed
    blade = blade_from_dict(req.blade_data, req.blade_source)
    omega = None if req.params.omega is None else np.array(req.params.omega)
    des = design(build_plant(blade, omega), req.params)
    if des.digest != req.digest:
        msg = f"design digest {des.digest[:12]} differs from the requested {req.digest[:12]}"
        raise RuntimeError(msg)
    with tempfile.TemporaryDirectory() as tmp:
        out = save_design(des, blade, Path(tmp) / "design.npz")
        data = out.read_bytes()
    _store(path, data)
    return data


def _store(path: Path, data: bytes) -> Path | None:
    """Write ``data`` to ``path`` atomically (None when the cache folder is not writable)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError:
        return None
    return path


#: Designs and plants a worker keeps between cases (a study's cases share a few of each).
_DESIGNS: dict[str, DesignFile] = {}
_PLANTS: dict[tuple[str, tuple[float, ...]], Plant] = {}
_CACHE_SIZE = 8


def _design_file(digest: str, data: bytes) -> DesignFile:
    from blade_model.designfile import design_cache_dir, load_design

    if digest in _DESIGNS:
        return _DESIGNS[digest]
    path = design_cache_dir() / f"{digest}.npz"
    if not path.is_file() or path.stat().st_size != len(data):
        stored = _store(path, data)
        if stored is None:  # no cache to write to: a private copy
            path = Path(tempfile.mkdtemp()) / f"{digest}.npz"
            path.write_bytes(data)
    des = load_design(path)
    if des.digest != digest:
        msg = f"design file {path}: digest {des.digest[:12]}, expected {digest[:12]}"
        raise RuntimeError(msg)
    if len(_DESIGNS) >= _CACHE_SIZE:
        _DESIGNS.pop(next(iter(_DESIGNS)))
    _DESIGNS[digest] = des
    return des


def _plant(spec: Spec, omega: tuple[float, ...]) -> Plant:
    from blade_model.blade import blade_from_dict
    from blade_model.plant import build_plant

    key = (spec.blade_digest, omega)
    if key not in _PLANTS:
        if len(_PLANTS) >= _CACHE_SIZE:
            _PLANTS.pop(next(iter(_PLANTS)))
        blade = blade_from_dict(spec.blade_data, spec.blade)
        _PLANTS[key] = build_plant(blade, np.array(omega))
    return _PLANTS[key]


@dataclasses.dataclass(frozen=True)
class LoopController:
    """The design's controller as a case's loop runs it (module docstring): what
    :func:`run_direct`, the sampled loop and the loop model read of a design.

    Attributes:
        params: the design's parameters with the plant's ζs and the loop's delay.
        Ad, Bd, C, M, P_post: the design's Kalman filter (unchanged).
        K: (n_act, n_x + d n_act) the design's gain, zero on commands it does not know of.
        filter, controller_modes, digest: the design's.
    """

    params: DesignParameters
    Ad: FloatArray
    Bd: FloatArray
    C: FloatArray
    K: FloatArray
    M: FloatArray
    P_post: FloatArray
    filter: AntiAliasFilter | None
    controller_modes: int
    digest: str

    @classmethod
    def of(cls, des: DesignFile, zeta_s: float, extra_delay: int) -> LoopController:
        """``des`` on a plant of ζs ``zeta_s`` whose loop is ``extra_delay`` steps later
        than the design assumed."""
        p = des.params
        n_act = des.Bd.shape[1]
        gain = np.hstack([des.K, np.zeros((n_act, extra_delay * n_act))])
        params = dataclasses.replace(p, structural_damping=zeta_s,
                                     delay_steps=p.delay_steps + extra_delay)
        return cls(params, des.Ad, des.Bd, des.C, gain, des.M, des.P_post, des.filter,
                   des.controller_modes, des.digest)


def case_omega(spec: Spec, case: Case) -> tuple[float, ...]:
    """The plant's rotor speed vector of ``case`` (rad/s, b frame): the design's direction
    at the case's speed."""
    base = np.array(spec.nominal_omega if case.design.omega is None else case.design.omega)
    w = base / np.linalg.norm(base) * float(case.params["rotor_speed"])
    return tuple(float(x) for x in w)


def base_row(spec: Spec, case: Case, digest: str) -> dict[str, Any]:
    """The columns every row has: the case, its parameters, provenance and status."""
    return {"case": case.index, "case_id": case.case_id, **case.params, "study": spec.name,
            "software_version": __version__, "blade_digest": spec.blade_digest,
            "design_digest": digest, "status": "ok", "error": None}


def run_case(spec: Spec, case: Case, design: bytes) -> dict[str, Any]:
    """The row of ``case`` (its parameters and results; a failure is an ``error`` row
    naming the exception, never raised: the study goes on)."""
    t0 = time.perf_counter()
    req = design_request(spec, case)
    row = base_row(spec, case, req.digest)
    try:
        row.update(case_results(spec, case, _design_file(req.digest, design)))
    except Exception as exc:  # any failure of a case is that case's row
        row.update(status="error", error=f"{type(exc).__name__}: {exc}".splitlines()[0])
    row["elapsed_s"] = time.perf_counter() - t0
    return row


def case_noise(spec: Spec, des: DesignFile | LoopController, sensor_std: float) -> NoiseSpec:
    """The case's noise: the spec's, or the design's (as :func:`run_direct` assumes)."""
    from blade_model.noise import NoiseSpec

    if spec.noise is None:
        return NoiseSpec.from_design(cast("Any", des), sensor_std)
    fields = dict(spec.noise)
    for key in ("elements", "directions"):
        if fields.get(key) is not None:
            fields[key] = tuple(fields[key])
    return NoiseSpec(**fields)


def case_results(spec: Spec, case: Case, des: DesignFile) -> dict[str, Any]:
    """The results of ``case`` with design ``des`` (what :data:`.spec.COMPUTE` names)."""
    from blade_model.dither import parse_dither
    from blade_model.sampled_loop import loop_stability

    p = case.params
    plant = _plant(spec, case_omega(spec, case))
    ctl = LoopController.of(des, p["zeta_s"], p["extra_delay"])
    kind, zs, dt = str(p["plant"]), float(p["zeta_s"]), ctl.params.dt
    lin = "linear" if kind == "nonlinear" else kind
    out: dict[str, Any] = {"loop_delay": ctl.params.delay_steps,
                           "controller_modes": ctl.controller_modes}
    closed = p["loop"] == "closed"
    if "stability" in spec.compute and closed:
        st = loop_stability(ctl, plant, lin, zs, ctl.filter)
        out.update({"stable": st.stable, "growth_rate": st.growth_rate,
                    "worst_mode": st.mode, "worst_frequency_hz": st.frequency_hz,
                    "worst_mode_frequency_hz": st.mode_frequency_hz,
                    "spectral_radius": st.spectral_radius,
                    "worst_damping_ratio": st.worst_damping_ratio})
    loop = None
    if "poles" in spec.compute:
        loop = _loop_model(plant, ctl, kind, zs, closed)
        out.update(_pole_columns(loop, des.classes))
    steps = max(1, round(float(p["duration"]) / dt))
    noise = case_noise(spec, ctl, plant.sensors.noise_std)
    dither = None
    if p["dither"] != "none":
        dither = dataclasses.replace(parse_dither(str(p["dither"])), seed=int(p["seed"]))
    if "predicted_rms" in spec.compute:
        out.update(_predicted(plant, ctl, lin, zs, noise, steps, dither, spec.node, closed))
    if "run" in spec.compute:
        from blade_loop.direct import run_direct
        from blade_model.control import Design

        faults = _faults(plant, str(p["faults"]))
        res = run_direct(plant, cast("Design", ctl), steps, int(p["seed"]), noise=noise,
                         observe_nodes=(spec.node,), plant_kind=kind, dither=dither,
                         open_loop=not closed, faults=faults)
        rms = res.rms_node()
        vals = np.concatenate([rms["F"], rms["M"]])
        out.update({f"rms.{q}": float(v) for q, v in zip(QUANTITIES, vals, strict=True)})
        if "faults" in spec.axes or "faults" in spec.fixed:
            out.update(_fault_rms(res.node_states[:, 0, :6], faults, dt))
        out.update({"clamp_count": res.clamp_count, "command_limited": res.command_limited,
                    "monitor_trip_step": res.monitor_trip_step})
        if "identification" in spec.compute:
            assert loop is not None
            out.update(_identified(spec, res.us, res.w, res.dither, dt, loop, des.classes))
    return out


def _faults(plant: Plant, value: str) -> tuple[Fault, ...]:
    """The faults of a case's ``faults`` value on ``plant``."""
    from blade_loop.faults import parse_fault

    from .spec import fault_specs

    n_act, n_s = plant.layout.n_actuators, plant.linear.SM.shape[0]
    return tuple(parse_fault(f, n_act, n_s) for f in fault_specs(value))


def _fault_rms(loads: FloatArray, faults: tuple[Fault, ...], dt: float) -> dict[str, Any]:
    """The first fault's onset and the node RMS from it to the run's end (NaN without a
    fault, or with one that sets in after the run)."""
    onset = min((f.onset(dt) for f in faults), default=None)
    out: dict[str, Any] = {"fault_onset_s": math.nan if onset is None else onset * dt}
    vals = np.full(len(QUANTITIES), math.nan)
    if onset is not None and onset < len(loads):
        vals = np.sqrt(np.mean(loads[onset:] ** 2, axis=0))
    out.update({f"fault_rms.{q}": float(v) for q, v in zip(QUANTITIES, vals, strict=True)})
    return out


def _loop_model(plant: Plant, ctl: LoopController, kind: str, zs: float, closed: bool
                ) -> LoopModel:
    """The loop that runs (``closed`` False: the open loop), its poles labelled."""
    from blade_analysis.predict import loop_model

    return loop_model(plant, ctl if closed else None, kind, zs, ctl.params.dt,
                      ctl.params.modes, ctl.filter)


def _pole_columns(loop: LoopModel, classes: tuple[str, ...]) -> dict[str, Any]:
    """Per design mode, the frequency and damping of its physical pole in the loop (NaN
    when no pole is that mode's), and the smallest of those damping ratios."""
    out: dict[str, Any] = {}
    zetas = []
    for c in classes:
        pole = loop.physical.get(c)
        f, z = (pole.frequency_hz, pole.damping_ratio) if pole else (math.nan, math.nan)
        out[f"cl.{c}.f_hz"], out[f"cl.{c}.zeta"] = f, z
        zetas.append(z)
    finite = [z for z in zetas if math.isfinite(z)]
    out["cl.min_zeta"] = min(finite) if finite else math.nan
    return out


def _predicted(plant: Plant, ctl: LoopController, kind: str, zs: float, noise: NoiseSpec,
               steps: int, dither: Any, node: int, closed: bool) -> dict[str, Any]:
    """The node RMS predicted from the sampled loop over the run (noise, plus the dither's
    part from rest when one runs; ``closed`` False: the open loop)."""
    from blade_model.dither import Dither
    from blade_model.sampled_loop import combined_rms, dither_rms, predicted_rms

    dt, modes = ctl.params.dt, ctl.params.modes
    des = ctl if closed else None
    parts = [predicted_rms(des, plant, kind, zs, ctl.filter, noise, steps, dt, modes, node)]
    if dither is not None:
        d = Dither(dither, plant.layout.n_actuators, dt)
        parts.append(dither_rms(des, plant, kind, zs, ctl.filter, d, dt, modes, node, steps))
    rms = combined_rms(*parts)
    vals = np.concatenate([rms["F"], rms["M"]])
    return {f"pred_rms.{q}": float(v) for q, v in zip(QUANTITIES, vals, strict=True)}


def legacy_output_only() -> Any:
    """The output-only settings before the spatial whitening (unwhitened, 8 references by
    pivoted QR, MAC 0.95 between orders): method ``output-only-legacy``."""
    from blade_analysis.identify import Settings
    from blade_analysis.stabilization import StabilityCriteria

    return Settings(ssi_whiten=False, ssi_refs=8, ssi_criteria=StabilityCriteria(
        damping_tol=0.15, mac_min=0.95, min_share=0.3))


def _identified(spec: Spec, us: FloatArray, w: FloatArray, dither: FloatArray | None,
                dt: float, loop: LoopModel, classes: tuple[str, ...]) -> dict[str, Any]:
    """Per method that applies to the record (``dither`` to a dithered one, the others to
    an ambient one) and design mode: the identified mode paired with the mode's loop pole
    (:func:`blade_analysis.predict.paired_by_class`), f, ζ and their standard errors (NaN:
    not found), and how many design modes were found."""
    from blade_analysis.identify import identify_dither, identify_io, identify_output_only
    from blade_analysis.predict import paired_by_class

    out: dict[str, Any] = {}
    for method in spec.methods:
        if (method == "dither") != (dither is not None):
            continue
        if method == "dither":
            assert dither is not None
            res = identify_dither(us, dither, dt)
        elif method == "output-only":
            res = identify_output_only(us, dt)
        elif method == "output-only-legacy":
            res = identify_output_only(us, dt, legacy_output_only())
        else:
            res = identify_io(us, w, dt)
        found = paired_by_class(res.modes, loop)
        out[f"id.{method}.found"] = sum(c in found for c in classes)
        for c in classes:
            m = found.get(c)
            vals = ((m.frequency_hz, m.damping_ratio, m.frequency_std_hz, m.damping_ratio_std)
                    if m else (math.nan,) * 4)
            for name, v in zip(("f_hz", "zeta", "f_std_hz", "zeta_std"), vals, strict=True):
                out[f"id.{method}.{c}.{name}"] = float(v)
    return out

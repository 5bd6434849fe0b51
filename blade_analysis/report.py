"""The analysis of a closed-loop run (and an optional open-loop baseline) and its report.

:func:`analyze` identifies the modes of each run from what a test rig measures (the sensor
voltages: output-only SSI-COV), pairs them by frequency and mode shape (MAC at the sensors)
with the poles of the loop that ran (:func:`.predict.loop_model`: the sampled closed loop of
the plant kind and ζs the recording names, with its sensor filter, estimator and controller,
each pole a physical mode or an estimator pole) and puts them next to the design's own
13-mode figure and the paper's Table 4. The input–output identification from the recorded
disturbance w is the *simulation check* (w is not measurable on a rotor), labelled as such
in the report and the JSON; it is the only identification that reads w, and no
identification reads the plant state (the node loads are used for the load figures only).
:func:`write_report` renders every figure and an HTML page (plus ``analysis.json``) into a
directory; :func:`build_report` does both from recordings or direct-call loop results.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import html
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from blade_loop.direct import LoopResult
from blade_model import provenance
from blade_model.blade import Blade
from blade_model.control import Design, controllability
from blade_model.control import design as make_design
from blade_model.designfile import DesignFile
from blade_model.jsonsafe import strict
from blade_model.plant import Plant, build_plant
from blade_model.sampled_loop import recorded_dither_rms
from blade_model.validation import table4_paper

from . import figures
from .errors import AnalysisError
from .identify import (
    DITHER,
    IO,
    OUTPUT_ONLY,
    Identification,
    Settings,
    identify_dither,
    identify_io,
    identify_output_only,
)
from .predict import (
    Campbell,
    LoopModel,
    Pairing,
    Predictions,
    campbell,
    loop_model,
    pair_modes,
    predictions,
)
from .progress import Progress, quiet
from .recording import LoopInfo, MeasuredRun, RunData, loop_info, read_recording
from .stabilization import mac

__all__ = ["PAIR_FREQUENCY_TOL", "PAIR_MAC_MIN", "SIMULATION_CHECK", "Analysis", "analyze",
           "build_report", "json_summary", "mode_rows", "mode_table", "write_report"]

#: The identification method that reads the recorded disturbance w (simulation check only).
SIMULATION_CHECK = IO
#: Pairing of identified with predicted poles: relative frequency tolerance, MAC threshold.
PAIR_FREQUENCY_TOL = 0.03
PAIR_MAC_MIN = 0.5


@dataclasses.dataclass(frozen=True)
class Analysis:
    """Everything the report shows.

    Attributes:
        closed: the analysed run (normally closed loop); baseline: the open-loop run or None.
        plant: the plant the predictions and labels come from (None: no blade known).
        design: the design (None when unknown).
        predictions: open-loop and design predictions (None without a plant).
        identified: identification results keyed "closed dither", "closed output-only",
            "closed io", "open …" (those available; "dither": IO from the recorded dither,
            when one ran; "io" is the simulation check from the recorded disturbance w).
        provenance: what produced the report (recording, blade, design, software).
        loops: per run ("closed", "open"), the loop that ran (absent without plant/design).
        info: per run, what ran (plant kind, ζs, design digest, seed).
        pairings: per identification key, its pairing with the loop that ran.
        dither_loads: per run with a dither, the dither's effect on the node loads
            (:func:`_dither_loads`).
    """

    closed: RunData
    baseline: RunData | None
    plant: Plant | None
    design: Design | DesignFile | None
    predictions: Predictions | None
    identified: dict[str, Identification]
    provenance: dict[str, str]
    loops: dict[str, LoopModel] = dataclasses.field(default_factory=dict)
    info: dict[str, LoopInfo] = dataclasses.field(default_factory=dict)
    pairings: dict[str, Pairing] = dataclasses.field(default_factory=dict)
    dither_loads: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    def primary(self, which: str = "closed") -> Identification | None:
        """The result of ``which`` ("closed"/"open") from the measured signals (the dither
        method when a dither ran, else output-only), else the simulation check."""
        for method in (DITHER, OUTPUT_ONLY, IO):
            res = self.identified.get(f"{which} {method}")
            if res is not None:
                return res
        return None

    def which(self, key: str) -> str:
        """"closed" or "open": the run an identification key is about."""
        return "closed" if key.startswith("closed") or self.baseline is None else "open"

    def run_of(self, key: str) -> RunData:
        """The run an identification key is about."""
        return self.closed if self.which(key) == "closed" or self.baseline is None \
            else self.baseline


def _software_version() -> str:
    git = provenance.git_commit(short=True)
    return provenance.version() if git is None else f"{provenance.version()} (git {git[0]})"


def _plant_for(run: RunData, design: Design | DesignFile | None, blade: Blade | None
               ) -> Plant | None:
    b = blade or (design.blade if isinstance(design, DesignFile) else None) or run.blade
    if b is None:
        return None
    omega = None
    if design is not None and design.params.omega is not None:
        omega = np.asarray(design.params.omega, dtype=float)
    return build_plant(b, omega)


def _identify_measured(run: MeasuredRun, which: str, settings: Settings, progress: Progress
                       ) -> dict[str, Identification]:
    """Identification from the measured signals only (a :class:`MeasuredRun` carries no
    disturbance and no plant state): output-only, and IO from the recorded dither when one
    ran."""
    out = {}
    if run.dither is not None and np.any(np.std(run.dither, axis=0) > 0):
        out[f"{which} {DITHER}"] = identify_dither(run.us, run.dither, run.dt, settings,
                                                  progress)
    out[f"{which} {OUTPUT_ONLY}"] = identify_output_only(run.us, run.dt, settings, progress)
    return out


def _simulation_check(run: RunData, which: str, settings: Settings, progress: Progress
                      ) -> dict[str, Identification]:
    """The simulation check: input–output from the recorded disturbance w (not measurable
    on a rotor); the only identification that reads w."""
    if run.w is not None and np.any(np.std(run.w, axis=0) > 0):
        return {f"{which} {SIMULATION_CHECK}": identify_io(run.us, run.w, run.dt, settings,
                                                           progress)}
    return {}


def _identify(run: RunData, which: str, settings: Settings, progress: Progress
              ) -> dict[str, Identification]:
    out = _identify_measured(run.measured(), which, settings, progress)
    out.update(_simulation_check(run, which, settings, progress))
    return out


def _dither_loads(run: RunData, des: Design | DesignFile, plant: Plant, inf: LoopInfo
                  ) -> dict[str, Any]:
    """The dither's effect on the loads at the recorded node (node 6 by default): its
    predicted part of the RMS of F, M, V, Ω over the run from rest, exact for the recorded
    dither on the loop that ran (:func:`blade_model.sampled_loop.recorded_dither_rms`), and
    the measured RMS when the plant state was recorded.

    The RMS without the dither is not estimated from the dithered run: where the dither
    dominates, ``sqrt(measured² − dither²)`` is all cross-term; the loop's summary predicts
    it, and ``bench/bench_identification_mc.py`` measures ambient against dithered runs.
    """
    assert run.dither is not None
    node = run.nodes[0] if run.nodes else 6
    kind = "linear" if inf.plant_kind == "nonlinear" else inf.plant_kind
    zs = inf.structural_damping if inf.structural_damping is not None else 0.0
    ctrl = None if run.open_loop is True else des
    part = recorded_dither_rms(ctrl, plant, kind, zs, des.filter, run.dither, run.dt,
                               des.params.modes, node)
    meta = run.metadata.get("blade_run", {})
    spec = meta.get("user.loop.dither") or meta.get("loop.dither") or "recorded on dither"
    out: dict[str, Any] = {"dither": spec, "node": node,
                           "predicted_dither_rms": {k: [float(x) for x in v]
                                                    for k, v in part.items()}}
    if run.node_states is not None:
        rms = np.sqrt(np.mean(run.node_states[:, 0, :] ** 2, axis=0))
        meas = {"F": rms[0:3], "M": rms[3:6], "V": rms[6:9], "Omega": rms[9:12]}
        out["measured_rms"] = {k: [float(x) for x in v] for k, v in meas.items()}
    return out


def _label(res: Identification, loop: LoopModel) -> tuple[Identification, Pairing]:
    """Pair the identified modes with the loop's poles; a mode paired with a physical pole
    takes its class, the others stay unlabelled (estimator pole, alias or nothing)."""
    pr = pair_modes([m.frequency_hz for m in res.modes], [m.damping_ratio for m in res.modes],
                    [m.shape for m in res.modes], loop, mac_min=PAIR_MAC_MIN,
                    frequency_tol=PAIR_FREQUENCY_TOL)
    modes = []
    for m, pi, mc in zip(res.modes, pr.pole_of, pr.mac_of, strict=True):
        pole = loop.poles[pi] if pi is not None else None
        lab = pole.mode if pole is not None and pole.kind == "physical" else None
        modes.append(m.replace(label=lab, label_mac=mc))
    return dataclasses.replace(res, modes=modes), pr


def analyze(run: RunData, baseline: RunData | None = None, *, plant: Plant | None = None,
            design: Design | DesignFile | None = None, blade: Blade | None = None,
            settings: Settings | None = None, progress: Progress = quiet) -> Analysis:
    """Identify the modes of ``run`` (and ``baseline``), pair them with the loop that ran.

    What ran (plant kind, ζs, design digest, seed) comes from the recordings' ``loop.*``
    metadata; a recording without them falls back to the design file (the provenance says
    so).

    Args:
        run: the closed-loop run (any run; the labels say what it is).
        baseline: an open-loop run of the same blade, or None.
        plant: the plant (else rebuilt from the design's or the recording's blade).
        design: the design (else the recording's attached design file).
        blade: the blade when neither the design nor the recording carries one.
        settings: identification settings.
        progress: progress callback (stderr bars from the CLI).
    """
    st = Settings() if settings is None else settings
    des = design if design is not None else run.design
    if plant is None:
        progress("model: steady state and modes", 0.0)
        plant = _plant_for(run, des, blade)
        progress("model: steady state and modes", 1.0)
    d_zs = des.params.structural_damping if des is not None else None
    d_dig = des.digest if des is not None else None
    runs = {"closed": run} if baseline is None else {"closed": run, "open": baseline}
    info = {k: loop_info(r, d_zs, d_dig) for k, r in runs.items()}
    if des is not None:
        for k, inf in info.items():
            if inf.design_digest and inf.design_digest != des.digest:
                info[k] = dataclasses.replace(inf, notes=(
                    *inf.notes, f"the {k}-loop run's design digest {inf.design_digest[:12]} "
                    f"is not the design file's {des.digest[:12]}: the predictions are of the "
                    "design file"))
    pred = None
    loops: dict[str, LoopModel] = {}
    if plant is not None:
        if run.us.shape[1] != plant.linear.SM.shape[0]:
            msg = (f"{run.source}: {run.us.shape[1]} sensor channels but the blade "
                   f"{plant.blade.name!r} has {plant.linear.SM.shape[0]}")
            raise AnalysisError(msg)
        progress("predictions", 0.0)
        pred = predictions(plant, des, structural_damping=info["closed"].structural_damping,
                           full_closed_loop=False)
        if des is not None:
            for k, r in runs.items():
                inf = info[k]
                zs = inf.structural_damping if inf.structural_damping is not None else 0.0
                ctrl = None if (k == "open" or r.open_loop is True) else des
                loops[k] = loop_model(plant, ctrl, inf.plant_kind, zs, r.dt,
                                      des.params.modes, des.filter)
        progress("predictions", 1.0)
    identified = _identify(run, "closed" if run.open_loop is not True else "open", st,
                           progress)
    if baseline is not None:
        identified.update(_identify(baseline, "open", st, progress))
    pairings: dict[str, Pairing] = {}
    for k in list(identified):
        lp = loops.get("closed" if k.startswith("closed") or baseline is None else "open")
        if lp is not None:
            identified[k], pairings[k] = _label(identified[k], lp)
    lc = loops.get("closed")
    prov = {
        "recording": run.source,
        "baseline": baseline.source if baseline is not None else "none",
        "loop that ran": (f"{lc.describe()}; {info['closed'].describe()}" if lc is not None
                          else f"{info['closed'].describe()} (no plant or design: no "
                          "prediction)"),
        "blade": (f"{plant.blade.name} ({plant.blade.source}), sha256 "
                  f"{plant.blade.digest()[:16]}…") if plant is not None else "unknown",
        "design": (f"sha256 {des.digest[:16]}…, {des.params.modes} modes, "
                   f"{des.params.rate_hz:g} Hz, delay {des.params.delay_steps} steps, "
                   f"ζs = {des.params.structural_damping:g}")
        if des is not None else "unknown (no design file)",
        "software": f"active-blade-loop {_software_version()}",
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "criteria": f"(IO) {st.criteria.describe()}",
        "identification": (("with the recorded dither as input (the run had one): IO "
                            f"{st.weighting.upper()} per band, horizons "
                            f"{', '.join(str(h) for h in st.dither_horizons)}, criteria: "
                            f"{st.dither_criteria.describe()}; "
                            if run.dither is not None else "")
                           + "from the measured sensor voltages only: output-only SSI-COV "
                           "per frequency band ("
                           + ("spatially whitened channels, " if st.ssi_whiten else "")
                           + (f"{st.ssi_refs} references" if st.ssi_refs else
                              "every channel a reference")
                           + "), orders up to "
                           f"{st.ssi_max_order}, criteria: "
                           f"{getattr(st, 'ssi_criteria', st.criteria).describe()}; standard "
                           f"errors by a delete-one jackknife over {st.ssi_segments} segments; "
                           "simulation check (reads the recorded disturbance w, not "
                           f"measurable on a rotor): IO {st.weighting.upper()} subspace, "
                           f"horizon {st.horizon}, orders {st.min_order}–{st.max_order} step "
                           f"{st.order_step}; ζ standard error from {st.segments} segments "
                           "(std / √segments); pairing with the loop's poles: frequency "
                           f"within {100 * PAIR_FREQUENCY_TOL:g} % and MAC ≥ {PAIR_MAC_MIN:g} "
                           "on the sensor channels"),
    }
    notes = [n for inf in info.values() for n in inf.notes]
    if notes:
        prov["notes"] = "; ".join(dict.fromkeys(notes))
    loads = {k: _dither_loads(r, des, plant, info[k]) for k, r in runs.items()
             if r.dither is not None and des is not None and plant is not None}
    return Analysis(run, baseline, plant, des, pred, identified, prov, loops, info, pairings,
                    loads)


def _f(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _design_of(an: Analysis, label: str | None) -> tuple[float | None, float | None]:
    """The design's own (13-mode, eig(Ad − Bd K)) closed-loop figure of a design mode."""
    if label is None or an.predictions is None:
        return None, None
    cl = an.predictions.closed_of(label)
    return (None, None) if cl is None else cl


def _pole_index(loop: LoopModel, pole: object) -> int:
    return next(i for i, p in enumerate(loop.poles) if p is pole)


def mode_rows(an: Analysis, key: str) -> list[dict[str, Any]]:
    """Rows of one identification, one per identified mode, with the comparison columns.

    Keys: class (the physical mode of the paired pole; None: paired with an estimator pole,
    an alias or nothing), frequency_hz, damping_ratio, damping_ratio_std, frequency_std_hz,
    method, mac (with the paired pole), predicted_frequency_hz / predicted_damping_ratio (the
    paired pole of the loop that ran), paired_pole (its name: ``bf1``, ``estimator (near
    bf2)``, ``alias (near tors7)``), design_frequency_hz / design_damping_ratio (closed loop:
    the design's 13-mode eig(Ad − Bd K)), paper_table4 (closed loop), near_estimator_pole,
    alias_of.
    """
    res = an.identified.get(key)
    if res is None:
        return []
    closed = key.startswith("closed")
    loop = an.loops.get(an.which(key))
    pr = an.pairings.get(key)
    t4 = table4_paper()
    rows = []
    for i, m in enumerate(res.modes):
        row: dict[str, Any] = {
            "class": m.label, "frequency_hz": m.frequency_hz,
            "damping_ratio": m.damping_ratio, "damping_ratio_std": _f(m.damping_ratio_std),
            "frequency_std_hz": _f(m.frequency_std_hz), "predicted_frequency_hz": None,
            "predicted_damping_ratio": None, "method": m.method, "mac": _f(m.label_mac),
            "paired_pole": None,
        }
        pi = pr.pole_of[i] if pr is not None else None
        if loop is not None and pi is not None:
            pole = loop.poles[pi]
            row["predicted_frequency_hz"] = pole.frequency_hz
            row["predicted_damping_ratio"] = pole.damping_ratio
            row["paired_pole"] = pole.name
            if pole.kind == "estimator":
                row["near_estimator_pole"] = True
            elif pole.kind == "alias" and an.plant is not None:
                f_true = float(an.plant.modes.frequency_hz[an.plant.modes.index_of(pole.mode)])
                row["alias_of"] = f"{pole.mode} ({f_true:.0f} Hz)"
        if closed:
            row["design_frequency_hz"], row["design_damping_ratio"] = _design_of(an, m.label)
            row["paper_table4"] = t4.get(m.label) if m.label is not None else None
        rows.append(row)
    return rows


def _classes(an: Analysis, which: str) -> list[str]:
    """Every design mode and every predicted physical mode below Nyquist, by frequency."""
    loop = an.loops.get(which)
    out: list[str] = list(loop.physical) if loop is not None else []
    if an.predictions is not None:
        out += [c for c in an.predictions.closed_classes if c not in out]
    if an.plant is None:
        return out
    f = {c: float(x) for c, x in zip(an.plant.modes.classes, an.plant.modes.frequency_hz,
                                      strict=True)}
    if loop is not None:
        f.update({c: p.frequency_hz for c, p in loop.physical.items()})
    return sorted(out, key=lambda c: f.get(c, math.inf))


def mode_table(an: Analysis, key: str) -> list[dict[str, Any]]:
    """One row per design mode and per predicted physical mode below Nyquist of the loop
    that ran, identified or not (then ``reason`` says why).

    Keys: class, design_mode, predicted_frequency_hz / predicted_damping_ratio (the loop that
    ran), design_frequency_hz / design_damping_ratio (the design's 13-mode figure; closed
    loop), paper_table4 (closed loop), identified, frequency_hz, damping_ratio,
    damping_ratio_std, damping_ratio_2sigma, frequency_std_hz, mac, method, reason (None
    when identified).
    """
    res = an.identified.get(key)
    if res is None:
        return []
    which = an.which(key)
    closed = which == "closed" and an.run_of(key).open_loop is not True
    loop = an.loops.get(which)
    pr = an.pairings.get(key)
    t4 = table4_paper()
    design_classes = an.predictions.closed_classes if an.predictions is not None else ()
    band = res.settings.fmax_fraction / res.dt
    by_pole: dict[int, int] = {}
    if pr is not None:
        by_pole = {pi: i for i, pi in enumerate(pr.pole_of) if pi is not None}
    rows = []
    for cls in _classes(an, which):
        pole = loop.physical.get(cls) if loop is not None else None
        row: dict[str, Any] = {
            "class": cls, "design_mode": cls in design_classes,
            "predicted_frequency_hz": pole.frequency_hz if pole is not None else None,
            "predicted_damping_ratio": pole.damping_ratio if pole is not None else None,
            "identified": False, "frequency_hz": None, "damping_ratio": None,
            "damping_ratio_std": None, "damping_ratio_2sigma": None, "frequency_std_hz": None,
            "mac": None, "method": res.method, "reason": None,
        }
        if closed:
            row["design_frequency_hz"], row["design_damping_ratio"] = _design_of(an, cls)
            row["paper_table4"] = t4.get(cls)
        if pole is None or loop is None:
            kind = an.info[which].plant_kind if which in an.info else "?"
            row["reason"] = (f"no predicted pole: the loop that ran ({kind} plant) has no "
                             "physical pole of this mode" if loop is not None else
                             "no prediction (no plant or design)")
            rows.append(row)
            continue
        pi = _pole_index(loop, pole)
        k = by_pole.get(pi)
        if k is not None:
            m = res.modes[k]
            row.update(identified=True, frequency_hz=m.frequency_hz,
                       damping_ratio=m.damping_ratio,
                       damping_ratio_std=_f(m.damping_ratio_std),
                       damping_ratio_2sigma=_f(2 * m.damping_ratio_std),
                       frequency_std_hz=_f(m.frequency_std_hz), mac=_f(m.label_mac))
        elif pole.frequency_hz >= band:
            row["reason"] = (f"outside the band: predicted at {pole.frequency_hz:.1f} Hz, "
                             f"above the identification band ({band:g} Hz = "
                             f"{res.settings.fmax_fraction:g} × the sampling rate)")
        elif pr is not None and pi in pr.best:
            row["reason"], row["mac"] = _why_unpaired(res, pr, loop, pi)
        else:
            row["reason"] = (f"no stable pole: none identified within "
                             f"{100 * PAIR_FREQUENCY_TOL:g} % of {pole.frequency_hz:.2f} Hz")
        rows.append(row)
    return rows


def _why_unpaired(res: Identification, pr: Pairing, loop: LoopModel, pi: int
                  ) -> tuple[str, float]:
    """Why the loop's pole ``pi`` got no identified mode although some lie near it."""
    pole = loop.poles[pi]
    near = [j for j, m in enumerate(res.modes)
            if abs(m.frequency_hz / pole.frequency_hz - 1) < PAIR_FREQUENCY_TOL]
    macs = {j: float(mac(res.modes[j].shape, pole.shape)[0, 0]) for j in near}
    free = [j for j in near if pr.pole_of[j] is None]
    if free:
        j = max(free, key=lambda k: macs[k])
        return (f"MAC below the threshold: the identified pole at "
                f"{res.modes[j].frequency_hz:.2f} Hz has MAC {macs[j]:.2f} < {PAIR_MAC_MIN:g} "
                "with the predicted shape", macs[j])
    j = max(near, key=lambda k: macs[k])
    other = pr.pole_of[j]
    name = loop.poles[other].name if other is not None else "?"
    return (f"no stable pole of its own: the identified pole at {res.modes[j].frequency_hz:.2f} "
            f"Hz is {name}'s (MAC with {pole.mode}'s shape {macs[j]:.2f} "
            f"{'<' if macs[j] < PAIR_MAC_MIN else '≥'} {PAIR_MAC_MIN:g})", macs[j])


def _loop_doc(an: Analysis, which: str) -> dict[str, Any]:
    inf = an.info.get(which)
    lp = an.loops.get(which)
    if inf is None:
        return {}
    return {"plant_kind": inf.plant_kind, "structural_damping": inf.structural_damping,
            "design_digest": inf.design_digest, "seed": inf.seed,
            "duration_s": inf.duration_s,
            "nyquist_hz": 0.5 / an.run_of(which).dt,
            "predicted_from": lp.describe() if lp is not None else None,
            "notes": list(inf.notes)}


def _identified_doc(an: Analysis, key: str) -> dict[str, Any]:
    table = mode_table(an, key)
    rows = mode_rows(an, key)
    return {
        "method": an.identified[key].method,
        "modes": table,
        "not_identified": [{"class": r["class"], "reason": r["reason"]} for r in table
                           if not r["identified"]],
        "estimator_poles": [r for r in rows if r.get("near_estimator_pole")],
        "unlabelled_poles": [r for r in rows if r["class"] is None
                             and not r.get("near_estimator_pole")],
    }


def json_summary(an: Analysis) -> dict[str, Any]:
    """The ``--json`` document (``analysis.json``).

    ``modes``: one row per design mode and predicted physical mode below Nyquist
    (:func:`mode_table`) from the measured sensors (output-only); ``not_identified``: the
    missing ones with the reason; ``estimator_poles`` / ``unlabelled_poles``: identified
    poles paired with an estimator pole / with an alias or nothing; ``loop``: what ran;
    ``simulation_check``: the same from the recorded disturbance w (IO; simulation only);
    ``baseline``: the open-loop run's.
    """
    which = "closed" if an.primary("closed") is not None else "open"
    prim = an.primary(which)
    doc: dict[str, Any] = {"recording": an.closed.source, "duration_s": an.closed.duration_s,
                           "loop": _loop_doc(an, "closed")}
    if prim is not None:
        doc.update(_identified_doc(an, f"{which} {prim.method}"))
        doc["input"] = {OUTPUT_ONLY: "measured sensor voltages only",
                        DITHER: "the recorded dither (input) and the measured sensor voltages",
                        }.get(prim.method, "the recorded disturbance w (simulation check)")
        oo = f"{which} {OUTPUT_ONLY}"
        if prim.method == DITHER and oo in an.identified:
            doc["output_only"] = {"input": "measured sensor voltages only",
                                  **_identified_doc(an, oo)}
    else:
        doc.update(method=None, modes=[], not_identified=[], estimator_poles=[],
                   unlabelled_poles=[])
    sim = f"{which} {SIMULATION_CHECK}"
    if prim is not None and prim.method != SIMULATION_CHECK and sim in an.identified:
        doc["simulation_check"] = {
            "input": "the recorded disturbance w (simulation only, not measurable on a rotor)",
            **_identified_doc(an, sim)}
    if an.baseline is not None:
        b = an.primary("open")
        if b is not None:
            base: dict[str, Any] = {"recording": an.baseline.source,
                                    "duration_s": an.baseline.duration_s,
                                    "loop": _loop_doc(an, "open"),
                                    **_identified_doc(an, f"open {b.method}")}
            if b.method != SIMULATION_CHECK and f"open {SIMULATION_CHECK}" in an.identified:
                base["simulation_check"] = _identified_doc(an, f"open {SIMULATION_CHECK}")
            doc["baseline"] = base
    if an.dither_loads:
        doc["dither_loads"] = an.dither_loads
    doc["provenance"] = an.provenance
    return doc


# --- report --------------------------------------------------------------------------

def _num(v: Any, fmt: str) -> str:
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "–"


def _pm(v: Any, two_sigma: Any) -> str:
    """``v ± 2σ`` with enough decimals to show 2σ (two significant digits)."""
    if not isinstance(v, (int, float)) or not math.isfinite(v):
        return "–"
    if not isinstance(two_sigma, (int, float)) or not math.isfinite(two_sigma):
        return f"{v:.4f} ± –"
    if two_sigma <= 0:
        return f"{v:.4f} ± 0"
    dec = max(4, 1 - math.floor(math.log10(two_sigma)))
    return f"{v:.{dec}f} ± {two_sigma:.{dec}f}"


def _pct(a: Any, b: Any) -> str:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b:
        return f"{100 * (a - b) / b:+.1f} %"
    return "–"


def _table(rows: list[dict[str, Any]], closed: bool) -> str:
    """The per-mode table: identified ± 2σ, predicted (loop that ran), design, Table 4."""
    head = ["class", "f pred [Hz]", "f id ± 2σ [Hz]", "Δf", "ζ pred (loop that ran)",
            "ζ id ± 2σ", "Δζ"]
    head += ["ζ design (13-mode)", "paper Table 4"] if closed else []
    head += ["MAC", "note"]
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        fs = r.get("frequency_std_hz")
        cells = [
            html.escape(str(r["class"]) + ("" if r.get("design_mode", True) else " (residual)")),
            _num(r["predicted_frequency_hz"], ".3f"),
            _pm(r["frequency_hz"], 2 * fs if isinstance(fs, (int, float)) else None)
            if r["frequency_hz"] is not None else "not identified",
            _pct(r["frequency_hz"], r["predicted_frequency_hz"]),
            _num(r["predicted_damping_ratio"], ".4f"),
            _pm(r["damping_ratio"], r.get("damping_ratio_2sigma")),
            _pct(r["damping_ratio"], r["predicted_damping_ratio"]),
        ]
        if closed:
            cells += [_num(r.get("design_damping_ratio"), ".4f"),
                      _num(r.get("paper_table4"), ".4f")]
        cells += [_num(r["mac"], ".2f"), html.escape(r.get("reason") or "")]
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _others_table(rows: list[dict[str, Any]]) -> str:
    """Identified poles not paired with a physical mode."""
    head = ["f id [Hz]", "ζ id ± 2σ", "paired with", "f pred [Hz]", "ζ pred", "MAC"]
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        sd = r.get("damping_ratio_std")
        alias = r.get("alias_of")
        pair = (f"alias of {alias} (above Nyquist)" if alias else
                r.get("paired_pole") or "no predicted pole within tolerance")
        cells = [_num(r["frequency_hz"], ".3f"),
                 _pm(r["damping_ratio"], 2 * sd if isinstance(sd, (int, float)) else None),
                 html.escape(str(pair)), _num(r["predicted_frequency_hz"], ".3f"),
                 _num(r["predicted_damping_ratio"], ".4f"), _num(r["mac"], ".2f")]
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = """body{font-family:sans-serif;max-width:1300px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;
padding:3px 7px;text-align:right}th{background:#eee}td:first-child{text-align:left}
td:last-child{text-align:left;max-width:28em}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}.prov td{text-align:left}
figcaption{font-size:0.9em;color:#444;margin-bottom:1.5em}.note{color:#a40}"""


def _stamp(fig: Figure, text: str) -> Figure:
    """Add the run line (plant, ζs, seed, duration, design) under the figure's title."""
    sup = getattr(fig, "_suptitle", None)
    title = sup.get_text() if sup is not None else ""
    fig.suptitle(f"{title}\n{text}" if title else text, fontsize=9 if title else 8)
    return fig


def _render(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def write_report(an: Analysis, out_dir: str | Path, *, campbell_speeds: int = 13,
                 progress: Progress = quiet) -> Path:
    """Render the figures and the HTML page into ``out_dir``; returns the page's path.

    Files: ``index.html``, ``analysis.json`` and one PNG per figure (time_histories,
    time_histories_paper_setup, psd_overlay, rms_reduction, pole_map, damping, mac_matrix,
    stabilization_<run>_<method>, controllability, steady_state, mode_shapes, campbell).
    Every figure of a run says which plant, ζs, seed, duration and design it shows; the
    frequency axes of the identification figures go to the Nyquist frequency.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"cannot create the report directory {out}: {exc.strerror or exc}"
        raise AnalysisError(msg) from None
    figs: list[tuple[str, str, Callable[[], Figure]]] = []
    ic = an.info["closed"]
    shown = f"closed: {ic.describe()}"
    if an.baseline is not None and "open" in an.info:
        shown += f";\nopen: {an.info['open'].describe()}"
    nyq = 0.5 / an.closed.dt
    loads = "node-6 loads F, M (plant_state: a load figure, never used for identification)"
    figs.append(("time_histories.png", "Node 6 time histories, open vs closed loop (Fig. 10): "
                 "the first second and, below, the RMS of every second over the whole run "
                 f"(relative to the open loop's). {shown}.",
                 lambda: figures.time_histories(an.baseline, an.closed, shown=shown)))
    if an.plant is not None:
        plant_for_paper = an.plant
        figs.append(("time_histories_paper_setup.png", "Node 6 time histories, open vs closed "
                     "loop, 1 s: the reduced plant (the design's 13 modes), zeta_s = 0, the "
                     "paper's 13-mode controller without a sensor filter, the sim loop's "
                     "default noise (direct-call loop) — the setup our reproduction of Fig. 10 "
                     "uses (the paper does not state the plant order of its simulation); "
                     "not the recorded run.",
                     lambda: _paper_setup_figure(plant_for_paper)))
    lc = an.loops.get("closed")
    marks = {c: p.frequency_hz for c, p in lc.physical.items()} if lc is not None else {}
    figs.append(("psd_overlay.png", "Power spectral density, open vs closed loop, to the Nyquist "
                 f"frequency ({nyq:g} Hz): the sensor voltages (mean over channels) and the "
                 f"{loads}; predicted physical modes marked. {shown}.",
                 lambda: _stamp(figures.psd_overlay(an.baseline, an.closed, marks), shown)))
    figs.append(("rms_reduction.png", "RMS over the run, open vs closed loop, and its reduction: "
                 f"every sensor and the {loads}. {shown}.",
                 lambda: _stamp(figures.rms_reduction(an.baseline, an.closed), shown)))
    if an.predictions is not None:
        pred = an.predictions
        loops = dict(an.loops)
        figs.append(("pole_map.png", "Poles to the Nyquist frequency: every pole of the loop "
                     "that ran (physical, estimator, alias, controller), the design's 13-mode "
                     "eig(Ad − Bd K), the open-loop plant and the identified poles (Figs. 7, 9). "
                     f"{shown}.",
                     lambda: _stamp(figures.pole_map(pred, an.identified, nyq, loops=loops),
                                    shown)))
    prim = an.primary("closed")
    ob = an.primary("open")
    table_c = mode_table(an, f"closed {prim.method}") if prim is not None else []
    table_o = mode_table(an, f"open {ob.method}") if ob is not None else []
    merged = _merge_rows(table_c, table_o)
    figs.append(("damping.png", "Damping ratio vs frequency (to Nyquist): the loop that ran, "
                 "the design's 13-mode figure, identified ± 2σ (closed and open loop, from the "
                 f"sensors) and the paper's Table 4. {shown}.",
                 lambda: _stamp(figures.damping_figure(merged, nyq), shown)))
    if prim is not None and lc is not None:
        res_c = an.identified[f"closed {prim.method}"]
        figs.append(("mac_matrix.png", "MAC on the sensor channels: identified closed-loop modes "
                     f"({prim.method}) vs the predicted physical poles of the loop that ran. "
                     f"{shown}.",
                     lambda: _stamp(figures.mac_matrix(res_c, lc), shown)))
    for key, res in an.identified.items():
        run = an.run_of(key)
        inf = an.info.get(an.which(key), ic)
        name = "stabilization_" + key.replace(" ", "_").replace("-", "_") + ".png"
        what = {SIMULATION_CHECK: "simulation check: input–output from the recorded "
                "disturbance w", DITHER: "input–output from the recorded dither and the "
                "measured sensors"}.get(res.method, "from the measured sensors")
        stamp = f"{key}: {inf.describe()}"
        figs.append((name, f"Stabilization diagram, {key} ({what}), to the Nyquist frequency: "
                     f"{res.diagram.criteria.describe()}. {inf.describe()}.",
                     lambda res=res, run=run, stamp=stamp: _stamp(  # type: ignore[misc]
                         figures.stabilization_figure(res, run.us, 0.5 / run.dt), stamp)))
    campbell_data: list[Campbell] = []
    if an.plant is not None:
        plant = an.plant
        model = (f"model: blade {plant.blade.name} (sha256 {plant.blade.digest()[:12]}), "
                 f"|ω| = {float(np.linalg.norm(plant.omega)):g} rad/s; design "
                 f"{an.design.digest[:12] if an.design is not None else '?'}")
        if plant.blade.actuators is not None:
            ctrl = controllability(plant, 12)
            ctrl0 = controllability(build_plant(plant.blade, np.zeros(3)), 12)
            figs.append(("controllability.png", "PBH controllability per mode and per "
                         "actuator station, at the nominal speed and at rest (Fig. 8).",
                         lambda: _stamp(figures.controllability_figure(ctrl, ctrl0), model)))
        figs.append(("steady_state.png", "Steady state along the span (Fig. 5).",
                     lambda: _stamp(figures.steady_state_figure(plant), model)))
        figs.append(("mode_shapes.png", "Mode shapes as deformed reference lines (Fig. 6).",
                     lambda: _stamp(figures.mode_shapes_figure(plant), model)))
        nominal = float(np.linalg.norm(plant.omega))
        if campbell_speeds >= 2 and nominal > 0:
            speeds = np.linspace(0.0, nominal, campbell_speeds)
            figs.append(("campbell.png", "Campbell diagram 0 – nominal speed, modes tracked by "
                         "MAC, per-rev lines (3, 4, 5/rev highlighted).",
                         lambda: _campbell_fig(plant, speeds, nominal, campbell_data,
                                               progress)))
    written = []
    for j, (name, caption, make) in enumerate(figs):
        progress("figures", j / len(figs))
        written.append((_render(make(), out / name), caption))
    progress("figures", 1.0)
    (out / "analysis.json").write_text(json.dumps(strict(json_summary(an)), indent=2,
                                                  allow_nan=False))
    page = _page(an, written, _sub_reports(out))
    (out / "index.html").write_text(page)
    return out / "index.html"


def _paper_setup_figure(plant: Plant) -> Figure:
    """Fig. 10 in the paper's setup: 1 s, reduced plant, ζs = 0, the paper's controller."""
    from blade_loop.direct import run_direct
    from blade_model.control import DesignParameters
    from blade_model.noise import NoiseSpec

    des = make_design(plant, DesignParameters.paper())
    noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, plant.sensors.noise_std)
    runs = [RunData.from_loop(run_direct(plant, des, 1000, 0, noise=noise, plant_kind="reduced",
                                         open_loop=o), des.params.dt, open_loop=o)
            for o in (True, False)]
    return figures.time_histories(runs[0], runs[1],
                                  shown="reduced plant, zeta_s = 0, seed 0, 1 s, the paper's "
                                  f"design {des.digest[:12]} (the paper's setup)")


def _campbell_fig(plant: Plant, speeds: np.ndarray, nominal: float, keep: list[Campbell],
                  progress: Progress) -> Figure:
    c = campbell(plant.blade, speeds, 10, progress=progress)
    keep.append(c)
    return _stamp(figures.campbell_diagram(c, nominal),
                  f"model: blade {plant.blade.name} (sha256 {plant.blade.digest()[:12]})")


def _merge_rows(closed: list[dict[str, Any]], open_: list[dict[str, Any]]
                ) -> list[dict[str, Any]]:
    """Closed-loop table rows with the open-loop identification of the same class attached
    (``open_*``)."""
    by = {r["class"]: r for r in open_}
    out = []
    for r in closed:
        m = dict(r)
        o = by.pop(r["class"], None)
        if o is not None:
            m["open_frequency_hz"] = o["frequency_hz"]
            m["open_damping_ratio"] = o["damping_ratio"]
            m["open_damping_ratio_std"] = o["damping_ratio_std"]
            m["open_predicted_damping_ratio"] = o["predicted_damping_ratio"]
        out.append(m)
    for cls, o in by.items():
        out.append({"class": cls, "open_frequency_hz": o["frequency_hz"],
                    "open_damping_ratio": o["damping_ratio"],
                    "open_damping_ratio_std": o["damping_ratio_std"],
                    "open_predicted_damping_ratio": o["predicted_damping_ratio"],
                    "open_predicted_frequency_hz": o["predicted_frequency_hz"]})
    return out


def _section(an: Analysis, key: str, title: str, closed: bool) -> list[str]:
    res = an.identified[key]
    table = mode_table(an, key)
    rows = mode_rows(an, key)
    parts = [f"<h2>{html.escape(title)}</h2>"]
    if res.method == SIMULATION_CHECK:
        parts.append("<p class='note'>Simulation check: identified input–output from the "
                     "recorded disturbance w, which no rotor test can measure; the result "
                     "from the measured sensors is above.</p>")
    parts.append(_table(table, closed))
    no_sigma = [str(r["class"]) for r in table
                if r["identified"] and r["damping_ratio_std"] is None]
    if no_sigma:
        parts.append(f"<p class='note'>No standard error for {html.escape(', '.join(no_sigma))}"
                     f": the pole was lost in more than one of the {res.segments} "
                     "delete-one-segment replicates, so its estimate is not robust.</p>")
    missing = [r for r in table if not r["identified"]]
    if missing:
        parts.append("<p>Not identified:</p><ul>" + "".join(
            f"<li>{html.escape(r['class'])}: {html.escape(str(r['reason']))}</li>"
            for r in missing) + "</ul>")
    else:
        parts.append("<p>Every design mode and every predicted physical mode below Nyquist "
                     "is identified.</p>")
    others = [r for r in rows if r["class"] is None]
    if others:
        parts.append("<p>Identified poles not paired with a physical mode (estimator poles, "
                     "aliases of modes above Nyquist, unpaired):</p>")
        parts.append(_others_table(others))
    return parts


def _sub_reports(out: Path) -> list[tuple[str, str]]:
    """(link, description) of the reports in ``out``'s subfolders (their ``index.html``),
    described by their ``analysis.json``: recording, method, duration."""
    found = []
    for d in sorted(p for p in out.iterdir() if (p / "index.html").is_file()):
        try:
            js = json.loads((d / "analysis.json").read_text())
            what = (f"{js['recording']}: {js['duration_s']:g} s, identified "
                    f"{js['method']} ({js['input']})")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            what = f"(its analysis.json is unreadable: {exc})"
        found.append((f"{d.name}/index.html", what))
    return found


def _page(an: Analysis, written: Sequence[tuple[Path, str]],
          related: Sequence[tuple[str, str]] = ()) -> str:
    prov = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                   for k, v in an.provenance.items())
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Damping analysis: "
             f"{html.escape(Path(an.closed.source).name)}</title><style>{_CSS}</style>"
             "</head><body>", "<h1>Damping analysis of the active twist rotor blade</h1>",
             f"<table class='prov'>{prov}</table>"]
    for href, what in related:
        parts.append(f"<p>Also in this folder: <a href='{html.escape(href)}'>"
                     f"{html.escape(href)}</a> — {html.escape(what)}.</p>")
    for which, inf in an.info.items():
        for n in inf.notes:
            parts.append(f"<p class='note'>{html.escape(which)} run: {html.escape(n)}.</p>")
    for which, dl in an.dither_loads.items():
        parts.append(f"<p>{html.escape(which)} run, dither {html.escape(str(dl['dither']))}: "
                     + _loads_sentence(dl) + "</p>")
    if not any(r.dither is not None for r in (an.closed, an.baseline) if r is not None):
        parts.append("<p class='note'>No dither ran: the modes come from the ambient "
                     "response (output-only). A run with a known excitation, e.g. <code>blade "
                     "loop --dither 350@8-320/0.4 --record RUN</code>, is identified input–"
                     "output from it (the issue-16 acceptance: every design mode of the "
                     "closed loop).</p>")
    for key, res in an.identified.items():
        run = an.run_of(key)
        parts.append(f"<p>{html.escape(key)}: {len(res.modes)} stable modes from "
                     f"{res.duration_s:g} s ({res.n_samples} samples, dt = {res.dt:g} s) of "
                     f"{html.escape(run.source)}.</p>")
    parts.append("<p>f, ζ pred: the pole of the loop that ran (the sampled closed loop of the "
                 "simulated plant with its sensor filter, estimator and controller; open loop: "
                 "the plant) paired by frequency and MAC; ζ design: the design's own 13-mode "
                 "eig(Ad − Bd K); Δ relative to the loop that ran; ± 2σ from the segments.</p>")
    for which, title in (("closed", "Closed loop"), ("open", "Open loop")):
        for method, what in ((DITHER, "from the recorded dither and the measured sensors "
                              "(IO subspace)"),
                             (OUTPUT_ONLY, "from the measured sensors (output-only SSI-COV)"),
                             (SIMULATION_CHECK, "simulation check (IO from the recorded "
                              "disturbance w)")):
            key = f"{which} {method}"
            if key in an.identified:
                parts += _section(an, key, f"{title}: {what}", which == "closed")
    for path, caption in written:
        parts.append(f"<figure><img src='{html.escape(path.name)}' alt='{html.escape(path.stem)}'>"
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _loads_sentence(dl: dict[str, Any]) -> str:
    """The dither's effect on the loads in words (|F|, |M| at the node)."""
    def norm(v: list[float]) -> float:
        return float(np.linalg.norm(v))
    part = dl["predicted_dither_rms"]
    node = dl["node"]
    if "measured_rms" not in dl:
        return (f"its predicted part of the node-{node} RMS is |F| {norm(part['F']):.4g} N, "
                f"|M| {norm(part['M']):.4g} N m (no plant state recorded).")
    m = dl["measured_rms"]
    return (f"node-{node} RMS |F| {norm(m['F']):.4g} N, |M| {norm(m['M']):.4g} N m measured, "
            f"of which the dither's predicted part is |F| {norm(part['F']):.4g} N, |M| "
            f"{norm(part['M']):.4g} N m (the loads a dithered identification run costs).")


def _as_run(x: RunData | LoopResult | str | Path, dt: float | None, open_loop: bool,
            blade: Blade | None) -> RunData:
    if isinstance(x, RunData):
        return x
    if isinstance(x, LoopResult):
        if dt is None:
            msg = "a LoopResult needs the sampling period (pass design= or dt=)"
            raise AnalysisError(msg)
        return RunData.from_loop(x, dt, open_loop=open_loop, blade=blade,
                                 source=f"direct-call loop ({'open' if open_loop else 'closed'})")
    return read_recording(x)


def build_report(closed: RunData | LoopResult | str | Path,
                 baseline: RunData | LoopResult | str | Path | None = None, *,
                 out_dir: str | Path, plant: Plant | None = None,
                 design: Design | DesignFile | None = None, dt: float | None = None,
                 settings: Settings | None = None, campbell_speeds: int = 13,
                 progress: Progress = quiet) -> tuple[Path, Analysis]:
    """The whole report from two recordings (closed, open) or two loop results.

    Args:
        closed: the closed-loop run: an MCAP path, a :class:`RunData` or a
            :class:`~blade_loop.direct.LoopResult` of ``run_direct``.
        baseline: the open-loop run (same kinds) or None.
        out_dir: the report directory (created).
        plant, design: the plant and design (needed for loop results; recordings may
            carry them as attachments).
        dt: sampling period of loop results (default: the design's).
        settings: identification settings.
        campbell_speeds: rotor speeds of the Campbell diagram (0 … nominal).
        progress: progress callback.

    Returns:
        (path of index.html, the analysis).
    """
    if dt is None and design is not None:
        dt = design.params.dt
    blade = plant.blade if plant is not None else None
    run = _as_run(closed, dt, False, blade)
    base = None if baseline is None else _as_run(baseline, dt, True, blade)
    an = analyze(run, base, plant=plant, design=design, settings=settings, progress=progress)
    page = write_report(an, out_dir, campbell_speeds=campbell_speeds, progress=progress)
    return page, an

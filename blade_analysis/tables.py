"""The analysis as tables: per-mode rows, the comparison table, the JSON document.

:func:`mode_rows` lists the identified modes of one identification with the pole of the loop
that ran each is paired with; :func:`mode_table` lists every design mode and every predicted
physical mode below Nyquist, identified or not (and why not); :func:`json_summary` is
``analysis.json`` (and ``blade analyze --json``). Plain ``dict`` rows, JSON-ready (None for a
missing or non-finite number).
"""

from __future__ import annotations

import math
from typing import Any

from blade_model.validation import table4_paper

from .compute import PAIR_FREQUENCY_TOL, PAIR_MAC_MIN, SIMULATION_CHECK, Analysis
from .identify import DITHER, OUTPUT_ONLY, Identification
from .predict import LoopModel, Pairing
from .stabilization import mac

__all__ = ["damping_rows", "fault_rows", "json_summary", "merge_rows", "mode_rows", "mode_table"]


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


def merge_rows(closed: list[dict[str, Any]], open_: list[dict[str, Any]]
               ) -> list[dict[str, Any]]:
    """Closed-loop table rows with the open-loop row of the same class attached.

    Args:
        closed: closed-loop :func:`mode_table` rows.
        open_: open-loop :func:`mode_table` rows.

    Returns:
        The closed rows in their order, each with ``open_frequency_hz``,
        ``open_damping_ratio``, ``open_damping_ratio_std`` and
        ``open_predicted_damping_ratio`` of the open row of its class (when there is one);
        then a row per open-only class (``class`` and the ``open_*`` keys, with
        ``open_predicted_frequency_hz``).
    """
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


def damping_rows(an: Analysis) -> list[dict[str, Any]]:
    """The rows of the damping figure: the closed loop's primary :func:`mode_table` with the
    open loop's merged in (:func:`merge_rows`)."""
    prim = an.primary("closed")
    ob = an.primary("open")
    table_c = mode_table(an, f"closed {prim.method}") if prim is not None else []
    table_o = mode_table(an, f"open {ob.method}") if ob is not None else []
    return merge_rows(table_c, table_o)


def _segment_primary(found: dict[str, Identification]) -> Identification | None:
    """The measured-signal result of a fault segment: the dither method's when one ran."""
    return found.get(f"closed {DITHER}") or found.get(f"closed {OUTPUT_ONLY}")


def fault_rows(an: Analysis) -> list[dict[str, Any]]:
    """Before and after the faults (`Analysis.faults`), one row per design mode (and every
    other labelled mode either segment identified): class, method, and per segment
    (``before_``/``after_``) frequency_hz, damping_ratio, damping_ratio_std (None: not
    identified there); empty without faults."""
    if an.faults is None:
        return []
    per = {name: _segment_primary(found) for name, found in an.faults.identified.items()}
    by: dict[str, dict[str, Any]] = {}
    for name, res in per.items():
        for m in res.modes if res is not None else ():
            if m.label is not None and f"{name}_damping_ratio" not in by.get(m.label, {}):
                by.setdefault(m.label, {}).update({
                    f"{name}_frequency_hz": _f(m.frequency_hz),
                    f"{name}_damping_ratio": _f(m.damping_ratio),
                    f"{name}_damping_ratio_std": _f(m.damping_ratio_std)})
    classes = _classes(an, "closed")
    order = [c for c in classes if c in by or an.predictions is None
             or c in an.predictions.closed_classes]
    order += [c for c in by if c not in order]
    rows = []
    for c in order:
        row: dict[str, Any] = {"class": c}
        for name in ("before", "after"):
            res = per.get(name)
            row[f"{name}_method"] = res.method if res is not None else None
            for k in ("frequency_hz", "damping_ratio", "damping_ratio_std"):
                row[f"{name}_{k}"] = by.get(c, {}).get(f"{name}_{k}")
        rows.append(row)
    return rows


def _fault_doc(an: Analysis) -> dict[str, Any]:
    fs = an.faults
    assert fs is not None
    return {"faults": [{"spec": f, "onset_s": t} for f, t in fs.faults],
            "before_s": list(fs.before), "after_s": list(fs.after), "notes": list(fs.notes),
            "modes": fault_rows(an)}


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
    ``baseline``: the open-loop run's; ``faults``: the faults the run was injected with, the
    segments before and after them and the modes identified in each (:func:`fault_rows`).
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
    if an.faults is not None:
        doc["faults"] = _fault_doc(an)
    doc["provenance"] = an.provenance
    return doc

"""The analysis of a closed-loop run (and an optional open-loop baseline) and its report.

:func:`analyze` identifies the modes of each run (input–output when the disturbance w was
recorded, output-only always as the cross-check), labels them by MAC against the design's
mode shapes at the sensors and puts them next to the predictions. :func:`write_report`
renders every figure and an HTML page (plus ``analysis.json``) into a directory;
:func:`build_report` does both from recordings or direct-call loop results.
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

from blade_model import provenance
from blade_model.blade import Blade
from blade_model.closed_loop import LoopResult
from blade_model.control import Design, controllability
from blade_model.control import design as make_design
from blade_model.designfile import DesignFile
from blade_model.jsonsafe import strict
from blade_model.plant import Plant, build_plant
from blade_model.validation import table4_paper

from . import figures
from .errors import AnalysisError
from .identify import IO, OUTPUT_ONLY, Identification, Settings, identify_io, identify_output_only
from .predict import Campbell, Predictions, campbell, predictions
from .progress import Progress, quiet
from .recording import RunData, read_recording
from .stabilization import label_modes

__all__ = ["Analysis", "analyze", "build_report", "json_summary", "mode_rows", "write_report"]

@dataclasses.dataclass(frozen=True)
class Analysis:
    """Everything the report shows.

    Attributes:
        closed: the analysed run (normally closed loop); baseline: the open-loop run or None.
        plant: the plant the predictions and labels come from (None: no blade known).
        design: the design (None when unknown).
        predictions: predicted poles and shapes (None without a plant).
        identified: identification results keyed "closed io", "closed output-only",
            "open io", "open output-only" (those available).
        provenance: what produced the report (recording, blade, design, software).
    """

    closed: RunData
    baseline: RunData | None
    plant: Plant | None
    design: Design | DesignFile | None
    predictions: Predictions | None
    identified: dict[str, Identification]
    provenance: dict[str, str]

    def primary(self, which: str = "closed") -> Identification | None:
        """The IO result of ``which`` ("closed"/"open") if any, else the output-only one."""
        return self.identified.get(f"{which} {IO}") or self.identified.get(
            f"{which} {OUTPUT_ONLY}")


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


def _identify(run: RunData, which: str, settings: Settings, progress: Progress
              ) -> dict[str, Identification]:
    out = {}
    if run.w is not None and np.any(np.std(run.w, axis=0) > 0):
        out[f"{which} {IO}"] = identify_io(run.us, run.w, run.dt, settings, progress)
    out[f"{which} {OUTPUT_ONLY}"] = identify_output_only(run.us, run.dt, settings, progress)
    return out


def analyze(run: RunData, baseline: RunData | None = None, *, plant: Plant | None = None,
            design: Design | DesignFile | None = None, blade: Blade | None = None,
            settings: Settings | None = None, progress: Progress = quiet) -> Analysis:
    """Identify the modes of ``run`` (and ``baseline``), label them, attach predictions.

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
    pred = None
    if plant is not None:
        if run.us.shape[1] != plant.linear.SM.shape[0]:
            msg = (f"{run.source}: {run.us.shape[1]} sensor channels but the blade "
                   f"{plant.blade.name!r} has {plant.linear.SM.shape[0]}")
            raise AnalysisError(msg)
        progress("predictions", 0.0)
        if isinstance(des, DesignFile):  # recompute (cheap) to close it around the full plant
            again = make_design(plant, des.params)
            if again.digest == des.digest:
                des = again
        pred = predictions(plant, des)
        progress("predictions", 1.0)
    identified = _identify(run, "closed" if run.open_loop is not True else "open", st,
                           progress)
    if baseline is not None:
        identified.update(_identify(baseline, "open", st, progress))
    if pred is not None:
        p = pred
        identified = {k: dataclasses.replace(v, modes=label_modes(
            v.modes, p.open_frequency_hz, p.shapes, p.classes,
            exclude=[p.alias_near(m.frequency_hz, m.damping_ratio) is not None
                     for m in v.modes]))
            for k, v in identified.items()}
    prov = {
        "recording": run.source,
        "baseline": baseline.source if baseline is not None else "none",
        "blade": (f"{plant.blade.name} ({plant.blade.source}), sha256 "
                  f"{plant.blade.digest()[:16]}…") if plant is not None else "unknown",
        "design": (f"sha256 {des.digest[:16]}…, {des.params.modes} modes, "
                   f"{des.params.rate_hz:g} Hz, ζs = {des.params.structural_damping:g}")
        if des is not None else "unknown (no design file)",
        "software": f"active-blade-loop {_software_version()}",
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "criteria": st.criteria.describe(),
        "identification": (f"IO: {st.weighting.upper()} subspace, horizon {st.horizon}, "
                           f"orders {st.min_order}–{st.max_order} step {st.order_step}; "
                           f"output-only: SSI-COV, {st.ssi_rows} block rows, orders up to "
                           f"{st.ssi_max_order}; ζ standard error from {st.segments} "
                           "segments (std / √segments)"),
    }
    return Analysis(run, baseline, plant, des, pred, identified, prov)


def _f(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def mode_rows(an: Analysis, key: str) -> list[dict[str, Any]]:
    """Rows of one identification: the JSON ``modes`` entries plus comparison columns.

    Keys: class (None: no predicted mode matched), frequency_hz, damping_ratio,
    damping_ratio_std, predicted_frequency_hz, predicted_damping_ratio (closed loop: the
    design's eig(Ad − Bd K) for kept modes, else ζs; open loop: the pole-corrected plant
    with ζs), method, mac, full_plant_frequency_hz / full_plant_damping_ratio (the
    compensator around the full plant), paper_table4, near_estimator_pole, alias_of (a
    plant mode above Nyquist whose folded sampled pole this is).
    """
    res = an.identified.get(key)
    if res is None:
        return []
    closed = key.startswith("closed")
    pred = an.predictions
    t4 = table4_paper()
    rows = []
    for m in res.modes:
        row: dict[str, Any] = {
            "class": m.label, "frequency_hz": m.frequency_hz,
            "damping_ratio": m.damping_ratio, "damping_ratio_std": _f(m.damping_ratio_std),
            "frequency_std_hz": _f(m.frequency_std_hz), "predicted_frequency_hz": None,
            "predicted_damping_ratio": None, "method": m.method, "mac": _f(m.label_mac),
        }
        if pred is not None:
            if m.label is not None:
                fo, zo = pred.open_of(m.label)
                cl = pred.closed_of(m.label) if closed else None
                fp, zp = cl if cl is not None else (fo, zo)
                row["predicted_frequency_hz"], row["predicted_damping_ratio"] = fp, zp
                if closed:
                    row["paper_table4"] = t4.get(m.label)
            alias = pred.alias_near(m.frequency_hz, m.damping_ratio)
            if m.label is None and alias is not None:
                row["alias_of"] = f"{alias[0]} ({alias[1]:.0f} Hz)"
            if closed:
                near = pred.full_closed_near(m.frequency_hz)
                row["full_plant_frequency_hz"] = near[0] if near else None
                row["full_plant_damping_ratio"] = near[1] if near else None
                if pred.estimator_poles.size:
                    fe = np.abs(pred.estimator_poles) / (2 * np.pi)
                    j = int(np.argmin(np.abs(fe - m.frequency_hz)))
                    s = pred.estimator_poles[j]
                    if abs(fe[j] - m.frequency_hz) < 0.01 * m.frequency_hz and abs(
                            -s.real / abs(s) - m.damping_ratio) < 0.3 * m.damping_ratio:
                        row["near_estimator_pole"] = True
        rows.append(row)
    return rows


def json_summary(an: Analysis) -> dict[str, Any]:
    """The ``--json`` document: recording, the primary method's modes, cross-checks."""
    which = "closed" if f"closed {OUTPUT_ONLY}" in an.identified else "open"
    prim = an.primary(which)
    prim_key = f"{which} {prim.method}" if prim is not None else ""
    keep = ("class", "frequency_hz", "damping_ratio", "damping_ratio_std",
            "predicted_frequency_hz", "predicted_damping_ratio", "method")

    def physical(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{k: r[k] for k in keep} for r in rows if r["class"] is not None]

    def others(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{k: r.get(k) for k in (*keep, "near_estimator_pole", "alias_of")}
                for r in rows if r["class"] is None]

    doc: dict[str, Any] = {
        "recording": an.closed.source,
        "duration_s": an.closed.duration_s,
        "modes": physical(mode_rows(an, prim_key)),
        "unlabelled_poles": others(mode_rows(an, prim_key)),
    }
    other = f"{which} {OUTPUT_ONLY}"
    if prim is not None and prim.method == IO and other in an.identified:
        doc["cross_check"] = physical(mode_rows(an, other))
    if an.baseline is not None:
        b = an.primary("open")
        if b is not None:
            doc["baseline"] = {"recording": an.baseline.source,
                               "duration_s": an.baseline.duration_s,
                               "modes": physical(mode_rows(an, f"open {b.method}"))}
    doc["provenance"] = an.provenance
    return doc


# --- report --------------------------------------------------------------------------

def _num(v: Any, fmt: str) -> str:
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "–"


def _pct(a: Any, b: Any) -> str:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b:
        return f"{100 * (a - b) / b:+.1f} %"
    return "–"


def _table(rows: list[dict[str, Any]], closed: bool) -> str:
    head = ["class", "f pred [Hz]", "f id [Hz]", "Δf", "ζ pred", "ζ id ± σ", "Δζ", "MAC"]
    head += ["ζ full plant", "paper Table 4", "note"] if closed else ["note"]
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for r in rows:
        cells = [
            html.escape(str(r["class"] or "?")),
            _num(r["predicted_frequency_hz"], ".3f"), _num(r["frequency_hz"], ".3f"),
            _pct(r["frequency_hz"], r["predicted_frequency_hz"]),
            _num(r["predicted_damping_ratio"], ".4f"),
            f"{_num(r['damping_ratio'], '.4f')} ± {_num(r['damping_ratio_std'], '.4f')}",
            _pct(r["damping_ratio"], r["predicted_damping_ratio"]), _num(r["mac"], ".2f"),
        ]
        note = ""
        if r["class"] is None and r.get("alias_of"):
            note = f"alias of {r['alias_of']} (above Nyquist)"
        elif r["class"] is None and r.get("near_estimator_pole"):
            note = "estimator pole?"
        if closed:
            cells += [_num(r.get("full_plant_damping_ratio"), ".4f"),
                      _num(r.get("paper_table4"), ".4f")]
        cells.append(html.escape(note))
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = """body{font-family:sans-serif;max-width:1250px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;
padding:3px 7px;text-align:right}th{background:#eee}td:first-child{text-align:left}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}.prov td{text-align:left}
figcaption{font-size:0.9em;color:#444;margin-bottom:1.5em}"""


def _render(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def write_report(an: Analysis, out_dir: str | Path, *, campbell_speeds: int = 13,
                 progress: Progress = quiet) -> Path:
    """Render the figures and the HTML page into ``out_dir``; returns the page's path.

    Files: ``index.html``, ``analysis.json`` and one PNG per figure (time_histories,
    pole_map, damping, stabilization_<run>_<method>, controllability, steady_state,
    mode_shapes, campbell).
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"cannot create the report directory {out}: {exc.strerror or exc}"
        raise AnalysisError(msg) from None
    figs: list[tuple[str, str, Callable[[], Figure]]] = []
    prim = an.primary("closed") or an.primary("open")
    loop_meta = an.closed.metadata.get("blade_run", {})
    plant_kind = loop_meta.get("user.loop.plant", "linear")
    zs = an.design.params.structural_damping if an.design is not None else None
    shown = (f"the recorded run, {plant_kind} plant"
             + ("" if zs is None else f", zeta_s = {zs:g}"))
    figs.append(("time_histories.png", f"Node 6 time histories, open vs closed loop (Fig. 10): "
                 f"{shown}.", lambda: figures.time_histories(an.baseline, an.closed,
                                                              shown=shown)))
    if an.plant is not None:
        plant_for_paper = an.plant
        figs.append(("time_histories_paper_setup.png", "Node 6 time histories, open vs closed "
                     "loop, 1 s: the reduced plant (the design's 13 modes), zeta_s = 0, the "
                     "paper's 13-mode controller without a sensor filter, the sim loop's "
                     "default noise (direct-call loop) — the setup our reproduction of Fig. 10 "
                     "uses (the paper does not state the plant order of its simulation).",
                     lambda: _paper_setup_figure(plant_for_paper)))
    if an.predictions is not None:
        pred = an.predictions
        figs.append(("pole_map.png", "Poles: open-loop and closed-loop predictions, estimator "
                     "poles and the identified poles (Figs. 7, 9).",
                     lambda: figures.pole_map(pred, an.identified)))
    rows_c = mode_rows(an, f"closed {prim.method}") if prim is not None else []
    rows_o = []
    ob = an.primary("open")
    if ob is not None:
        rows_o = mode_rows(an, f"open {ob.method}")
    merged = _merge_rows(rows_c, rows_o)
    figs.append(("damping.png", "Damping ratio vs frequency: design prediction, identified "
                 "± 2σ and the paper's Table 4.", lambda: figures.damping_figure(merged)))
    for key, res in an.identified.items():
        run = an.closed if key.startswith("closed") or an.baseline is None else an.baseline
        name = "stabilization_" + key.replace(" ", "_").replace("-", "_") + ".png"
        figs.append((name, f"Stabilization diagram, {key}: {res.diagram.criteria.describe()}.",
                     lambda res=res, run=run: figures.stabilization_figure(  # type: ignore[misc]
                         res, run.us, 300.0)))
    campbell_data: list[Campbell] = []
    if an.plant is not None:
        plant = an.plant
        if plant.blade.actuators is not None:
            ctrl = controllability(plant, 12)
            ctrl0 = controllability(build_plant(plant.blade, np.zeros(3)), 12)
            figs.append(("controllability.png", "PBH controllability per mode and per "
                         "actuator station, at the nominal speed and at rest (Fig. 8).",
                         lambda: figures.controllability_figure(ctrl, ctrl0)))
        figs.append(("steady_state.png", "Steady state along the span (Fig. 5).",
                     lambda: figures.steady_state_figure(plant)))
        figs.append(("mode_shapes.png", "Mode shapes as deformed reference lines (Fig. 6).",
                     lambda: figures.mode_shapes_figure(plant)))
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
    page = _page(an, rows_c, rows_o, written)
    (out / "index.html").write_text(page)
    return out / "index.html"


def _paper_setup_figure(plant: Plant) -> Figure:
    """Fig. 10 in the paper's setup: 1 s, reduced plant, ζs = 0, the paper's controller."""
    from blade_model.closed_loop import NoiseSpec, run_direct
    from blade_model.control import DesignParameters

    des = make_design(plant, DesignParameters.paper())
    noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, plant.sensors.noise_std)
    runs = [RunData.from_loop(run_direct(plant, des, 1000, 0, noise=noise, plant_kind="reduced",
                                         open_loop=o), des.params.dt, open_loop=o)
            for o in (True, False)]
    return figures.time_histories(runs[0], runs[1],
                                  shown="reduced plant, zeta_s = 0 (the paper's setup)")


def _campbell_fig(plant: Plant, speeds: np.ndarray, nominal: float, keep: list[Campbell],
                  progress: Progress) -> Figure:
    c = campbell(plant.blade, speeds, 10, progress=progress)
    keep.append(c)
    return figures.campbell_diagram(c, nominal)


def _merge_rows(closed: list[dict[str, Any]], open_: list[dict[str, Any]]
                ) -> list[dict[str, Any]]:
    """Closed-loop rows with the open-loop identification of the same class attached."""
    by = {r["class"]: r for r in open_ if r["class"] is not None}
    out = []
    for r in closed:
        if r["class"] is None:
            continue
        m = dict(r)
        o = by.pop(r["class"], None)
        if o is not None:
            m["open_frequency_hz"] = o["frequency_hz"]
            m["open_damping_ratio"] = o["damping_ratio"]
            m["open_damping_ratio_std"] = o["damping_ratio_std"]
        out.append(m)
    for cls, o in by.items():
        out.append({"class": cls, "open_frequency_hz": o["frequency_hz"],
                    "open_damping_ratio": o["damping_ratio"],
                    "open_damping_ratio_std": o["damping_ratio_std"]})
    return out


def _page(an: Analysis, rows_c: list[dict[str, Any]], rows_o: list[dict[str, Any]],
          written: Sequence[tuple[Path, str]]) -> str:
    prov = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                   for k, v in an.provenance.items())
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Damping analysis: "
             f"{html.escape(Path(an.closed.source).name)}</title><style>{_CSS}</style>"
             "</head><body>", "<h1>Damping analysis of the active twist rotor blade</h1>",
             f"<table class='prov'>{prov}</table>"]
    for key, res in an.identified.items():
        run = an.closed if key.startswith("closed") or an.baseline is None else an.baseline
        parts.append(f"<p>{html.escape(key)}: {len(res.modes)} stable modes from "
                     f"{res.duration_s:g} s ({res.n_samples} samples, dt = {res.dt:g} s) of "
                     f"{html.escape(run.source)}.</p>")
    prim = an.primary("closed")
    if prim is not None:
        parts.append(f"<h2>Closed loop ({prim.method})</h2>"
                     "<p>ζ pred: the design's eig(Ad − Bd K) for the kept modes; ζ full plant:"
                     " the compensator closed around the full-order plant (what the simulated "
                     "loop contains); Δ relative to the design prediction.</p>")
        parts.append(_table(rows_c, True))
        oo = f"closed {OUTPUT_ONLY}"
        if prim.method == IO and oo in an.identified:
            parts.append("<h3>Cross-check: output-only (SSI-COV)</h3>")
            parts.append(_table(mode_rows(an, oo), True))
    ob = an.primary("open")
    if ob is not None:
        parts.append(f"<h2>Open loop ({ob.method})</h2><p>Prediction: pole-corrected plant "
                     "with the structural damping ζs.</p>")
        parts.append(_table(rows_o, False))
    for path, caption in written:
        parts.append(f"<figure><img src='{html.escape(path.name)}' alt='{html.escape(path.stem)}'>"
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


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
            :class:`~blade_model.closed_loop.LoopResult` of ``run_direct``.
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

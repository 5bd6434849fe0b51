"""The report's figures: which ones, their captions, and what data each is drawn from.

:data:`CAPTIONS` holds every caption (a template per figure id; the fields name the run
shown, the Nyquist frequency, the method); :func:`report_figures` lists the figures of an
analysis in page order, each drawn by a :mod:`.figures` function from the analysis and the
precomputed :class:`.compute.FigureData` (no design, loop or sweep runs while drawing).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from matplotlib.figure import Figure

from . import figures
from .compute import SIMULATION_CHECK, Analysis, FigureData
from .identify import DITHER, Identification
from .recording import LoopInfo, RunData
from .tables import damping_rows

__all__ = ["CAPTIONS", "ReportFigure", "report_figures"]

_LOADS = "node-6 loads F, M (plant_state: a load figure, never used for identification)"

#: Caption templates by figure id (the file name without ``.png``; ``stabilization`` for
#: every ``stabilization_<run>_<method>``). Fields: ``shown`` (the runs shown), ``nyq`` (the
#: Nyquist frequency, Hz), ``loads`` (the load channels), ``method``; stabilization: ``key``,
#: ``what`` (the method in words), ``criteria``, ``run``.
CAPTIONS: dict[str, str] = {
    "time_histories": "Node 6 time histories, open vs closed loop (Fig. 10): the first second "
    "and, below, the RMS of every second over the whole run (relative to the open loop's). "
    "{shown}.",
    "time_histories_paper_setup": "Node 6 time histories, open vs closed loop, 1 s: the "
    "reduced plant (the design's 13 modes), zeta_s = 0, the paper's 13-mode controller "
    "without a sensor filter, the sim loop's default noise (direct-call loop) — the setup "
    "our reproduction of Fig. 10 uses (the paper does not state the plant order of its "
    "simulation); not the recorded run.",
    "psd_overlay": "Power spectral density, open vs closed loop, to the Nyquist frequency "
    "({nyq:g} Hz): the sensor voltages (mean over channels) and the {loads}; predicted "
    "physical modes marked. {shown}.",
    "rms_reduction": "RMS over the run, open vs closed loop, and its reduction: every sensor "
    "and the {loads}. {shown}.",
    "pole_map": "Poles to the Nyquist frequency: every pole of the loop that ran (physical, "
    "estimator, alias, controller), the design's 13-mode eig(Ad − Bd K), the open-loop plant "
    "and the identified poles (Figs. 7, 9). {shown}.",
    "damping": "Damping ratio vs frequency (to Nyquist): the loop that ran, the design's "
    "13-mode figure, identified ± 2σ (closed and open loop, from the sensors) and the "
    "paper's Table 4. {shown}.",
    "mac_matrix": "MAC on the sensor channels: identified closed-loop modes ({method}) vs "
    "the predicted physical poles of the loop that ran. {shown}.",
    "stabilization": "Stabilization diagram, {key} ({what}), to the Nyquist frequency: "
    "{criteria}. {run}.",
    "controllability": "PBH controllability per mode and per actuator station, at the "
    "nominal speed and at rest (Fig. 8).",
    "steady_state": "Steady state along the span (Fig. 5).",
    "mode_shapes": "Mode shapes as deformed reference lines (Fig. 6).",
    "campbell": "Campbell diagram 0 – nominal speed, modes tracked by MAC, per-rev lines "
    "(3, 4, 5/rev highlighted).",
}

#: The identification methods in the stabilization captions.
_METHOD_WORDS = {SIMULATION_CHECK: "simulation check: input–output from the recorded "
                 "disturbance w", DITHER: "input–output from the recorded dither and the "
                 "measured sensors"}


@dataclasses.dataclass(frozen=True)
class ReportFigure:
    """One figure of the report.

    Attributes:
        name: its file name (``<id>.png``).
        caption: its caption on the page.
        draw: draws it (a :mod:`.figures` function on data computed beforehand).
    """

    name: str
    caption: str
    draw: Callable[[], Figure]


def _stamp(fig: Figure, text: str) -> Figure:
    """Add the run line (plant, ζs, seed, duration, design) under the figure's title."""
    sup = getattr(fig, "_suptitle", None)
    title = sup.get_text() if sup is not None else ""
    fig.suptitle(f"{title}\n{text}" if title else text, fontsize=9 if title else 8)
    return fig


def _stabilization(key: str, res: Identification, run: RunData, inf: LoopInfo
                   ) -> ReportFigure:
    name = "stabilization_" + key.replace(" ", "_").replace("-", "_") + ".png"
    caption = CAPTIONS["stabilization"].format(
        key=key, what=_METHOD_WORDS.get(res.method, "from the measured sensors"),
        criteria=res.diagram.criteria.describe(), run=inf.describe())
    stamp = f"{key}: {inf.describe()}"
    return ReportFigure(name, caption, lambda: _stamp(
        figures.stabilization_figure(res, run.us, 0.5 / run.dt), stamp))


def _run_figures(an: Analysis, data: FigureData) -> list[ReportFigure]:
    """The figures of the recorded runs and their identification."""
    ic = an.info["closed"]
    shown = f"closed: {ic.describe()}"
    if an.baseline is not None and "open" in an.info:
        shown += f";\nopen: {an.info['open'].describe()}"
    nyq = 0.5 / an.closed.dt
    fields = {"shown": shown, "nyq": nyq, "loads": _LOADS}
    out = [ReportFigure("time_histories.png", CAPTIONS["time_histories"].format(**fields),
                        lambda: figures.time_histories(an.baseline, an.closed, shown=shown,
                                                       faults=ic.faults))]
    ps = data.paper_setup
    if ps is not None:
        out.append(ReportFigure(
            "time_histories_paper_setup.png", CAPTIONS["time_histories_paper_setup"],
            lambda: figures.time_histories(ps.open, ps.closed, shown=(
                "reduced plant, zeta_s = 0, seed 0, 1 s, the paper's design "
                f"{ps.design_digest[:12]} (the paper's setup)"))))
    lc = an.loops.get("closed")
    marks = {c: p.frequency_hz for c, p in lc.physical.items()} if lc is not None else {}
    out.append(ReportFigure("psd_overlay.png", CAPTIONS["psd_overlay"].format(**fields),
                            lambda: _stamp(figures.psd_overlay(an.baseline, an.closed, marks),
                                           shown)))
    out.append(ReportFigure("rms_reduction.png", CAPTIONS["rms_reduction"].format(**fields),
                            lambda: _stamp(figures.rms_reduction(an.baseline, an.closed),
                                           shown)))
    pred = an.predictions
    if pred is not None:
        loops = dict(an.loops)
        out.append(ReportFigure("pole_map.png", CAPTIONS["pole_map"].format(**fields),
                                lambda: _stamp(figures.pole_map(pred, an.identified, nyq,
                                                                loops=loops), shown)))
    rows = damping_rows(an)
    out.append(ReportFigure("damping.png", CAPTIONS["damping"].format(**fields),
                            lambda: _stamp(figures.damping_figure(rows, nyq), shown)))
    prim = an.primary("closed")
    if prim is not None and lc is not None:
        res_c = an.identified[f"closed {prim.method}"]
        out.append(ReportFigure("mac_matrix.png", CAPTIONS["mac_matrix"].format(
            method=prim.method, **fields), lambda: _stamp(figures.mac_matrix(res_c, lc), shown)))
    out += [_stabilization(key, res, an.run_of(key), an.info.get(an.which(key), ic))
            for key, res in an.identified.items()]
    return out


def _model_figures(an: Analysis, data: FigureData) -> list[ReportFigure]:
    """The figures of the blade model: controllability, steady state, mode shapes, Campbell."""
    if an.plant is None:
        return []
    plant = an.plant
    model = (f"model: blade {plant.blade.name} (sha256 {plant.blade.digest()[:12]}), "
             f"|ω| = {float(np.linalg.norm(plant.omega)):g} rad/s; design "
             f"{an.design.digest[:12] if an.design is not None else '?'}")
    out = []
    if data.controllability is not None:
        ctrl, ctrl0 = data.controllability
        out.append(ReportFigure("controllability.png", CAPTIONS["controllability"],
                                lambda: _stamp(figures.controllability_figure(ctrl, ctrl0),
                                               model)))
    out.append(ReportFigure("steady_state.png", CAPTIONS["steady_state"],
                            lambda: _stamp(figures.steady_state_figure(plant), model)))
    out.append(ReportFigure("mode_shapes.png", CAPTIONS["mode_shapes"],
                            lambda: _stamp(figures.mode_shapes_figure(plant), model)))
    sweep = data.campbell
    if sweep is not None:
        nominal = float(np.linalg.norm(plant.omega))
        blade = f"model: blade {plant.blade.name} (sha256 {plant.blade.digest()[:12]})"
        out.append(ReportFigure("campbell.png", CAPTIONS["campbell"],
                                lambda: _stamp(figures.campbell_diagram(sweep, nominal), blade)))
    return out


def report_figures(an: Analysis, data: FigureData) -> list[ReportFigure]:
    """Every figure of the report of ``an``, in page order (see :func:`.report.write_report`
    for the list).

    Args:
        an: the analysis.
        data: the model figures' data (:func:`.compute.figure_data` of ``an``).

    Returns:
        The figures: file name, caption, and how to draw each.
    """
    return _run_figures(an, data) + _model_figures(an, data)

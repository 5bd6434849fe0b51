"""``blade study report DIR``: the study's figures and tables from ``DIR/results.parquet``
into ``DIR/report/index.html`` (PNG figures beside it), built with the analysis report's
escaping HTML builders (:mod:`blade_analysis.page`).

What is drawn depends on the table: a sweep (the first axis other than ``seed`` with more
than one value, the rotor speed first; one curve per combination of the other axes) gives
the stability figure, the damping map of the design modes and the node RMS measured and
predicted, with the stable range along the sweep; identification columns give the bias, σ
and coverage per mode over the seeds; failed cases are listed with their errors.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import StudyError
from .store import RESULTS, read_rows
from .summary import (
    design_modes,
    fault_effects,
    identification_stats,
    methods_in,
    ok_rows,
    stable_ranges,
    sweep,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from blade_analysis.page import Markup

    from .summary import IdentificationStats, StableRange

__all__ = ["summary_lines", "sweep_axes", "write_report"]

Row = dict[str, Any]
#: Sweep axes in order of preference (the rotor speed as the ratio to the design's).
PREFERRED = ("speed_ratio", "rotor_speed", "zeta_s", "design.delay_steps", "extra_delay")
SHOWN = ("status", "stable", "growth_rate", "worst_mode", "worst_frequency_hz", "cl.min_zeta",
         "rms.F3", "pred_rms.F3", "fault_rms.F3", "clamp_count", "monitor_trip_step",
         "elapsed_s", "error")


def sweep_axes(axes: dict[str, list[Any]]) -> tuple[str | None, list[str]]:
    """(the swept axis, the axes that make the groups): the first numeric axis of more than
    one value other than ``seed`` (:data:`PREFERRED` first), and the other such axes."""
    multi = [a for a, v in axes.items() if len(v) > 1 and a != "seed"]
    numeric = [a for a in multi if all(isinstance(x, int | float) for x in axes[a])]
    ranked = [a for a in PREFERRED if a in numeric] + [a for a in numeric if a not in PREFERRED]
    if not ranked:
        return None, multi
    return ranked[0], [a for a in multi if a != ranked[0]]


def summary_lines(folder: str | Path) -> list[str]:
    """What the report says in text (``blade study report`` prints it): the stable range
    along the sweep and, per case, the worst pole and the smallest design-mode damping, as
    a Markdown table.

    Raises:
        StudyError: no study table in ``folder``.
    """
    src = Path(folder)
    if not (src / RESULTS).is_file():
        msg = f"{src}: no {RESULTS} (run `blade study SPEC -o {src}` first)"
        raise StudyError(msg)
    rows = read_rows(src / RESULTS)
    axes = {k: list(v) for k, v in _meta(src).get("axes", {}).items()}
    x, groups = sweep_axes(axes)
    good = [r for r in ok_rows(rows) if r.get("growth_rate") is not None]
    faults = _fault_lines(rows)
    if x is None or not good:
        return [f"{len(rows)} cases, {len(ok_rows(rows))} ok", *faults]
    nominal = 1.0 if x == "speed_ratio" else float(axes[x][len(axes[x]) // 2])
    lines = [r.describe() for r in stable_ranges(rows, x, groups, nominal)]
    cols = [*groups, x, *(["rotor_speed"] if x == "speed_ratio" else [])]
    lines += ["", "| " + " | ".join([*cols, "stable", "growth rate (1/s)", "worst pole",
                                     "min design-mode ζ"]) + " |",
              "|" + " --- |" * (len(cols) + 4)]
    for r in sorted(good, key=lambda r: tuple(_sort_key(r.get(c)) for c in cols)):
        cells = [_fmt(r.get(c), 6) for c in cols]
        worst = f"{r.get('worst_mode')} at {_fmt(r.get('worst_frequency_hz'))} Hz"
        lines.append("| " + " | ".join([*cells, "yes" if r["stable"] else "**no**",
                                        f"{r['growth_rate']:+.3g}", worst,
                                        _fmt(r.get("cl.min_zeta"))]) + " |")
    return lines + faults


FAULT_HEAD = ("faults", "onset (s)", "seeds", "RMS F3", "RMS F3 from the onset",
              "predicted F3 (unfaulted)", "from the onset / unfaulted", "monitor trips",
              "clamps (median)")


def _fault_rows(rows: Sequence[Row]) -> list[list[Any]]:
    return [[e.faults, e.onset_s, e.seeds, e.rms, e.after, e.predicted, e.ratio,
             f"{e.trips}/{e.seeds}", e.clamps] for e in fault_effects(rows)]


def _fault_lines(rows: Sequence[Row]) -> list[str]:
    """The faults' effects (median over seeds) as a Markdown table; none without faults."""
    if not any("fault_onset_s" in r for r in rows):
        return []
    lines = ["", "| " + " | ".join(FAULT_HEAD) + " |", "|" + " --- |" * len(FAULT_HEAD)]
    for cells in _fault_rows(rows):
        lines.append("| " + " | ".join(f"`{c}`" if i == 0 else _fmt(c)
                                       for i, c in enumerate(cells)) + " |")
    return lines


def _sort_key(v: Any) -> tuple[int, Any]:
    return (0, v) if isinstance(v, int | float) else (1, str(v))


def _render(fig: Figure, path: Path) -> str:
    fig.savefig(path, dpi=100)
    return path.name


def write_report(folder: str | Path) -> Path:
    """Write ``folder/report/index.html`` (and its figures) from the study's table.

    Raises:
        StudyError: no study table in ``folder``.
    """
    from blade_analysis.page import element, join, void

    src = Path(folder)
    table = src / RESULTS
    if not table.is_file():
        msg = f"{src}: no {RESULTS} (run `blade study SPEC -o {src}` first)"
        raise StudyError(msg)
    rows = read_rows(table)
    meta = _meta(src)
    out = src / "report"
    out.mkdir(parents=True, exist_ok=True)
    axes = {k: list(v) for k, v in meta.get("axes", {}).items()}
    body: list[Markup] = [element("h1", f"Study {meta.get('study', src.name)}"),
                          element("p", _counts(rows, meta))]
    x, groups = sweep_axes(axes)
    modes = design_modes(ok_rows(rows))
    figs: list[tuple[str, str]] = []
    if x is not None:
        nominal = 1.0 if x == "speed_ratio" else None
        sw = sweep(rows, x, groups, ["growth_rate", "cl.min_zeta",
                                     *(f"cl.{m}.zeta" for m in modes),
                                     *(f"{k}.{q}{i}" for k in ("rms", "pred_rms")
                                       for q in "FM" for i in (1, 2, 3))])
        from .figures import damping_map, rms_figure, stability_figure

        if any("growth_rate" in r for r in rows):
            ranges = stable_ranges(rows, x, groups, nominal if nominal is not None else
                                   float(axes[x][len(axes[x]) // 2]))
            body += [element("h2", f"Stability along {x}"), _ranges(ranges)]
            figs.append((_render(stability_figure(sw, nominal), out / "stability.png"),
                         f"Growth rate of the sampled loop's worst pole (top; above 0 the loop "
                         f"is unstable) and the smallest loop damping ratio of a design mode "
                         f"(bottom) against {x}; one curve per {', '.join(groups) or 'study'}"
                         "; median over seeds."))
        if modes:
            figs.append((_render(damping_map(sw, modes, nominal), out / "damping_map.png"),
                         f"Robustness map: the loop damping ratio of each design mode (its "
                         f"physical pole in the sampled loop of the case's plant) against {x};"
                         " ✕ marks grid points where the loop is unstable."))
        if any("rms.F1" in r or "pred_rms.F1" in r for r in rows):
            figs.append((_render(rms_figure(sw), out / "rms.png"),
                         "Node RMS of |F| and |M| over the run: measured in the direct-call "
                         "loop (dots) and predicted from the sampled loop's covariance over the "
                         "same number of steps (lines)."))
    stats = {m: identification_stats(rows, m) for m in methods_in(rows)}
    if stats:
        from .figures import identification_figure

        body += [element("h2", "Identification over seeds"), _stats_table(stats)]
        figs.append((_render(identification_figure(stats), out / "identification.png"),
                     "Identification per design mode and method over the records it ran on: "
                     "bias of ζ against the loop's own pole (bar: RMS error), median σ_ζ/ζ, "
                     "and the share of records whose ±2σ interval holds the true f and ζ "
                     "(dashed: 0.95)."))
    for name, caption in figs:
        body.append(element("figure", void("img", src=name, alt=caption),
                            element("figcaption", caption)))
    if any("fault_onset_s" in r for r in rows):
        body += [element("h2", "Faults (node RMS, median over seeds)"),
                 _table(FAULT_HEAD, _fault_rows(rows))]
    body += [element("h2", "Cases"), _cases_table(rows, list(axes))]
    page = element("html", element("head", element("meta", charset="utf-8"),
                                   element("title", f"Study {meta.get('study', '')}"),
                                   element("style", _STYLE)),
                   element("body", join(body)))
    index = out / "index.html"
    index.write_text("<!DOCTYPE html>\n" + page + "\n")
    return index


_STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:auto}"
          "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
          "padding:2px 6px;text-align:right}img{max-width:100%}")


def _meta(src: Path) -> dict[str, Any]:
    try:
        meta: dict[str, Any] = json.loads((src / "study.json").read_text())["spec"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return meta


def _counts(rows: Sequence[Row], meta: dict[str, Any]) -> str:
    ok = len(ok_rows(rows))
    versions = sorted({str(r.get("software_version")) for r in rows})
    designs = len({r.get("design_digest") for r in rows})
    axes = "; ".join(f"{k}: {', '.join(map(str, v))}" for k, v in meta.get("axes", {}).items())
    return (f"{len(rows)} cases ({ok} ok, {len(rows) - ok} failed), {designs} designs, "
            f"software {', '.join(versions)}; spec {meta.get('source', '?')}; computes "
            f"{', '.join(meta.get('compute', []))}; axes {axes or 'none'}; fixed "
            f"{meta.get('fixed', {})}.")


def _fmt(v: Any, digits: int = 4) -> str:
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.{digits}g}"
    return "–" if v is None else str(v)


def _table(head: Sequence[str], body: Sequence[Sequence[Any]]) -> Markup:
    from blade_analysis.page import element, join

    return element("table", element("tr", join(element("th", h) for h in head)),
                   join(element("tr", join(element("td", _fmt(c)) for c in r)) for r in body))


def _ranges(ranges: Sequence[StableRange]) -> Markup:
    from blade_analysis.page import element, join

    return element("ul", join(element("li", r.describe()) for r in ranges))


def _stats_table(stats: dict[str, list[IdentificationStats]]) -> Markup:
    body = [(s.method, s.mode, f"{s.found}/{s.records}", 100 * s.bias_f, 100 * s.rms_f,
             100 * s.bias_zeta, 100 * s.rms_zeta, 100 * s.sigma_zeta, s.coverage_f,
             s.coverage_zeta) for ss in stats.values() for s in ss]
    return _table(("method", "mode", "found", "bias f %", "RMS f %", "bias ζ %", "RMS ζ %",
                   "median σζ/ζ %", "coverage f", "coverage ζ"), body)


def _cases_table(rows: Sequence[Row], axes: Sequence[str], limit: int = 500) -> Markup:
    from blade_analysis.page import element, join

    cols = ["case", *axes, *(c for c in SHOWN if any(c in r for r in rows))]
    body = [[r.get(c) for c in cols] for r in rows[:limit]]
    note = (f"the first {limit} of {len(rows)} cases; every column of every case: "
            f"../{RESULTS}" if len(rows) > limit else f"every column: ../{RESULTS}")
    return join([_table(cols, body), element("p", note)])

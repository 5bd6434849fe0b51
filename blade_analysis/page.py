"""The report's HTML page, built from escaped elements.

:func:`element` (and :func:`void` for elements without content) builds HTML from text:
every child and every attribute value is escaped unless it is :class:`Markup`, which only
these builders return. :func:`report_page` lays out the page of an :class:`.Analysis`:
provenance, links to the reports in subfolders, notes, one section per identification (the
per-mode table of :func:`.tables.mode_table`, the modes not identified and why, the poles
paired with no physical mode) and the figures with their captions.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from pathlib import PurePath
from typing import Any

import numpy as np

from .compute import SIMULATION_CHECK, Analysis
from .identify import DITHER, OUTPUT_ONLY
from .tables import fault_rows, mode_rows, mode_table

__all__ = ["Markup", "element", "join", "report_page", "text", "void"]


class Markup(str):
    """HTML that is safe as it is (built by :func:`element`, :func:`void`, :func:`join`)."""

    __slots__ = ()


def text(value: object) -> Markup:
    """``value`` as HTML: escaped (``& < > " '``), unless it is :class:`Markup` already."""
    return value if isinstance(value, Markup) else Markup(html.escape(str(value)))


def _attributes(attrs: dict[str, object]) -> str:
    # a trailing underscore lets a Python keyword name an attribute: class_ -> class
    return "".join(f" {k.rstrip('_')}='{html.escape(str(v))}'" for k, v in attrs.items())


def element(tag: str, *children: object, **attrs: object) -> Markup:
    """``<tag attr='value'>children</tag>``, every child and attribute value escaped.

    Args:
        tag: the element's name (a literal of the caller, not data).
        *children: its content, in order: text (escaped) or :class:`Markup` (kept).
        **attrs: its attributes (``class_`` for ``class``); values escaped.

    Returns:
        The element as :class:`Markup`.
    """
    content = "".join(text(c) for c in children)
    return Markup(f"<{tag}{_attributes(attrs)}>{content}</{tag}>")


def void(tag: str, **attrs: object) -> Markup:
    """An element without content (``<img src='…'>``), attribute values escaped."""
    return Markup(f"<{tag}{_attributes(attrs)}>")


def join(parts: Iterable[object], sep: str = "\n") -> Markup:
    """``parts`` (text escaped, :class:`Markup` kept) one after the other, ``sep`` between."""
    return Markup(sep.join(text(p) for p in parts))


# --- cells -------------------------------------------------------------------------------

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


def _table(head: Sequence[str], rows: Iterable[Sequence[object]], **attrs: object) -> Markup:
    """A table: one header row, then one row per sequence of cells."""
    lines = [element("tr", *(element("th", h) for h in head))]
    lines += [element("tr", *(element("td", c) for c in cells)) for cells in rows]
    return element("table", join(["", *lines, ""]), **attrs)


def _mode_table(rows: list[dict[str, Any]], closed: bool) -> Markup:
    """The per-mode table: identified ± 2σ, predicted (loop that ran), design, Table 4."""
    head = ["class", "f pred [Hz]", "f id ± 2σ [Hz]", "Δf", "ζ pred (loop that ran)",
            "ζ id ± 2σ", "Δζ"]
    head += ["ζ design (13-mode)", "paper Table 4"] if closed else []
    head += ["MAC", "note"]
    cells = []
    for r in rows:
        fs = r.get("frequency_std_hz")
        row = [
            str(r["class"]) + ("" if r.get("design_mode", True) else " (residual)"),
            _num(r["predicted_frequency_hz"], ".3f"),
            _pm(r["frequency_hz"], 2 * fs if isinstance(fs, (int, float)) else None)
            if r["frequency_hz"] is not None else "not identified",
            _pct(r["frequency_hz"], r["predicted_frequency_hz"]),
            _num(r["predicted_damping_ratio"], ".4f"),
            _pm(r["damping_ratio"], r.get("damping_ratio_2sigma")),
            _pct(r["damping_ratio"], r["predicted_damping_ratio"]),
        ]
        if closed:
            row += [_num(r.get("design_damping_ratio"), ".4f"),
                    _num(r.get("paper_table4"), ".4f")]
        row += [_num(r["mac"], ".2f"), r.get("reason") or ""]
        cells.append(row)
    return _table(head, cells)


def _others_table(rows: list[dict[str, Any]]) -> Markup:
    """Identified poles not paired with a physical mode."""
    head = ["f id [Hz]", "ζ id ± 2σ", "paired with", "f pred [Hz]", "ζ pred", "MAC"]
    cells = []
    for r in rows:
        sd = r.get("damping_ratio_std")
        alias = r.get("alias_of")
        pair = (f"alias of {alias} (above Nyquist)" if alias else
                r.get("paired_pole") or "no predicted pole within tolerance")
        cells.append([_num(r["frequency_hz"], ".3f"),
                      _pm(r["damping_ratio"], 2 * sd if isinstance(sd, (int, float)) else None),
                      str(pair), _num(r["predicted_frequency_hz"], ".3f"),
                      _num(r["predicted_damping_ratio"], ".4f"), _num(r["mac"], ".2f")])
    return _table(head, cells)


# --- the page ----------------------------------------------------------------------------

#: The sections of the page, per run and method, in this order: (run, method, title).
SECTIONS = tuple(
    (which, method, f"{title}: {what}")
    for which, title in (("closed", "Closed loop"), ("open", "Open loop"))
    for method, what in (
        (DITHER, "from the recorded dither and the measured sensors (IO subspace)"),
        (OUTPUT_ONLY, "from the measured sensors (output-only SSI-COV)"),
        (SIMULATION_CHECK, "simulation check (IO from the recorded disturbance w)")))

_CSS = Markup("""body{font-family:sans-serif;max-width:1300px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;
padding:3px 7px;text-align:right}th{background:#eee}td:first-child{text-align:left}
td:last-child{text-align:left;max-width:28em}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}.prov td{text-align:left}
figcaption{font-size:0.9em;color:#444;margin-bottom:1.5em}.note{color:#a40}""")


def _section(an: Analysis, key: str, title: str, closed: bool) -> list[Markup]:
    res = an.identified[key]
    table = mode_table(an, key)
    rows = mode_rows(an, key)
    parts = [element("h2", title)]
    if res.method == SIMULATION_CHECK:
        parts.append(element("p", "Simulation check: identified input–output from the "
                             "recorded disturbance w, which no rotor test can measure; the "
                             "result from the measured sensors is above.", class_="note"))
    parts.append(_mode_table(table, closed))
    no_sigma = [str(r["class"]) for r in table
                if r["identified"] and r["damping_ratio_std"] is None]
    if no_sigma:
        parts.append(element("p", f"No standard error for {', '.join(no_sigma)}: the pole "
                             f"was lost in more than one of the {res.segments} "
                             "delete-one-segment replicates, so its estimate is not robust.",
                             class_="note"))
    missing = [r for r in table if not r["identified"]]
    if missing:
        parts.append(join([element("p", "Not identified:"), element("ul", *(
            element("li", f"{r['class']}: {r['reason']}") for r in missing))], sep=""))
    else:
        parts.append(element("p", "Every design mode and every predicted physical mode below "
                             "Nyquist is identified."))
    others = [r for r in rows if r["class"] is None]
    if others:
        parts.append(element("p", "Identified poles not paired with a physical mode "
                             "(estimator poles, aliases of modes above Nyquist, unpaired):"))
        parts.append(_others_table(others))
    return parts


def _fault_section(an: Analysis) -> list[Markup]:
    """Before and after the faults: the design modes identified in each segment."""
    fs = an.faults
    if fs is None:
        return []
    what = "; ".join(f"{f} (from {t:g} s)" for f, t in fs.faults)
    parts = [element("h2", "Before and after the faults"),
             element("p", f"The plant was injected with {what}. The measured signals are "
                     f"identified apart from {fs.before[0]:g} to {fs.before[1]:g} s (before) "
                     f"and from {fs.after[0]:g} to {fs.after[1]:g} s (after, once the "
                     "response has settled to the new loop); ± 2σ from the segments.")]
    parts += [element("p", n, class_="note") for n in fs.notes]
    rows = fault_rows(an)

    def cells(r: dict[str, Any], name: str) -> list[str]:
        return [_num(r[f"{name}_frequency_hz"], ".3f"),
                _pm(r[f"{name}_damping_ratio"], None if r[f"{name}_damping_ratio_std"] is None
                    else 2 * r[f"{name}_damping_ratio_std"])]

    if rows:
        parts.append(_table(["mode", "f before [Hz]", "ζ before", "f after [Hz]", "ζ after",
                             "ζ after / before"],
                            [[r["class"], *cells(r, "before"), *cells(r, "after"),
                              _ratio(r["after_damping_ratio"], r["before_damping_ratio"])]
                             for r in rows]))
    return parts


def _ratio(a: Any, b: Any) -> str:
    return "–" if a is None or b is None or b == 0 else f"{a / b:.2f}"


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


def _no_dither_note() -> Markup:
    return element(
        "p", "No dither ran: the modes come from the ambient response (output-only). A run "
        "with a known excitation, e.g. ", element("code", "blade loop --dither 350@8-320/0.4 "
                                                  "--record RUN"),
        ", is identified input–output from it (with this dither, 60 s of the ATR's closed "
        "loop identify every design mode).", class_="note")


def report_page(an: Analysis, figures: Sequence[tuple[str, str]],
                related: Sequence[tuple[str, str]] = ()) -> str:
    """The report's HTML page.

    Args:
        an: the analysis.
        figures: (file name, caption) of each figure, in page order.
        related: (link, description) of other reports to link.

    Returns:
        The page (a complete HTML document).
    """
    head = element("head", void("meta", charset="utf-8"),
                   element("title", f"Damping analysis: {PurePath(an.closed.source).name}"),
                   element("style", _CSS))
    parts = [element("h1", "Damping analysis of the active twist rotor blade"),
             element("table", *(element("tr", element("th", k), element("td", v))
                                for k, v in an.provenance.items()), class_="prov")]
    parts += [element("p", "Also in this folder: ", element("a", href, href=href), f" — {what}.")
              for href, what in related]
    parts += [element("p", f"{which} run: {n}.", class_="note")
              for which, inf in an.info.items() for n in inf.notes]
    parts += [element("p", f"{which} run, dither {dl['dither']}: {_loads_sentence(dl)}")
              for which, dl in an.dither_loads.items()]
    if not any(r.dither is not None for r in (an.closed, an.baseline) if r is not None):
        parts.append(_no_dither_note())
    parts += [element("p", f"{key}: {len(res.modes)} stable modes from {res.duration_s:g} s "
                      f"({res.n_samples} samples, dt = {res.dt:g} s) of "
                      f"{an.run_of(key).source}.")
              for key, res in an.identified.items()]
    parts.append(element("p", "f, ζ pred: the pole of the loop that ran (the sampled closed "
                         "loop of the simulated plant with its sensor filter, estimator and "
                         "controller; open loop: the plant) paired by frequency and MAC; ζ "
                         "design: the design's own 13-mode eig(Ad − Bd K); Δ relative to the "
                         "loop that ran; ± 2σ from the segments."))
    for which, method, title in SECTIONS:
        key = f"{which} {method}"
        if key in an.identified:
            parts += _section(an, key, title, which == "closed")
    parts += _fault_section(an)
    parts += [element("figure", void("img", src=name, alt=PurePath(name).stem),
                      element("figcaption", caption))
              for name, caption in figures]
    body = element("body", join(["", *parts, ""]))
    return "<!doctype html>" + element("html", head, body) + "\n"

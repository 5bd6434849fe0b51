"""The study report's figures: each takes precomputed data (:mod:`.summary`) and returns a
matplotlib Figure, built without pyplot (PNG through the Agg canvas); the caller writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .summary import IdentificationStats, Sweep

__all__ = ["damping_map", "identification_figure", "rms_figure", "stability_figure"]


def _figure(width: float, height: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def stability_figure(sw: Sweep, nominal: float | None = None) -> Figure:
    """The growth rate of the sampled loop's worst pole (column ``growth_rate``) and the
    smallest loop damping of a design mode (``cl.min_zeta``) along the sweep, one curve per
    group; growth above 0: unstable."""
    fig = _figure(11, 7.5)
    top, bottom = fig.subplots(2, 1, sharex=True)
    x = np.asarray(sw.x)
    for label, cols in sw.curves.items():
        g = np.asarray(cols.get("growth_rate", (math.nan,) * x.size))
        top.plot(x, g, "o-", ms=4, label=label)
        if "cl.min_zeta" in cols:
            bottom.plot(x, cols["cl.min_zeta"], "o-", ms=4, label=label)
    top.axhline(0.0, color="k", lw=0.8)
    top.set_yscale("symlog", linthresh=1e-3)
    top.set_ylabel("growth rate of the worst pole (1/s)\n> 0: unstable")
    top.legend(loc="best")
    top.grid(alpha=0.3)
    bottom.set_ylabel("smallest loop damping ratio\nof a design mode")
    bottom.set_xlabel(sw.axis)
    bottom.grid(alpha=0.3)
    for ax in (top, bottom):
        if nominal is not None:
            ax.axvline(nominal, color="0.5", ls="--", lw=0.8)
    return fig


def damping_map(sw: Sweep, modes: Sequence[str], nominal: float | None = None) -> Figure:
    """Per group, the loop damping ratio of each design mode (rows) along the sweep
    (columns); grid points where the loop is unstable are marked ✕ above the map."""
    groups = list(sw.curves)
    fig = _figure(11, 1.0 + 3.6 * len(groups))
    axes = np.atleast_1d(fig.subplots(len(groups), 1, squeeze=False)[:, 0])
    x = np.asarray(sw.x)
    edges = _edges(x)
    top = max((np.nanmax(np.asarray([sw.curves[g].get(f"cl.{m}.zeta", (math.nan,))
                                      for m in modes], dtype=float), initial=0.0)
               for g in groups), default=0.1)
    mesh = None
    for ax, g in zip(axes, groups, strict=True):
        z = np.asarray([sw.curves[g].get(f"cl.{m}.zeta", (math.nan,) * x.size)
                        for m in modes], dtype=float)
        mesh = ax.pcolormesh(edges, np.arange(len(modes) + 1), z, cmap="viridis", vmin=0.0,
                             vmax=min(float(top), 0.2), shading="flat")
        ax.set_yticks(np.arange(len(modes)) + 0.5, labels=list(modes))
        ax.invert_yaxis()
        growth = np.asarray(sw.curves[g].get("growth_rate", (math.nan,) * x.size))
        bad = x[growth > 1e-6]
        ax.plot(bad, np.full(bad.size, -0.35), "x", color="crimson", ms=7, clip_on=False)
        if nominal is not None:
            ax.axvline(nominal, color="w", ls="--", lw=0.8)
        ax.set_title(f"{g}: loop damping ratio per design mode (✕ unstable loop)", fontsize=10)
        ax.set_xlabel(sw.axis)
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes), label="damping ratio ζ", shrink=0.9)
    return fig


def _edges(x: np.ndarray) -> np.ndarray:
    if x.size == 1:
        return np.array([x[0] - 0.5, x[0] + 0.5])
    mid = 0.5 * (x[1:] + x[:-1])
    return np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])


def rms_figure(sw: Sweep) -> Figure:
    """Node RMS of |F| and |M| along the sweep: measured in the direct-call run (``rms.*``,
    dots) and predicted from the sampled loop's covariance (``pred_rms.*``, lines)."""
    fig = _figure(11, 6.5)
    axes = fig.subplots(1, 2)
    x = np.asarray(sw.x)
    for ax, q in zip(axes, ("F", "M"), strict=True):
        for n, (label, cols) in enumerate(sw.curves.items()):
            color = f"C{n % 10}"
            for kind, style in (("rms", "o"), ("pred_rms", "-")):
                comps = [cols.get(f"{kind}.{q}{i}") for i in (1, 2, 3)]
                if any(c is None for c in comps):
                    continue
                norm = np.sqrt(np.sum(np.asarray(comps, dtype=float) ** 2, axis=0))
                what = "measured" if kind == "rms" else "predicted"
                ax.plot(x, norm, style, color=color, ms=4, label=f"{label} ({what})")
        ax.set_yscale("log")
        ax.set_xlabel(sw.axis)
        ax.set_ylabel(f"node RMS |{q}| ({'N' if q == 'F' else 'N m'})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return fig


def identification_figure(stats: dict[str, list[IdentificationStats]]) -> Figure:
    """Per method and design mode: the bias of ζ with its RMS error, the median σ_ζ/ζ, and
    the ±2σ coverage of f and ζ over the records (0.95 expected of calibrated σ)."""
    fig = _figure(12, 9)
    ax_b, ax_s, ax_c = fig.subplots(3, 1, sharex=True)
    modes = list(dict.fromkeys(s.mode for ss in stats.values() for s in ss))
    pos = np.arange(len(modes))
    width = 0.8 / max(len(stats), 1)
    for i, (method, ss) in enumerate(stats.items()):
        by = {s.mode: s for s in ss}
        off = pos - 0.4 + (i + 0.5) * width
        bias = [100 * by[m].bias_zeta if m in by else math.nan for m in modes]
        rms = [100 * by[m].rms_zeta if m in by else math.nan for m in modes]
        ax_b.bar(off, bias, width, yerr=rms, capsize=2, label=method, color=f"C{i}")
        ax_s.bar(off, [100 * by[m].sigma_zeta if m in by else math.nan for m in modes],
                 width, color=f"C{i}", label=method)
        ax_c.plot(off, [by[m].coverage_zeta if m in by else math.nan for m in modes], "o",
                  color=f"C{i}", label=f"{method}: ζ")
        ax_c.plot(off, [by[m].coverage_f if m in by else math.nan for m in modes], "^",
                  color=f"C{i}", mfc="none", label=f"{method}: f")
    ax_b.axhline(0, color="k", lw=0.8)
    ax_b.set_ylabel("bias of ζ (%)\nbar: RMS error")
    ax_b.legend(fontsize=8)
    ax_s.set_ylabel("median σ_ζ/ζ (%)")
    ax_c.axhline(0.95, color="0.4", ls="--", lw=0.8)
    ax_c.set_ylim(-0.05, 1.05)
    ax_c.set_ylabel("±2σ coverage")
    ax_c.legend(fontsize=7, ncol=3)
    ax_c.set_xticks(pos, labels=modes)
    for ax in (ax_b, ax_s, ax_c):
        ax.grid(alpha=0.3, axis="y")
    return fig

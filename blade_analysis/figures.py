"""The report's figures. Each function takes results computed beforehand (runs, identified
modes, predictions, :func:`.compute.figure_data`) and returns a matplotlib Figure: no
design, loop or sweep runs here; the caller writes the files (``fig.savefig(path)``).
Figures are built without pyplot (no global state, no display needed; PNG through the Agg
canvas).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from blade_model.control import Controllability
from blade_model.fe import nodal_values
from blade_model.kinematics import reference_line
from blade_model.plant import Plant
from blade_model.validation import paper_tables

from .identify import Identification
from .predict import Campbell, LoopModel, Predictions
from .recording import RunData
from .stabilization import STABLE, STABLE_FREQUENCY, STABLE_FREQUENCY_DAMPING, mac

__all__ = [
    "campbell_diagram",
    "controllability_figure",
    "damping_figure",
    "mac_matrix",
    "mode_shapes_figure",
    "pole_map",
    "psd_overlay",
    "rms_reduction",
    "stabilization_figure",
    "steady_state_figure",
    "time_histories",
]

_GROUPS = (("F", "N", 0), ("M", "N m", 3), ("V", "m/s", 6), ("Ω", "rad/s", 9))
_COMP = ("1", "2", "3")


def _rms_per_second(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, RMS) of ``x`` (n, ...) over consecutive 1 s windows (t: window centres)."""
    w = max(1, round(1.0 / dt))
    n = x.shape[0] // w
    if n == 0:
        return np.zeros(0), np.zeros((0, *x.shape[1:]))
    blocks = x[: n * w].reshape(n, w, *x.shape[1:])
    return (np.arange(n) + 0.5) * w * dt, np.sqrt(np.mean(blocks**2, axis=1))


def time_histories(open_run: RunData | None, closed_run: RunData, node: int = 6,
                   seconds: float = 1.0, shown: str = "",
                   faults: Sequence[tuple[str, float]] = ()) -> Figure:
    """Node perturbations F, M, V, Ω over the first ``seconds``, open vs closed (Fig. 10),
    and below the whole run: the RMS of every second of |F|, |M|, |V|, |Ω| relative to the
    open loop's RMS over the run (the envelope of the full record); ``shown`` says which
    plant and run the figure shows; ``faults`` (spec, onset s) of the closed run are marked
    on its panels."""
    runs = [(r, t) for r, t in ((open_run, "open loop"), (closed_run, "closed loop"))
            if r is not None and r.node_states is not None]
    fig = Figure(figsize=(12, 11), layout="constrained")
    if not runs:
        ax = fig.add_subplot()
        ax.text(0.5, 0.5, "no node states recorded (plant_state topic)", ha="center")
        ax.set_axis_off()
        return fig
    axes = fig.subplots(5, len(runs), squeeze=False,
                        gridspec_kw={"height_ratios": [1, 1, 1, 1, 1.2]})
    ref: dict[int, float] = {}
    for col, (run, title) in enumerate(runs):
        assert run.node_states is not None
        j = run.nodes.index(node) if node in run.nodes else 0
        n = min(run.n_samples, round(seconds / run.dt))
        t = np.arange(n) * run.dt
        for row, (sym, unit, off) in enumerate(_GROUPS):
            ax = axes[row, col]
            for c in range(3):
                ax.plot(t, run.node_states[:n, j, off + c], lw=0.8, label=f"d{sym}{_COMP[c]}")
            ax.set_ylabel(f"d{sym} [{unit}]")
            ax.grid(alpha=0.3)
            if row < 3:
                ax.tick_params(labelbottom=False)
            if col == 0:
                ax.legend(loc="upper right", fontsize=7, ncol=3)
            if row == 0:
                ax.set_title(f"{title}: node {run.nodes[j] if run.nodes else node}, first "
                             f"{n * run.dt:g} s of {run.duration_s:g} s")
        axes[3, col].set_xlabel("time [s]")
        bx = axes[4, col]
        for g, (sym, _unit, off) in enumerate(_GROUPS):
            mag = np.linalg.norm(run.node_states[:, j, off:off + 3], axis=1)
            tt, r = _rms_per_second(mag, run.dt)
            if g not in ref:  # the first run shown (the open loop when there is one)
                ref[g] = float(np.sqrt(np.mean(mag**2))) or 1.0
            bx.plot(tt, r / ref[g], "o-", ms=3, lw=1, label=f"|d{sym}|")
        bx.set_yscale("log")
        bx.set_xlim(0, run.duration_s)
        bx.set_xlabel("time [s] (whole run)")
        bx.set_ylabel(f"RMS per second / {runs[0][1]} RMS")
        bx.grid(alpha=0.3, which="both")
        bx.legend(fontsize=7, ncol=4, loc="best")
        bx.set_title(f"{title}: RMS of every second, whole run", fontsize=9)
        if run is closed_run:
            for spec, at in faults:
                for ax in (*(axes[r, col] for r in range(4) if at <= n * run.dt), bx):
                    ax.axvline(at, color="k", ls="--", lw=1)
                bx.annotate(f"fault {spec}", (at, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(3, -3), textcoords="offset points", va="top",
                            fontsize=7, rotation=90)
    for row in range(5):  # same scale open/closed
        lims = [axes[row, c].get_ylim() for c in range(len(runs))]
        lo, hi = min(x[0] for x in lims), max(x[1] for x in lims)
        for c in range(len(runs)):
            axes[row, c].set_ylim(lo, hi)
    fig.suptitle(f"Noise response at the blade centre (cf. paper Fig. 10){': ' if shown else ''}"
                 f"{shown}", fontsize=9)
    return fig


def _psd(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import welch

    f, p = welch(x - x.mean(axis=0), fs=1.0 / dt, nperseg=min(2048, x.shape[0]), axis=0)
    return f, p


def psd_overlay(open_run: RunData | None, closed_run: RunData,
                marks: Mapping[str, float] | None = None, node: int = 6) -> Figure:
    """PSD open vs closed loop to Nyquist: the sensors (mean over channels) and the node's
    loads F2, F3, M1 (plant_state), predicted modes marked."""
    runs = [(r, t, c) for r, t, c in ((open_run, "open loop", "C0"),
                                       (closed_run, "closed loop", "C3")) if r is not None]
    fig = Figure(figsize=(12, 9), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    panels = [("sensor voltages (mean PSD)", "V²/Hz", None), ("dF2", "N²/Hz", 1),
              ("dF3", "N²/Hz", 2), ("dM1", "(N m)²/Hz", 3)]
    nyq = 0.5 / closed_run.dt
    for ax, (name, unit, comp) in zip(axes, panels, strict=True):
        for run, title, col in runs:
            if comp is None:
                f, p = _psd(run.us, run.dt)
                ax.semilogy(f, p.mean(axis=1), color=col, lw=0.8, label=title)
                continue
            if run.node_states is None:
                continue
            j = run.nodes.index(node) if node in run.nodes else 0
            f, p = _psd(run.node_states[:, j, comp], run.dt)
            ax.semilogy(f, p, color=col, lw=0.8, label=title)
        for k, (cls, fm) in enumerate(sorted((marks or {}).items(), key=lambda x: x[1])):
            if fm < nyq:
                ax.axvline(fm, color="0.6", lw=0.5, ls=":")
                ax.text(fm, 0.99 - 0.06 * (k % 3), f" {cls}", fontsize=6, va="top",
                        transform=ax.get_xaxis_transform(), color="0.4")
        ax.set_xlim(0, nyq)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"PSD [{unit}]")
        where = "" if comp is None else f" at node {node}"
        ax.set_title(f"{name}{where}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle("Open vs closed loop spectra, to the Nyquist frequency")
    return fig


def rms_reduction(open_run: RunData | None, closed_run: RunData, node: int = 6) -> Figure:
    """RMS over the run, open vs closed, and the reduction in %: per sensor and per load
    component of the node (F, M, V, Ω from plant_state)."""
    fig = Figure(figsize=(12, 8), layout="constrained")
    ax, bx = fig.subplots(2, 1)
    comps = [f"{g}{c}" for g, _u, _o in _GROUPS for c in _COMP]

    def rms(x: np.ndarray) -> np.ndarray:
        out: np.ndarray = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
        return out

    def panel(axis: Axes, names: list[str], op: np.ndarray | None, cl: np.ndarray,
              title: str) -> None:
        x = np.arange(len(names))
        if op is None:
            axis.bar(x, cl, 0.8, color="C3", label="closed loop RMS")
            axis.set_ylabel("RMS")
        else:
            red = 100 * (1 - cl / np.where(op > 0, op, np.nan))
            axis.bar(x, red, 0.8, color=np.where(red >= 0, "C2", "C3"))
            for xi, r in zip(x, red, strict=True):
                if np.isfinite(r):
                    axis.text(float(xi), float(r), f"{r:.0f}", ha="center",
                              va="bottom" if r >= 0 else "top", fontsize=7)
            axis.axhline(0, color="k", lw=0.6)
            axis.set_ylabel("RMS reduction closed vs open [%]")
        axis.set_xticks(x, names, rotation=60 if len(names) > 14 else 0, fontsize=7)
        axis.set_title(title)
        axis.grid(alpha=0.3, axis="y")

    panel(ax, [f"s{i + 1}" for i in range(closed_run.us.shape[1])],
          rms(open_run.us) if open_run is not None else None, rms(closed_run.us),
          "sensor voltages")
    if closed_run.node_states is not None:
        j = closed_run.nodes.index(node) if node in closed_run.nodes else 0
        op = None
        if open_run is not None and open_run.node_states is not None:
            jo = open_run.nodes.index(node) if node in open_run.nodes else 0
            op = rms(open_run.node_states[:, jo, :])
        panel(bx, [f"d{c}" for c in comps], op, rms(closed_run.node_states[:, j, :]),
              f"node {node} loads and velocities (plant_state)")
    else:
        bx.text(0.5, 0.5, "no node states recorded (plant_state topic)", ha="center")
        bx.set_axis_off()
    fig.suptitle("RMS reduction by the closed loop")
    return fig


def mac_matrix(res: Identification, loop: LoopModel) -> Figure:
    """MAC (sensor channels) of the identified modes vs the loop's predicted physical poles."""
    fig = Figure(figsize=(12, 8), layout="constrained")
    ax = fig.add_subplot()
    poles = list(loop.physical.values())
    if not res.modes or not poles:
        ax.text(0.5, 0.5, "no identified modes or no predicted poles", ha="center")
        ax.set_axis_off()
        return fig
    ident = np.stack([m.shape for m in res.modes], axis=1)
    pred = np.stack([p.shape for p in poles], axis=1)
    m = mac(ident, pred)
    im = ax.imshow(m, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(poles)), [f"{p.mode}\n{p.frequency_hz:.0f}" for p in poles],
                  fontsize=7)
    ax.set_yticks(range(len(res.modes)),
                  [f"{md.frequency_hz:.1f} Hz {md.label or '?'}" for md in res.modes],
                  fontsize=7)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            if m[i, j] >= 0.3:
                ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="k" if m[i, j] > 0.6 else "w")
    ax.set_xlabel("predicted physical pole of the loop that ran (class, Hz)")
    ax.set_ylabel(f"identified ({res.method})")
    fig.colorbar(im, ax=ax, label="MAC")
    fig.suptitle("MAC: identified vs predicted mode shapes at the sensors")
    return fig


def pole_map(pred: Predictions, identified: Mapping[str, Identification],
             fmax_hz: float = 500.0, *, loops: Mapping[str, LoopModel] | None = None) -> Figure:
    """Poles in the s-plane to ``fmax_hz`` (the Nyquist frequency): every pole of the loop
    that ran (physical, estimator, alias, controller), the design's 13-mode eig(A−BK), the
    open-loop plant and the identified poles (Figs. 7, 9).

    Left: the full map (Re s vs Im s, rad/s); right: damping ratio vs frequency, which
    separates the lightly damped poles the left panel crowds onto the imaginary axis.
    """
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    wmax = 2 * np.pi * fmax_hz * 1.0001

    def put(s: np.ndarray, style: dict[str, object], label: str) -> None:
        s = s[(s.imag > 0) & (np.abs(s) < wmax)]
        if s.size:
            ax.plot(s.real, s.imag, linestyle="none", label=label, **style)
            bx.plot(np.abs(s) / (2 * np.pi), -s.real / np.abs(s), linestyle="none", **style)

    def poles(f: np.ndarray, z: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * np.asarray(f, dtype=float)
        z = np.asarray(z, dtype=float)
        out: np.ndarray = -z * w + 1j * w * np.sqrt(np.clip(1 - z**2, 0, 1))
        return out

    put(poles(pred.open_frequency_hz, pred.open_damping_ratio),
        {"marker": "o", "mfc": "none", "color": "0.4"},
        f"open-loop plant modes (ζs = {pred.structural_damping:g})")
    put(poles(pred.closed_frequency_hz, pred.closed_damping_ratio),
        {"marker": "s", "mfc": "none", "color": "C0", "ms": 9}, "design, 13-mode eig(Ad−BdK)")
    styles: dict[str, tuple[dict[str, object], str]] = {
        "physical": ({"marker": "o", "color": "C0", "ms": 4}, "physical"),
              "estimator": ({"marker": "^", "mfc": "none", "color": "C2"}, "estimator"),
              "alias": ({"marker": "d", "mfc": "none", "color": "0.55", "ms": 6},
                        "alias of a mode above Nyquist"),
              "controller": ({"marker": ".", "color": "0.75", "ms": 3},
                             "filter / ua / delay")}
    for which, lp in (loops or {}).items():
        for kind, (style, text) in styles.items():
            sel = [p for p in lp.poles if p.kind == kind]
            if sel:
                st = dict(style)
                if which == "open":
                    st["color"] = "C8" if kind == "physical" else st["color"]
                put(poles(np.array([p.frequency_hz for p in sel]),
                          np.array([p.damping_ratio for p in sel])), st,
                    f"{which} loop that ran: {text}")
    colors = {"closed io": "C3", "closed output-only": "C1", "open io": "C4",
              "open output-only": "C5"}
    for name, res in identified.items():
        if not res.modes:
            continue
        f = np.array([m.frequency_hz for m in res.modes])
        z = np.array([m.damping_ratio for m in res.modes])
        put(poles(f, z), {"marker": "x", "color": colors.get(name, "k"), "ms": 7},
            f"identified: {name}" + (" (simulation check)" if name.endswith(" io") else ""))
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.set_ylim(0, 2 * np.pi * fmax_hz * 1.02)
    ax.set_title(f"pole map to {fmax_hz:g} Hz")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    bx.set_xlabel("frequency [Hz]")
    bx.set_ylabel("damping ratio ζ")
    bx.set_yscale("log")
    bx.set_ylim(1e-3, 1.0)
    bx.set_xlim(0, fmax_hz)
    bx.set_title("same poles: ζ vs frequency")
    bx.grid(alpha=0.3, which="both")
    fig.suptitle("Poles: the loop that ran, the design, the open-loop plant, identified "
                 "(cf. Figs. 7, 9)")
    return fig


def damping_figure(rows: Sequence[Mapping[str, object]], fmax_hz: float = 500.0) -> Figure:
    """ζ vs frequency per mode class to ``fmax_hz``: the loop that ran, the design's 13-mode
    figure, identified ± 2σ (closed and open loop) and the paper's Table 4.

    ``rows`` are the report's mode-table rows (keys: class, predicted_frequency_hz,
    predicted_damping_ratio, design_frequency_hz, design_damping_ratio, frequency_hz,
    damping_ratio, damping_ratio_std, and optionally open_frequency_hz, open_damping_ratio,
    open_damping_ratio_std, open_predicted_damping_ratio).
    """
    fig = Figure(figsize=(13, 7), layout="constrained")
    ax = fig.add_subplot()
    t3 = {c: hz for c, hz, _ in paper_tables()["table3_atr_frequencies"]["omega72"]}
    t4 = paper_tables()["table4_closed_loop_damping_ratio"]["modes"]
    pf = [t3[c] for c, _ in t4 if c in t3]
    pz = [z for c, z in t4 if c in t3]
    ax.plot(pf, pz, "D", mfc="none", color="0.5", ms=7, label="paper Table 4 (closed loop)")

    def num(r: Mapping[str, object], k: str) -> float:
        v = r.get(k)
        return float(v) if isinstance(v, (int, float)) else float("nan")

    placed: list[tuple[float, float]] = []
    for r in sorted(rows, key=lambda r: num(r, "predicted_frequency_hz")):
        cls = str(r.get("class"))
        fp, zp = num(r, "predicted_frequency_hz"), num(r, "predicted_damping_ratio")
        if not np.isfinite(fp):
            fp = num(r, "open_predicted_frequency_hz")
            zp = num(r, "open_predicted_damping_ratio")
        if np.isfinite(fp):
            ax.plot(fp, zp, "s", mfc="none", color="C0", ms=9)
            # labels: stacked upwards where an earlier label sits close (log-log distance)
            level = sum(1 for f0, z0 in placed
                        if abs(np.log10(f0 / fp)) < 0.06 and abs(np.log10(z0 / zp)) < 0.15)
            placed.append((fp, zp))
            ax.annotate(cls, (fp, zp), textcoords="offset points",
                        xytext=(4, 6 + 9 * level), fontsize=7, color="C0")
        fd, zd = num(r, "design_frequency_hz"), num(r, "design_damping_ratio")
        if np.isfinite(fd):
            ax.plot(fd, zd, "+", color="C9", ms=11, mew=1.5)
        fi, zi, si = num(r, "frequency_hz"), num(r, "damping_ratio"), num(r, "damping_ratio_std")
        if np.isfinite(fi):
            ax.errorbar(fi, zi, yerr=2 * si if np.isfinite(si) else None, fmt="x", color="C3",
                        ms=8, capsize=3)
        fo, zo = num(r, "open_frequency_hz"), num(r, "open_damping_ratio")
        so = num(r, "open_damping_ratio_std")
        if np.isfinite(fo):
            ax.errorbar(fo, zo, yerr=2 * so if np.isfinite(so) else None, fmt="1", color="C4",
                        ms=9, capsize=3)
    ax.plot([], [], "s", mfc="none", color="C0", label="predicted: the loop that ran")
    ax.plot([], [], "+", color="C9", ms=11, mew=1.5, label="design, 13-mode eig(Ad−BdK)")
    ax.errorbar([], [], yerr=[], fmt="x", color="C3", label="identified closed loop ± 2σ")
    ax.errorbar([], [], yerr=[], fmt="1", color="C4", label="identified open loop ± 2σ")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(5, fmax_hz)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("damping ratio ζ")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(f"Damping per mode to {fmax_hz:g} Hz: predicted, design, identified, "
                 "paper (Table 4)")
    return fig


def stabilization_figure(res: Identification, y: np.ndarray | None = None,
                         fmax_hz: float | None = None) -> Figure:
    """Model order vs frequency, pole status markers, selected modes, output PSD behind."""
    fig = Figure(figsize=(12, 6.5), layout="constrained")
    ax = fig.add_subplot()
    fmax = fmax_hz if fmax_hz is not None else 0.5 / res.dt
    styles = {0: ("0.75", "."), STABLE_FREQUENCY: ("C1", "."),
              STABLE_FREQUENCY_DAMPING: ("C0", "+"), STABLE: ("C3", "x")}
    names = {0: "new", STABLE_FREQUENCY: "stable f", STABLE_FREQUENCY_DAMPING: "stable f, ζ",
             STABLE: "stable f, ζ, MAC"}
    for code, (col, mk) in styles.items():
        fs, os_ = [], []
        for s, st in zip(res.diagram.sets, res.diagram.status, strict=True):
            sel = (st == code) & (s.frequency_hz < fmax)
            fs.extend(s.frequency_hz[sel])
            os_.extend([s.order] * int(sel.sum()))
        ax.plot(fs, os_, mk, color=col, ms=4 if mk == "." else 5, label=names[code],
                linestyle="none")
    for m in res.modes:
        if m.frequency_hz < fmax:
            ax.axvline(m.frequency_hz, color="C3", lw=0.6, alpha=0.5)
            ax.text(m.frequency_hz, 1.0, f" {m.label or '?'}", rotation=90, va="top",
                    fontsize=7, transform=ax.get_xaxis_transform())
    if y is not None and y.shape[0] > 256:
        from scipy.signal import welch

        f, pxx = welch(y - y.mean(axis=0), fs=1.0 / res.dt, nperseg=min(4096, y.shape[0]),
                       axis=0)
        bx = ax.twinx()
        sel = f < fmax
        bx.semilogy(f[sel], pxx[sel].mean(axis=1), color="0.3", lw=0.7, alpha=0.6)
        bx.set_ylabel("mean output PSD [V²/Hz]")
    ax.set_xlim(0, fmax)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("model order")
    ax.legend(fontsize=8, loc="lower right")
    crit = res.diagram.criteria.describe()
    cut = crit.find("; physical mode")
    ax.set_title(f"Stabilization diagram ({res.method}, {res.duration_s:g} s)\n"
                 f"{crit[:cut]}\n{crit[cut + 2:]}", fontsize=8)
    return fig


def controllability_figure(ctrl: Controllability, ctrl0: Controllability | None = None,
                           show: Sequence[str] = ("bf1", "bc1", "bf2")) -> Figure:
    """PBH controllability per mode and per actuator station (cf. Fig. 8)."""
    fig = Figure(figsize=(12, 5), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    x = np.arange(len(ctrl.classes))
    width = 0.4 if ctrl0 is not None else 0.8
    ax.bar(x, ctrl.measure, width, label="nominal speed", color="C0")
    if ctrl0 is not None:
        m0 = dict(zip(ctrl0.classes, ctrl0.measure, strict=True))
        ax.bar(x + width, [m0.get(c, np.nan) for c in ctrl.classes], width, label="0 rad/s",
               color="C1")
    ax.set_xticks(x + (width / 2 if ctrl0 is not None else 0), ctrl.classes, rotation=60)
    ax.set_yscale("log")
    ax.set_ylabel("modal amplitude at full voltage [√J]")
    ax.set_title("(a) controllability per mode (PBH)")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.legend(fontsize=8)
    st = np.arange(1, ctrl.per_station.shape[1] + 1)
    for j, c in enumerate(show):
        col = f"C{j}"
        if c in ctrl.classes:
            bx.plot(st, ctrl.per_station[ctrl.classes.index(c)], "o-", color=col,
                    label=f"{c} (nominal)")
        if ctrl0 is not None and c in ctrl0.classes:
            bx.plot(st, ctrl0.per_station[ctrl0.classes.index(c)], "o--", alpha=0.6,
                    color=col, label=f"{c} (0 rad/s)")
    bx.set_xlabel("actuator station (root → tip)")
    bx.set_ylabel("per-station measure [√J]")
    bx.set_yscale("log")
    bx.set_title("(b) controllability per station")
    bx.grid(alpha=0.3, which="both")
    bx.legend(fontsize=8)
    fig.suptitle("Controllability of the blade (cf. paper Fig. 8)")
    return fig


def steady_state_figure(plant: Plant) -> Figure:
    """Steady F, M, V, Ω along the span and the displacement u (cf. Fig. 5)."""
    st = plant.steady
    s = plant.disc.s
    nodal = st.nodal
    fig = Figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(2, 3)
    for ax, (sym, unit, off) in zip(axes.ravel()[:4], _GROUPS, strict=True):
        for c in range(3):
            ax.plot(s, nodal[:, off + c], "o-", ms=3, label=f"{sym}{_COMP[c]}")
        ax.set_xlabel("span s [m]")
        ax.set_ylabel(f"{sym} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    line = st.reference_line()
    ax = axes[1, 1]
    for c in range(3):
        ax.plot(s, line.displacement[:, c] * 1e3, "o-", ms=3, label=f"u{_COMP[c]}")
    ax.set_xlabel("span s [m]")
    ax.set_ylabel("u [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    axes[1, 2].set_axis_off()
    om = np.linalg.norm(plant.omega)
    axes[1, 2].text(0.0, 0.6, f"{plant.blade.name}\n|ω| = {om:g} rad/s\n"
                    f"{plant.disc.n_elements} elements\nB frame (F, M, V, Ω), b frame (u)",
                    fontsize=10, va="top")
    fig.suptitle(f"Steady state at ω = {om:g} rad/s (cf. paper Fig. 5)")
    return fig


def _mode_line(plant: Plant, i: int, scale: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady and deformed reference line (positions (N+1, 3)) for mode i, and the deformed
    chord direction C ᵀ b2 at the nodes (N+1, 3) (shows torsion)."""
    disc = plant.disc
    st = plant.steady.elements
    vec = plant.modes.vectors[:, i]
    xn = nodal_values(disc, vec, np.zeros(6), np.zeros(6))
    bar = 0.5 * (xn[1:] + xn[:-1])
    strain = np.einsum("nij,nj->ni", disc.flexibility, bar[:, 0:6])  # complex (N, 6)
    phase = np.exp(-0.5j * np.angle(np.sum(strain**2)))
    ds = (strain * phase).real
    gam0, kap0 = np.asarray(st.gamma), np.asarray(st.kappa)
    base = reference_line(disc.s, disc.dl, gam0, kap0).position
    unit = reference_line(disc.s, disc.dl, gam0 + ds[:, :3], kap0 + ds[:, 3:]).position - base
    big = float(np.max(np.linalg.norm(unit, axis=1)))
    amp = scale * plant.blade.span / big if big > 0 else 0.0
    line = reference_line(disc.s, disc.dl, gam0 + amp * ds[:, :3], kap0 + amp * ds[:, 3:])
    chord = np.einsum("nji,j->ni", line.rotation, np.array([0.0, 1.0, 0.0]))
    return base, line.position, chord


def mode_shapes_figure(plant: Plant, labels: Sequence[str] = ("bf1", "bc1", "bf2", "tors1",
                                                               "bf3", "bc2"),
                       scale: float = 0.15) -> Figure:
    """Mode shapes as 3-D deformed reference lines (cf. Fig. 6); tip deflection = scale·L.

    The deformed line integrates Eqs. (4)-(5) with the steady strains plus the mode's
    strain perturbation (real part at the phase of largest strain), scaled for visibility;
    blue marks show the deformed chord direction (C ᵀ b2) at each node, so torsion shows.
    """
    labs = [c for c in labels if c in plant.modes.classes]
    cols = 3
    rows = max(1, int(np.ceil(len(labs) / cols)))
    fig = Figure(figsize=(14, 4.6 * rows), layout="constrained")
    for k, lab in enumerate(labs):
        i = plant.modes.index_of(lab)
        base, dfm, chord = _mode_line(plant, i, scale)
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        ax.set_box_aspect(None, zoom=0.82)  # room for the z label inside the subplot
        ax.plot(base[:, 0], base[:, 1], base[:, 2], "k--", lw=1, label="steady")
        ax.plot(dfm[:, 0], dfm[:, 1], dfm[:, 2], "o-", color="C3", ms=3, lw=1.5, label="mode")
        for p, q in zip(base, dfm, strict=True):
            ax.plot([p[0], q[0]], [p[1], q[1]], [p[2], q[2]], color="0.7", lw=0.5)
        half = 0.06 * plant.blade.span  # chord marks (exaggerated length) show the twist
        for q, c in zip(dfm, chord, strict=True):
            a, b = q - half * c, q + half * c
            ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], color="C0", lw=1.0)
        lim = 0.3 * plant.blade.span
        ax.set_ylim(-lim, lim)
        ax.set_zlim(-lim, lim)
        ax.set_xlabel("b1 [m]")
        ax.set_ylabel("b2 (chord) [m]")
        ax.set_zlabel("b3 (flap) [m]")
        ax.set_title(f"{lab}: {plant.modes.frequency_hz[i]:.1f} Hz", fontsize=10)
        if k == 0:
            ax.legend(fontsize=7)
    fig.suptitle("Mode shapes: deformed reference lines (cf. paper Fig. 6), exaggerated")
    return fig


def campbell_diagram(c: Campbell, nominal_omega: float, blades: int = 4,
                     max_rev: int = 8) -> Figure:
    """Campbell (fan) diagram: tracked frequencies vs rotor speed, per-rev lines.

    The (N−1), N and (N+1)/rev lines of an N-bladed rotor (the harmonics a rotor's hub
    passes into the fixed frame) are highlighted; the nominal speed is marked.
    """
    fig = Figure(figsize=(10, 7), layout="constrained")
    ax = fig.add_subplot()
    om = c.omega
    hz = om / (2 * np.pi)
    top = float(np.nanmax(c.frequency_hz)) * 1.05
    hot = {blades - 1, blades, blades + 1}
    for n in range(1, max_rev + 1):
        style = {"color": "C3", "lw": 1.4} if n in hot else {"color": "0.7", "lw": 0.7}
        ax.plot(om, n * hz, "--", **style)  # type: ignore[arg-type]
        x_end = min(om[-1], top / n * 2 * np.pi) if n else om[-1]
        ax.text(x_end, min(n * x_end / (2 * np.pi), top), f"{n}/rev", fontsize=8,
                color=style["color"], ha="right", va="bottom")
    for j, lab in enumerate(c.labels):
        was = c.first_labels[j] if j < len(c.first_labels) else lab
        text = lab if was == lab else f"{lab} ({was} at {om[0]:g} rad/s)"
        ax.plot(om, c.frequency_hz[:, j], "o-", ms=3, label=text)
    ax.axvline(nominal_omega, color="k", lw=1)
    ax.text(nominal_omega, top * 0.98, " nominal", ha="right", va="top", rotation=90)
    ax.set_xlim(om[0], om[-1] * 1.02)
    ax.set_ylim(0, top)
    ax.set_xlabel("rotor speed Ω [rad/s]")
    ax.set_ylabel("natural frequency [Hz]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    ax.set_title(f"Campbell diagram, {blades} blades: {blades - 1}, {blades}, "
                 f"{blades + 1}/rev highlighted; modes tracked by MAC")
    return fig

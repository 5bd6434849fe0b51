"""The report's figures. Each function takes results and returns a matplotlib Figure; the
caller writes the files (``fig.savefig(path)``). Figures are built without pyplot (no global
state, no display needed; PNG through the Agg canvas).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from blade_model.control import Controllability
from blade_model.fe import nodal_values
from blade_model.kinematics import reference_line
from blade_model.plant import Plant
from blade_model.validation import paper_tables

from .identify import Identification
from .predict import Campbell, Predictions
from .recording import RunData
from .stabilization import STABLE, STABLE_FREQUENCY, STABLE_FREQUENCY_DAMPING

__all__ = [
    "campbell_diagram",
    "controllability_figure",
    "damping_figure",
    "mode_shapes_figure",
    "pole_map",
    "stabilization_figure",
    "steady_state_figure",
    "time_histories",
]

_GROUPS = (("F", "N", 0), ("M", "N m", 3), ("V", "m/s", 6), ("Ω", "rad/s", 9))
_COMP = ("1", "2", "3")


def time_histories(open_run: RunData | None, closed_run: RunData, node: int = 6,
                   seconds: float = 1.0, shown: str = "") -> Figure:
    """Node perturbations F, M, V, Ω over the first ``seconds``, open vs closed (Fig. 10);
    ``shown`` says which plant and run the figure shows."""
    runs = [(r, t) for r, t in ((open_run, "open loop"), (closed_run, "closed loop"))
            if r is not None and r.node_states is not None]
    fig = Figure(figsize=(11, 9), layout="constrained")
    if not runs:
        ax = fig.add_subplot()
        ax.text(0.5, 0.5, "no node states recorded (plant_state topic)", ha="center")
        ax.set_axis_off()
        return fig
    axes = fig.subplots(4, len(runs), sharex=True, squeeze=False)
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
            if col == 0:
                ax.legend(loc="upper right", fontsize=7, ncol=3)
            if row == 0:
                ax.set_title(f"{title}: node {run.nodes[j] if run.nodes else node}")
        axes[-1, col].set_xlabel("time [s]")
    for row in range(4):  # same scale open/closed
        lims = [axes[row, c].get_ylim() for c in range(len(runs))]
        lo, hi = min(x[0] for x in lims), max(x[1] for x in lims)
        for c in range(len(runs)):
            axes[row, c].set_ylim(lo, hi)
    fig.suptitle(f"Noise response at the blade centre (cf. paper Fig. 10){': ' if shown else ''}"
                 f"{shown}")
    return fig


def pole_map(pred: Predictions, identified: Mapping[str, Identification],
             fmax_hz: float = 300.0) -> Figure:
    """Poles in the s-plane: open/closed-loop predictions, estimator, identified (Figs. 7, 9).

    Left: the full map (Re s vs Im s, rad/s); right: damping ratio vs frequency, which
    separates the lightly damped poles the left panel crowds onto the imaginary axis.
    """
    fig = Figure(figsize=(12, 6), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    wmax = 2 * np.pi * fmax_hz

    def put(s: np.ndarray, style: dict[str, object], label: str) -> None:
        s = s[(s.imag > 0) & (np.abs(s) < wmax)]
        if s.size:
            ax.plot(s.real, s.imag, linestyle="none", label=label, **style)
            bx.plot(np.abs(s) / (2 * np.pi), -s.real / np.abs(s), linestyle="none", **style)

    wn = 2 * np.pi * pred.open_frequency_hz
    zo = pred.open_damping_ratio
    put(-zo * wn + 1j * wn * np.sqrt(1 - zo**2), {"marker": "o", "mfc": "none", "color": "0.4"},
        f"open loop (ζs = {pred.structural_damping:g})")
    if pred.aliases:
        fa = 2 * np.pi * np.array([a[2] for a in pred.aliases])
        za = np.array([a[3] for a in pred.aliases])
        put(-za * fa + 1j * fa * np.sqrt(np.clip(1 - za**2, 0, 1)),
            {"marker": "d", "mfc": "none", "color": "0.6", "ms": 6},
            "open loop, modes above Nyquist as sampled (aliases)")
    wc = 2 * np.pi * pred.closed_frequency_hz
    zc = pred.closed_damping_ratio
    put(-zc * wc + 1j * wc * np.sqrt(1 - zc**2), {"marker": "s", "mfc": "none", "color": "C0",
                                                  "ms": 8}, "closed loop, design eig(A−BK)")
    if pred.full_closed_poles is not None:
        put(pred.full_closed_poles, {"marker": ".", "color": "C0", "ms": 4},
            "closed loop, full plant + estimator")
    put(pred.estimator_poles, {"marker": "^", "mfc": "none", "color": "C2"},
        "estimator eig((I−MC)A)")
    colors = {"closed io": "C3", "closed output-only": "C1", "open io": "C4",
              "open output-only": "C5"}
    for name, res in identified.items():
        if not res.modes:
            continue
        f = np.array([m.frequency_hz for m in res.modes])
        z = np.array([m.damping_ratio for m in res.modes])
        w = 2 * np.pi * f
        put(-z * w + 1j * w * np.sqrt(np.clip(1 - z**2, 0, 1)),
            {"marker": "x", "color": colors.get(name, "k"), "ms": 7}, f"identified: {name}")
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.set_title("pole map")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    bx.set_xlabel("frequency [Hz]")
    bx.set_ylabel("damping ratio ζ")
    bx.set_yscale("log")
    bx.set_ylim(1e-3, 1.0)
    bx.set_title("same poles: ζ vs frequency")
    bx.grid(alpha=0.3, which="both")
    fig.suptitle("Poles: predicted open/closed loop, estimator, identified (cf. Figs. 7, 9)")
    return fig


def damping_figure(rows: Sequence[Mapping[str, object]]) -> Figure:
    """ζ vs frequency per mode class: design prediction, identified ± σ, paper's Table 4.

    ``rows`` are the report's mode rows (keys: class, predicted_frequency_hz,
    predicted_damping_ratio, frequency_hz, damping_ratio, damping_ratio_std, method, and
    optionally open_frequency_hz, open_damping_ratio, open_damping_ratio_std).
    """
    fig = Figure(figsize=(10, 6), layout="constrained")
    ax = fig.add_subplot()
    t3 = {c: hz for c, hz, _ in paper_tables()["table3_atr_frequencies"]["omega72"]}
    t4 = paper_tables()["table4_closed_loop_damping_ratio"]["modes"]
    pf = [t3[c] for c, _ in t4 if c in t3]
    pz = [z for c, z in t4 if c in t3]
    ax.plot(pf, pz, "D", mfc="none", color="0.5", label="paper Table 4 (closed loop)")

    def num(r: Mapping[str, object], k: str) -> float:
        v = r.get(k)
        return float(v) if isinstance(v, (int, float)) else float("nan")

    for r in rows:
        cls = str(r.get("class"))
        fp, zp = num(r, "predicted_frequency_hz"), num(r, "predicted_damping_ratio")
        if np.isfinite(fp):
            ax.plot(fp, zp, "s", mfc="none", color="C0", ms=9)
            ax.annotate(cls, (fp, zp), textcoords="offset points", xytext=(4, 6), fontsize=8)
        fi, zi, si = num(r, "frequency_hz"), num(r, "damping_ratio"), num(r, "damping_ratio_std")
        if np.isfinite(fi):
            ax.errorbar(fi, zi, yerr=2 * si if np.isfinite(si) else None, fmt="x", color="C3",
                        ms=8, capsize=3)
        fo, zo = num(r, "open_frequency_hz"), num(r, "open_damping_ratio")
        so = num(r, "open_damping_ratio_std")
        if np.isfinite(fo):
            ax.errorbar(fo, zo, yerr=2 * so if np.isfinite(so) else None, fmt="+", color="C4",
                        ms=8, capsize=3)
    ax.plot([], [], "s", mfc="none", color="C0", label="design prediction eig(Ad−BdK)")
    ax.errorbar([], [], yerr=[], fmt="x", color="C3", label="identified closed loop ± 2σ")
    ax.errorbar([], [], yerr=[], fmt="+", color="C4", label="identified open loop ± 2σ")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("damping ratio ζ")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Damping per mode: predicted, identified, paper (Table 4)")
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
    fig = Figure(figsize=(13, 4.3 * rows), layout="constrained")
    for k, lab in enumerate(labs):
        i = plant.modes.index_of(lab)
        base, dfm, chord = _mode_line(plant, i, scale)
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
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

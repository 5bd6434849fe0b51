"""Monte-Carlo bench of the modal identification: bias, RMS error and ±2σ coverage per mode.

For ``--seeds`` seeds (default 20, seeds 1000 + k, disjoint from the held-out acceptance
seeds 101, 202, 303) the direct-call loop (:func:`blade_model.closed_loop.run_direct`, ATR,
linear plant, ζs = 0.008 design, the analysis tests' noise: white w 0.01 on f2, f3, m1,
10 V/s command noise, 1 mV sensor noise) runs ``--duration`` seconds closed loop (or open
loop with ``--open-loop``). Each record is identified

- **output-only** from the sensor voltages alone (reference-based SSI-COV per band with the
  delete-one-segment jackknife, :func:`blade_analysis.identify.identify_output_only`), and
- unless ``--no-io``: **IO, disturbance-based simulation check** (CVA w → us with the simulated
  disturbance w, which no rig measures; :func:`blade_analysis.identify.identify_io`),

the modes are labelled by MAC against the predicted shapes (as the report does), and each
design mode is compared with its truth: the closed-loop pole of the compensator around the
full-order plant nearest the design's closed-loop pole (open loop: the plant mode at ζs).

Printed per mode and method: found (seeds), bias and RMS of Δf/f and Δζ/ζ (%), median
σ_ζ/ζ (%), and coverage: the fraction of the found seeds whose ±2σ interval contains the
true f resp. ζ. Then medians over the modes.

    python bench/bench_identification_mc.py [--seeds 20] [--duration 60] [--open-loop] [--no-io]

Timing on the shared 2-core machine (one BLAS thread, another job running on the other
core): the default run (20 seeds × 60 s, closed loop, with IO) took 7.5 min — simulation
188 s, output-only 83 s, IO 177 s; ``--open-loop`` about the same.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np

from blade_analysis.identify import Identification, identify_io, identify_output_only
from blade_analysis.predict import Predictions, predictions
from blade_analysis.stabilization import IdentifiedMode, label_modes
from blade_model.blade import load_blade
from blade_model.closed_loop import NoiseSpec, run_direct
from blade_model.control import Design, DesignParameters, design
from blade_model.plant import Plant, build_plant

#: The analysis tests' disturbance (tests/analysis/conftest.py NOISE).
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


def truth(pred: Predictions, open_loop: bool) -> dict[str, tuple[float, float]]:
    """True (f Hz, ζ) of each design mode of a run (module docstring)."""
    out = {}
    for c in pred.closed_classes:
        if open_loop:
            out[c] = (pred.open_of(c)[0], pred.structural_damping)
            continue
        cl = pred.closed_of(c)
        assert cl is not None
        near = pred.full_closed_near(cl[0], 0.01)
        out[c] = near if near is not None else cl
    return out


def labelled(res: Identification, pred: Predictions) -> dict[str, IdentifiedMode]:
    """The identified modes by class (MAC labelling as in the report)."""
    ms = label_modes(res.modes, pred.open_frequency_hz, pred.shapes, pred.classes,
                     exclude=[pred.alias_near(m.frequency_hz, m.damping_ratio) is not None
                              for m in res.modes])
    return {m.label: m for m in ms if m.label is not None}


def errors(found: dict[str, IdentifiedMode], tr: dict[str, tuple[float, float]]
           ) -> dict[str, tuple[float, ...]]:
    """Per class: (Δf/f, Δζ/ζ, σ_f/f, σ_ζ/ζ, f covered, ζ covered) of the found modes."""
    out: dict[str, tuple[float, ...]] = {}
    for c, (f, z) in tr.items():
        m = found.get(c)
        if m is None:
            continue
        cf = abs(m.frequency_hz - f) <= 2 * m.frequency_std_hz
        cz = abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std
        out[c] = (m.frequency_hz / f - 1, m.damping_ratio / z - 1, m.frequency_std_hz / f,
                  m.damping_ratio_std / z, float(cf), float(cz))
    return out


def table(name: str, rows: dict[str, list[tuple[float, ...]]], classes: tuple[str, ...],
          n: int) -> None:
    """Print the per-mode table of one method and the medians over modes."""
    print(f"\n{name}")
    print(f"{'mode':6s} {'found':>5s} {'bias f%':>8s} {'rms f%':>7s} {'bias ζ%':>8s} "
          f"{'rms ζ%':>7s} {'σζ/ζ%':>6s} {'cov f':>6s} {'cov ζ':>6s}")
    med: list[list[float]] = [[] for _ in range(7)]
    for c in classes:
        r = rows.get(c, [])
        if not r:
            print(f"{c:6s} {0:>2d}/{n:<2d}")
            continue
        a = np.asarray(r)
        vals = [100 * a[:, 0].mean(), 100 * np.sqrt((a[:, 0] ** 2).mean()),
                100 * a[:, 1].mean(), 100 * np.sqrt((a[:, 1] ** 2).mean()),
                100 * np.nanmedian(a[:, 3]), np.nanmean(a[:, 4]), np.nanmean(a[:, 5])]
        for k, v in enumerate(vals):
            med[k].append(float(v))
        print(f"{c:6s} {len(r):>2d}/{n:<2d} {vals[0]:+8.3f} {vals[1]:7.3f} {vals[2]:+8.2f} "
              f"{vals[3]:7.2f} {vals[4]:6.1f} {vals[5]:6.2f} {vals[6]:6.2f}")
    found = sum(len(rows.get(c, [])) for c in classes)
    print(f"median over modes: bias f {np.median(med[0]):+.3f} %, RMS f {np.median(med[1]):.3f}"
          f" %, bias ζ {np.median(med[2]):+.2f} %, RMS ζ {np.median(med[3]):.2f} %, "
          f"coverage f {np.median(med[5]):.2f}, ζ {np.median(med[6]):.2f}; found "
          f"{found}/{n * len(classes)} (mode, seed) pairs" if med[0] else "nothing found")


def run(plant: Plant, des: Design, pred: Predictions, seeds: list[int], duration: float,
        open_loop: bool, io: bool) -> None:
    """Simulate, identify and tabulate (module docstring)."""
    tr = truth(pred, open_loop)
    rows: dict[str, dict[str, list[tuple[float, ...]]]] = {"oo": {}, "io": {}}
    t_sim = t_oo = t_io = 0.0
    for k, seed in enumerate(seeds):
        t0 = time.perf_counter()
        res = run_direct(plant, des, round(duration / des.params.dt), seed,
                         open_loop=open_loop, noise=NOISE)
        t1 = time.perf_counter()
        oo = identify_output_only(res.us, des.params.dt)
        t2 = time.perf_counter()
        t_sim, t_oo = t_sim + t1 - t0, t_oo + t2 - t1
        per = {"oo": errors(labelled(oo, pred), tr)}
        if io:
            per["io"] = errors(labelled(identify_io(res.us, res.w, des.params.dt), pred), tr)
            t_io += time.perf_counter() - t2
        for meth, e in per.items():
            for c, v in e.items():
                rows[meth].setdefault(c, []).append(v)
        print(f"seed {seed} ({k + 1}/{len(seeds)}): output-only found {len(per['oo'])} of "
              f"{len(tr)} design modes" + (f", IO {len(per['io'])}" if io else ""), flush=True)
    loop = "open loop (ζ = ζs)" if open_loop else "closed loop"
    print(f"\n{len(seeds)} seeds × {duration:g} s, {loop}; truth: "
          + ", ".join(f"{c} {f:.2f} Hz ζ {z:.4f}" for c, (f, z) in tr.items()))
    table("output-only (sensor voltages only): SSI-COV with references, jackknife σ",
          rows["oo"], pred.closed_classes, len(seeds))
    if io:
        table("IO, disturbance-based simulation check (w → us, CVA, segment σ)", rows["io"],
              pred.closed_classes, len(seeds))
    print(f"\ntime: simulation {t_sim:.0f} s, output-only {t_oo:.0f} s"
          + (f", IO {t_io:.0f} s" if io else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    ap.add_argument("--first-seed", type=int, default=1000, help="first seed (default 1000)")
    ap.add_argument("--duration", type=float, default=60.0, help="record length (s)")
    ap.add_argument("--open-loop", action="store_true", help="open loop instead of closed")
    ap.add_argument("--no-io", dest="io", action="store_false",
                    help="skip the disturbance-based IO check")
    args = ap.parse_args()
    t0 = time.perf_counter()
    plant = build_plant(load_blade("atr"))
    des = design(plant, DesignParameters(structural_damping=0.008))
    pred = predictions(plant, des)
    print(f"design and predictions: {time.perf_counter() - t0:.1f} s")
    run(plant, des, pred, list(range(args.first_seed, args.first_seed + args.seeds)),
        args.duration, args.open_loop, args.io)


if __name__ == "__main__":
    main()

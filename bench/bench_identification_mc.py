"""Monte-Carlo bench of the modal identification: bias, RMS error and ±2σ coverage per mode.

For ``--seeds`` seeds (default 20, seeds 1000 + k, disjoint from the held-out acceptance
seeds 707, 808, 909) the direct-call loop (:func:`blade_loop.direct.run_direct`, ATR,
linear plant, ζs = 0.008 design, the analysis tests' noise: white w 0.01 on f2, f3, m1,
10 V/s command noise, 1 mV sensor noise) runs ``--duration`` seconds closed loop (or open
loop with ``--open-loop``) twice per seed: ambient (no dither), and with the dither
``--dither`` (default ``350@8-320/0.4``, the acceptance test's; ``none`` skips it) added
to the commands as the LQR node adds it. The records are identified

- **dither** (the dithered record): IO from the recorded dither to the sensors, per band
  with the jackknife (:func:`blade_analysis.identify.identify_dither`);
- **output-only** (the ambient record) from the sensor voltages alone (SSI-COV per band on
  the spatially whitened channels with the delete-one-segment jackknife,
  :func:`blade_analysis.identify.identify_output_only`); with ``--legacy-output-only`` also
  the previous default on the same records (unwhitened, 8 references by pivoted QR, MAC
  0.95 between orders: :data:`LEGACY_OUTPUT_ONLY`);
- unless ``--no-io``: the **disturbance-based simulation check** on the ambient record (CVA
  w → us with the simulated disturbance w, which no rig measures;
  :func:`blade_analysis.identify.identify_io`);

the modes are paired with the poles of the loop that ran by frequency and MAC (S2MAC for
close modes) as the report pairs them (:func:`blade_analysis.predict.pair_modes`), and each
design mode is compared with its truth, that loop's physical pole
(:func:`blade_analysis.predict.loop_model`; open loop: the plant mode at ζs).

Printed per mode and method: found (seeds), bias and RMS of Δf/f and Δζ/ζ (%), median
σ_ζ/ζ (%), and coverage: the fraction of the found seeds whose ±2σ interval contains the
true f resp. ζ; then medians over the modes; then the dither's effect on the loads: median
over the seeds of the node-6 RMS of F and M, ambient and dithered, and their ratio.

    python bench/bench_identification_mc.py [--seeds 20] [--duration 60] [--open-loop]
        [--dither 350@8-320/0.4|none] [--no-io] [--legacy-output-only]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import time

import numpy as np

from blade_analysis.identify import (
    Identification,
    Settings,
    identify_dither,
    identify_io,
    identify_output_only,
)
from blade_analysis.predict import LoopModel, loop_model, paired_by_class, predictions
from blade_analysis.stabilization import IdentifiedMode, StabilityCriteria
from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.control import Design, DesignParameters, design
from blade_model.dither import DitherSpec, parse_dither
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant, build_plant

#: The analysis tests' disturbance (tests/analysis/conftest.py NOISE).
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)

#: The output-only settings before the spatial whitening (the baseline of
#: ``--legacy-output-only``).
LEGACY_OUTPUT_ONLY = Settings(ssi_whiten=False, ssi_refs=8, ssi_criteria=StabilityCriteria(
    damping_tol=0.15, mac_min=0.95, min_share=0.3))


def truth(loop: LoopModel, classes: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """True (f Hz, ζ) of each design mode of a run: the physical pole of the loop that ran."""
    return {c: (loop.physical[c].frequency_hz, loop.physical[c].damping_ratio)
            for c in classes}


def labelled(res: Identification, loop: LoopModel) -> dict[str, IdentifiedMode]:
    """The identified modes by class (paired with the loop's poles as the report pairs)."""
    return paired_by_class(res.modes, loop)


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


def run(plant: Plant, des: Design, seeds: list[int], duration: float, open_loop: bool,
        io: bool, dither: DitherSpec | None, legacy: bool = False) -> None:
    """Simulate, identify and tabulate (module docstring)."""
    classes = predictions(plant, des).closed_classes
    loop = loop_model(plant, None if open_loop else des, "linear",
                      des.params.structural_damping, des.params.dt, des.params.modes,
                      des.filter)
    tr = truth(loop, classes)
    rows: dict[str, dict[str, list[tuple[float, ...]]]] = {"dither": {}, "oo": {}, "io": {},
                                                           "legacy": {}}
    loads: dict[str, list[np.ndarray]] = {"ambient": [], "dithered": []}
    t = {"simulation": 0.0, "dither": 0.0, "output-only": 0.0, "IO check": 0.0}
    steps = round(duration / des.params.dt)
    for k, seed in enumerate(seeds):
        t0 = time.perf_counter()
        res = run_direct(plant, des, steps, seed, open_loop=open_loop, noise=NOISE)
        t1 = time.perf_counter()
        per = {"oo": errors(labelled(identify_output_only(res.us, des.params.dt), loop), tr)}
        t2 = time.perf_counter()
        t["simulation"] += t1 - t0
        t["output-only"] += t2 - t1
        if legacy:
            per["legacy"] = errors(labelled(identify_output_only(
                res.us, des.params.dt, LEGACY_OUTPUT_ONLY), loop), tr)
        rms = res.rms_node()
        loads["ambient"].append(np.concatenate([rms["F"], rms["M"]]))
        if io:
            per["io"] = errors(labelled(identify_io(res.us, res.w, des.params.dt), loop), tr)
            t["IO check"] += time.perf_counter() - t2
        if dither is not None:
            t3 = time.perf_counter()
            dr = run_direct(plant, des, steps, seed, open_loop=open_loop, noise=NOISE,
                            dither=dataclasses.replace(dither, seed=seed))
            t4 = time.perf_counter()
            assert dr.dither is not None
            per["dither"] = errors(labelled(identify_dither(dr.us, dr.dither,
                                                            des.params.dt), loop), tr)
            t["simulation"] += t4 - t3
            t["dither"] += time.perf_counter() - t4
            rms = dr.rms_node()
            loads["dithered"].append(np.concatenate([rms["F"], rms["M"]]))
            if dr.clamp_count:
                print(f"seed {seed}: the dithered run clamped {dr.clamp_count} channel-steps")
        for meth, e in per.items():
            for c, v in e.items():
                rows[meth].setdefault(c, []).append(v)
        print(f"seed {seed} ({k + 1}/{len(seeds)}): found "
              + ", ".join(f"{m} {len(e)}" for m, e in per.items()) + f" of {len(tr)}",
              flush=True)
    name = "open loop (ζ = ζs)" if open_loop else "closed loop"
    print(f"\n{len(seeds)} seeds × {duration:g} s, {name}; truth (the loop that ran): "
          + ", ".join(f"{c} {f:.2f} Hz ζ {z:.4f}" for c, (f, z) in tr.items()))
    if dither is not None:
        table(f"dither (IO from the recorded dither, {dither.describe()}; jackknife σ)",
              rows["dither"], classes, len(seeds))
    table("output-only (ambient, sensor voltages only): SSI-COV on whitened channels, "
          "jackknife σ", rows["oo"], classes, len(seeds))
    if legacy:
        table("output-only, previous default (unwhitened, 8 pivoted-QR references, MAC 0.95)",
              rows["legacy"], classes, len(seeds))
    if io:
        table("IO, disturbance-based simulation check (ambient, w → us, CVA, segment σ)",
              rows["io"], classes, len(seeds))
    if dither is not None:
        amb, dit = np.median(loads["ambient"], axis=0), np.median(loads["dithered"], axis=0)
        print("\nthe dither's effect on the loads, node 6 RMS (median over seeds), ambient → "
              "dithered (ratio):")
        for i, q in enumerate(("F1", "F2", "F3", "M1", "M2", "M3")):
            print(f"  {q}: {amb[i]:.4g} → {dit[i]:.4g} ({dit[i] / amb[i]:.1f}×)")
    print("\ntime: " + ", ".join(f"{k} {v:.0f} s" for k, v in t.items() if v))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    ap.add_argument("--first-seed", type=int, default=1000, help="first seed (default 1000)")
    ap.add_argument("--duration", type=float, default=60.0, help="record length (s)")
    ap.add_argument("--open-loop", action="store_true", help="open loop instead of closed")
    ap.add_argument("--no-io", dest="io", action="store_false",
                    help="skip the disturbance-based IO check")
    ap.add_argument("--dither", default="350@8-320/0.4",
                    help="dither AMP@LO-HI/TILT of the dithered runs, or none")
    ap.add_argument("--legacy-output-only", action="store_true",
                    help="also the previous output-only default on the same ambient records")
    args = ap.parse_args()
    t0 = time.perf_counter()
    plant = build_plant(load_blade("atr"))
    des = design(plant, DesignParameters(structural_damping=0.008))
    print(f"design: {time.perf_counter() - t0:.1f} s")
    dither = None if args.dither == "none" else parse_dither(args.dither)
    run(plant, des, list(range(args.first_seed, args.first_seed + args.seeds)),
        args.duration, args.open_loop, args.io, dither, args.legacy_output_only)


if __name__ == "__main__":
    main()

"""Monte-Carlo bench of the modal identification: bias, RMS error and ±2σ coverage per mode.

A thin call of the study preset ``identification-mc`` (``blade study identification-mc``;
:mod:`blade_study`): for ``--seeds`` seeds (default 20, seeds 1000 + k, disjoint from the
held-out acceptance seeds 707, 808, 909) the direct-call loop (ATR, linear plant, ζs = 0.008
design, the analysis tests' noise: white w 0.01 on f2, f3, m1, 10 V/s command noise, 1 mV
sensor noise) runs ``--duration`` seconds closed loop (or open loop with ``--open-loop``)
twice per seed, two cases of the study: ambient (no dither), and with the dither
``--dither`` (default ``350@8-320/0.4``, the acceptance test's; ``none`` skips it) added to
the commands as the LQR node adds it. The records are identified

- **dither** (the dithered record): IO from the recorded dither to the sensors, per band
  with the jackknife (:func:`blade_analysis.identify.identify_dither`);
- **output-only** (the ambient record) from the sensor voltages alone (SSI-COV per band on
  the spatially whitened channels with the delete-one-segment jackknife,
  :func:`blade_analysis.identify.identify_output_only`); with ``--legacy-output-only`` also
  the previous default on the same records (unwhitened, 8 references by pivoted QR, MAC
  0.95 between orders: :func:`blade_study.task.legacy_output_only`);
- unless ``--no-io``: the **disturbance-based simulation check** on the ambient record (CVA
  w → us with the simulated disturbance w, which no rig measures;
  :func:`blade_analysis.identify.identify_io`);

the modes are paired with the poles of the loop that ran by frequency and MAC (S2MAC for
close modes) as the report pairs them (:func:`blade_analysis.predict.pair_modes`), and each
design mode is compared with its truth, that loop's physical pole
(:func:`blade_analysis.predict.loop_model`; open loop: the plant mode at ζs).

The cases run on Dask as every study does (a LocalCluster of one worker per core by
default; ``--workers``, ``--scheduler ADDRESS``, ``--serial``) into ``-o DIR`` (default a
fresh temporary folder): rerunning with the same ``-o`` resumes.

Printed per mode and method: found (seeds), bias and RMS of Δf/f and Δζ/ζ (%), median
σ_ζ/ζ (%), and coverage: the fraction of the found seeds whose ±2σ interval contains the
true f resp. ζ; then medians over the modes; then the dither's effect on the loads: median
over the seeds of the node-6 RMS of F and M, ambient and dithered, and their ratio.

    python bench/bench_identification_mc.py [--seeds 20] [--duration 60] [--open-loop]
        [--dither 350@8-320/0.4|none] [--no-io] [--legacy-output-only]
        [-o DIR] [--workers N | --scheduler ADDRESS | --serial]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import tempfile
import time
from typing import Any

import numpy as np

from blade_study.runner import run_study
from blade_study.spec import parse_spec, preset_data
from blade_study.store import read_rows
from blade_study.summary import IdentificationStats, identification_stats, ok_rows

QUANTITIES = ("F1", "F2", "F3", "M1", "M2", "M3")


def spec_data(args: argparse.Namespace) -> dict[str, Any]:
    """The preset's spec with the bench's options."""
    data = preset_data("identification-mc")
    data["axes"]["seed"] = list(range(args.first_seed, args.first_seed + args.seeds))
    data["axes"]["dither"] = ["none"] if args.dither == "none" else ["none", args.dither]
    data["fixed"]["duration"] = args.duration
    if args.open_loop:
        data["fixed"]["loop"] = "open"
    methods = ["dither", "output-only"] + (["io"] if args.io else [])
    data["identification"] = {"methods": methods + (["output-only-legacy"]
                                                    if args.legacy_output_only else [])}
    return data


def table(name: str, stats: list[IdentificationStats], n: int) -> None:
    """Print the per-mode table of one method and the medians over modes."""
    print(f"\n{name}")
    print(f"{'mode':6s} {'found':>5s} {'bias f%':>8s} {'rms f%':>7s} {'bias ζ%':>8s} "
          f"{'rms ζ%':>7s} {'σζ/ζ%':>6s} {'cov f':>6s} {'cov ζ':>6s}")
    med: list[list[float]] = [[] for _ in range(7)]
    for s in stats:
        if not s.found:
            print(f"{s.mode:6s} {0:>2d}/{n:<2d}")
            continue
        vals = [100 * s.bias_f, 100 * s.rms_f, 100 * s.bias_zeta, 100 * s.rms_zeta,
                100 * s.sigma_zeta, s.coverage_f, s.coverage_zeta]
        for k, v in enumerate(vals):
            med[k].append(v)
        print(f"{s.mode:6s} {s.found:>2d}/{n:<2d} {vals[0]:+8.3f} {vals[1]:7.3f} "
              f"{vals[2]:+8.2f} {vals[3]:7.2f} {vals[4]:6.1f} {vals[5]:6.2f} {vals[6]:6.2f}")
    found = sum(s.found for s in stats)
    print(f"median over modes: bias f {np.median(med[0]):+.3f} %, RMS f {np.median(med[1]):.3f}"
          f" %, bias ζ {np.median(med[2]):+.2f} %, RMS ζ {np.median(med[3]):.2f} %, "
          f"coverage f {np.median(med[5]):.2f}, ζ {np.median(med[6]):.2f}; found "
          f"{found}/{n * len(stats)} (mode, seed) pairs" if med[0] else "nothing found")


def report(rows: list[dict[str, Any]], args: argparse.Namespace) -> None:
    """Print the tables of the study's rows (module docstring)."""
    good = ok_rows(rows)
    for r in rows:
        if r["status"] != "ok":
            print(f"case {r['case']} (seed {r['seed']}, dither {r['dither']}) failed: "
                  f"{r['error']}")
    ambient = [r for r in good if r["dither"] == "none"]
    dithered = [r for r in good if r["dither"] != "none"]
    for r in dithered:
        if r.get("clamp_count"):
            print(f"seed {r['seed']}: the dithered run clamped {r['clamp_count']} channel-steps")
    first = good[0]
    modes = [k.split(".")[1] for k in first if k.startswith("cl.") and k.endswith(".zeta")
             and k != "cl.min_zeta"]
    name = "open loop (ζ = ζs)" if args.open_loop else "closed loop"
    print(f"\n{args.seeds} seeds × {args.duration:g} s, {name}; truth (the loop that ran): "
          + ", ".join(f"{c} {first[f'cl.{c}.f_hz']:.2f} Hz ζ {first[f'cl.{c}.zeta']:.4f}"
                      for c in modes))
    titles = {
        "dither": f"dither (IO from the recorded dither, {args.dither}; jackknife σ)",
        "output-only": "output-only (ambient, sensor voltages only): SSI-COV on whitened "
                       "channels, jackknife σ",
        "output-only-legacy": "output-only, previous default (unwhitened, 8 pivoted-QR "
                              "references, MAC 0.95)",
        "io": "IO, disturbance-based simulation check (ambient, w → us, CVA, segment σ)",
    }
    for method, title in titles.items():
        stats = identification_stats(rows, method)
        if any(s.records for s in stats):
            table(title, stats, len(dithered if method == "dither" else ambient))
    if ambient and dithered:
        amb = np.median([[r[f"rms.{q}"] for q in QUANTITIES] for r in ambient], axis=0)
        dit = np.median([[r[f"rms.{q}"] for q in QUANTITIES] for r in dithered], axis=0)
        print("\nthe dither's effect on the loads, node 6 RMS (median over seeds), ambient → "
              "dithered (ratio):")
        for i, q in enumerate(QUANTITIES):
            print(f"  {q}: {amb[i]:.4g} → {dit[i]:.4g} ({dit[i] / amb[i]:.1f}×)")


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
    ap.add_argument("-o", "--output", help="the study's folder (default: a new temporary one)")
    ap.add_argument("--workers", type=int, help="LocalCluster workers (default: one per core)")
    ap.add_argument("--scheduler", help="a running Dask scheduler's address")
    ap.add_argument("--serial", action="store_true", help="run the cases here, without Dask")
    args = ap.parse_args()
    out = args.output or tempfile.mkdtemp(prefix="bench-identification-mc-")
    spec = parse_spec(spec_data(args), "preset identification-mc (bench options)")
    t0 = time.perf_counter()
    outcome = run_study(spec, out, scheduler=args.scheduler, workers=args.workers,
                        serial=args.serial)
    wall = time.perf_counter() - t0
    rows = read_rows(outcome.path)
    report(rows, args)
    busy = sum(float(r["elapsed_s"]) for r in rows if r["status"] == "ok")
    print(f"\ntime: {wall:.0f} s on {outcome.where} ({outcome.computed} cases computed, "
          f"{busy:.0f} s in the cases); the table: {outcome.path}")


if __name__ == "__main__":
    main()

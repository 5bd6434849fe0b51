"""Control design timing for the ATR at 1 kHz (goal: the design, both Riccati
solutions, in under 2 s). Medians of repeated runs, one BLAS thread (as `blade` uses).

    python bench/bench_design.py [--repeats 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import time

from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design, spillover
from blade_model.plant import build_plant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    blade = load_blade("atr")
    times: dict[str, list[float]] = {"plant": [], "design (tuned)": [], "design (fixed q)": [],
                                     "spillover": []}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        plant = build_plant(blade)
        t1 = time.perf_counter()
        des = design(plant)
        t2 = time.perf_counter()
        fixed = DesignParameters(modal_weights=tuple(float(q) for q in des.q))
        design(plant, fixed)
        t3 = time.perf_counter()
        spillover(des, plant)
        t4 = time.perf_counter()
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            times[key].append(dt)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"ATR, 13 modes + 24 ua states, 1 kHz; medians of {args.repeats} runs")
    for k, v in med.items():
        print(f"  {k:<18} {v:7.3f} s")
    total = med["design (tuned)"]
    print(f"design incl. weight tuning, LQR and Kalman Riccati solutions: {total:.3f} s "
          f"-> goal < 2 s: {'PASS' if total < 2.0 else 'FAIL'}")


if __name__ == "__main__":
    main()

"""Core performance: steady state + linearization + eigen-analysis, and growth with N.

Goals: 12 elements at 72 rad/s with a full eigendecomposition < 0.1 s median;
200 elements with the first 20 modes < 2 s. Timings on shared machines are noisy, so the
script prints medians, and it runs the same measurement twice side by side: with OpenBLAS'
default thread count and with one thread (what `blade` and the nodes use, see
``blade_cli/__init__.py``), printing the ratio.

    python bench/bench_core.py [--blade NAME] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

SIZES = (12, 25, 50, 100, 200, 400)


def _time_once(blade_name: str, n: int, count: int | None, omega: float) -> list[float]:
    import numpy as np

    from blade_model.blade import load_blade
    from blade_model.fe import discretize
    from blade_model.linear import linearize
    from blade_model.modal import compute_modes
    from blade_model.steady import solve_steady

    blade = load_blade(blade_name)
    motion = blade.motion.replace(np.array([0.0, 0.0, omega]))
    t0 = time.perf_counter()
    ss = solve_steady(discretize(blade, n), motion)
    t1 = time.perf_counter()
    lin = linearize(ss)
    t2 = time.perf_counter()
    compute_modes(lin, count)
    t3 = time.perf_counter()
    return [t1 - t0, t2 - t1, t3 - t2, t3 - t0]


def _median(blade: str, n: int, count: int | None, omega: float, repeats: int) -> list[float]:
    runs = [_time_once(blade, n, count, omega) for _ in range(repeats)]
    return [statistics.median(r[i] for r in runs) for i in range(4)]


def child(blade: str, omega: float, repeats: int) -> dict[str, list[float]]:
    """All measurements in this process (called in a subprocess per thread setting)."""
    _time_once(blade, 12, None, omega)  # warm-up (imports, caches)
    out = {"full12": _median(blade, 12, None, omega, repeats)}
    for n in SIZES:
        out[str(n)] = _median(blade, n, 20, omega, repeats)
    return out


def main() -> None:
    from blade_model.blade import packaged_blades

    default = "atr" if "atr" in packaged_blades() else "table1"
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--blade", default=default)
    ap.add_argument("--omega", type=float, default=72.0, help="rotor speed about b3 (rad/s)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.blade, args.omega, args.repeats)))
        return
    results = {}
    for label, threads in (("default threads", None), ("1 thread", "1")):
        env = dict(os.environ)
        env.pop("OPENBLAS_NUM_THREADS", None)
        if threads:
            env["OPENBLAS_NUM_THREADS"] = threads
        cmd = [sys.executable, __file__, "--child", "--blade", args.blade, "--omega",
               str(args.omega), "--repeats", str(args.repeats)]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        results[label] = json.loads(out)
    print(f"blade {args.blade!r} at omega = {args.omega} rad/s; medians of {args.repeats} runs")
    for label, res in results.items():
        f12, s200 = res["full12"], res["200"]
        print(f"[{label}] N=12 full eigendecomposition: {f12[3] * 1e3:.1f} ms (steady "
              f"{f12[0] * 1e3:.1f}, linearize {f12[1] * 1e3:.1f}, eig {f12[2] * 1e3:.1f}) "
              f"goal < 100 ms: {'PASS' if f12[3] < 0.1 else 'FAIL'}; "
              f"N=200 first 20 modes: {s200[3]:.3f} s goal < 2 s: "
              f"{'PASS' if s200[3] < 2.0 else 'FAIL'}")
    a, b = results["default threads"], results["1 thread"]
    print(f"ratio default/1-thread: N=12 full {a['full12'][3] / b['full12'][3]:.2f}, "
          f"N=200 {a['200'][3] / b['200'][3]:.2f}")
    print("\ngrowth with N, first 20 modes, 1 thread (seconds, medians)")
    print(f"{'N':>5} {'steady':>9} {'linearize':>10} {'modes':>9} {'total':>9}")
    for n in SIZES:
        t = b[str(n)]
        print(f"{n:>5} {t[0]:>9.4f} {t[1]:>10.4f} {t[2]:>9.4f} {t[3]:>9.4f}")
    import math

    lo, hi = b[str(SIZES[2])], b[str(SIZES[-1])]
    ratio = SIZES[-1] / SIZES[2]
    exps = [math.log(hi[i] / lo[i]) / math.log(ratio) for i in range(4)]
    print(f"time ~ N^p between N={SIZES[2]} and N={SIZES[-1]}: steady p={exps[0]:.2f}, "
          f"linearize p={exps[1]:.2f}, modes p={exps[2]:.2f}, total p={exps[3]:.2f}")


if __name__ == "__main__":
    main()

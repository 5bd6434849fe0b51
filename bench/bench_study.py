"""Bench of the study machinery (:mod:`blade_study`): what it costs per case, and what a
second worker gives on this machine.

One run, three ways over the same cases, side by side:

1. **direct**: each case's computation called here, one after the other
   (:func:`blade_study.task.case_results`, the design loaded once; what a hand-written
   loop over the cases does);
2. **study, 1 worker**: ``blade study`` on a LocalCluster of one worker process (tasks,
   the design task, transfers, the Parquet parts and table);
3. **study, 2 workers**: the same on two.

Cases: the first ``--seeds`` seeds of the ``identification-mc`` preset (seeds 1000 + k,
ambient and dithered: 2 cases per seed, 60 s loops and their identification; ``--duration``
shortens them), and ``--short`` cases of a 2 s loop alone (``compute: [run]``), where the
machinery's share is largest. Printed: the median direct time of a case, the study's wall
time without the cluster's start, the machinery's overhead per case (study wall − its start
− the direct sum, over the cases, relative to the median direct case), the cluster's start,
and the 2-worker speedup (1-worker wall / 2-worker wall, with and without the start).

    python bench/bench_study.py [--seeds 3] [--duration 60] [--short 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import tempfile
import time
from typing import Any

from blade_study.runner import Outcome, run_study
from blade_study.spec import Spec, parse_spec, preset_data
from blade_study.task import case_results, compute_design, design_request


def direct(spec: Spec) -> list[float]:
    """Seconds of each case's computation called directly (the designs loaded first)."""
    from blade_model.designfile import load_design

    designs: dict[str, Any] = {}
    times = []
    for case in spec.cases():
        req = design_request(spec, case)
        if req.digest not in designs:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "d.npz")
                with open(path, "wb") as fh:
                    fh.write(compute_design(req))
                designs[req.digest] = load_design(path)
        t0 = time.perf_counter()
        case_results(spec, case, designs[req.digest])
        times.append(time.perf_counter() - t0)
    return times


def study(spec: Spec, workers: int) -> Outcome:
    out = tempfile.mkdtemp(prefix=f"bench-study-{workers}w-")
    res = run_study(spec, out, workers=workers, log=lambda _: None)
    if res.failed or res.computed != res.total:
        msg = f"the study did not run every case: {res}"
        raise RuntimeError(msg)
    return res


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def compare(name: str, spec: Spec, speedup: bool) -> None:
    n = len(spec.cases())
    print(f"\n{name}: {n} cases (load average before: {_load()})", flush=True)
    times = direct(spec)
    one = study(spec, 1)
    two = study(spec, 2) if speedup else None
    total, med = sum(times), statistics.median(times)
    busy = one.wall_s - one.startup_s
    over = (busy - total) / n
    print(f"  direct: median {med:.2f} s per case, {total:.1f} s in all")
    print(f"  study, 1 worker: {one.wall_s:.1f} s wall, {one.startup_s:.1f} s of it the "
          f"cluster's start; {busy:.1f} s for the cases")
    print(f"  machinery overhead per case: {over:+.3f} s = {100 * over / med:+.1f} % of the "
          f"median direct case ({100 * (busy / total - 1):+.1f} % of the direct sum)")
    print(f"  load average after: {_load()} (1, 5, 15 min; this machine has "
          f"{os.cpu_count()} cores, shared)")
    if two is not None:
        b2 = two.wall_s - two.startup_s
        print(f"  study, 2 workers: {two.wall_s:.1f} s wall, {two.startup_s:.1f} s start; "
              f"speedup over 1 worker {one.wall_s / two.wall_s:.2f}x ({busy / b2:.2f}x "
              "without the starts)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="identification-mc seeds (default 3)")
    ap.add_argument("--duration", type=float, default=60.0, help="their loop length (s)")
    ap.add_argument("--short", type=int, default=20, help="2 s run-only cases (default 20)")
    args = ap.parse_args()
    mc = preset_data("identification-mc")
    mc["axes"]["seed"] = mc["axes"]["seed"][: args.seeds]
    mc["fixed"]["duration"] = args.duration
    compare(f"identification-mc, the first {args.seeds} seeds x (ambient, dithered), "
            f"{args.duration:g} s", parse_spec(mc, "identification-mc subset"), True)
    short = {"study": "short", "compute": ["run"], "axes": {"seed": list(range(args.short))},
             "fixed": {"duration": 2.0, "zeta_s": 0.008}, "noise": mc["noise"]}
    compare("2 s run-only cases", parse_spec(short, "short cases"), False)


if __name__ == "__main__":
    main()

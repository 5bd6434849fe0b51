"""Bench of the study machinery (:mod:`blade_study`): what it costs per case, and what a
second worker gives on this machine.

One run, three ways over the same cases, side by side, ``--repeat`` times in turn:

1. **direct**: each case's computation called here, one after the other
   (:func:`blade_study.task.case_results`, the design loaded once; what a hand-written
   loop over the cases does);
2. **study, 1 worker**: ``blade study`` on a LocalCluster of one worker process (tasks,
   the design task, transfers, the Parquet parts and table);
3. **study, 2 workers** (the identification cases): the same on two;

and, for the identification cases, the direct calls twice more: in a child process with the
``MALLOC_TRIM_THRESHOLD_`` that Dask gives its workers and the study's cluster takes away, and
here while a LocalCluster of one (idle) worker is up.

Cases: ``--short`` cases of a 2 s loop alone (``compute: [run]``), where the machinery's
share is largest, and the first ``--seeds`` seeds of the ``identification-mc`` preset
(seeds 1000 + k, ambient and dithered: 2 cases per seed, 60 s loops and their
identification; ``--duration`` shortens them).

Printed per repeat and as medians over the repeats: the **overhead per case** — the time
the 1-worker study spends outside its case tasks (its wall time less the cluster's start
and the tasks' own time, per case) over the median case task of the same run; and against
the direct calls (the study's wall time less its start, less the direct sum, per case,
over the median direct case; on a shared machine this compares two time windows) — and
the **2-worker speedup**: 1-worker wall / 2-worker wall (and without the cluster starts).

    python bench/bench_study.py [--seeds 2] [--duration 60] [--short 20] [--repeat 2]
    python bench/bench_study.py --paired [--seeds 2] [--duration 60] [--repeat 2]

``--paired`` compares each identification case with itself: a direct call, then the same
case as a task on a fresh one-worker cluster (see :func:`paired`).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from blade_study.runner import Outcome, run_study
from blade_study.spec import Spec, parse_spec, preset_data
from blade_study.store import read_rows
from blade_study.task import case_results, compute_design, design_request


def _loaded(data: bytes) -> Any:
    """The design file ``data`` (a design task's bytes), loaded."""
    from blade_model.designfile import load_design

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "d.npz")
        with open(path, "wb") as fh:
            fh.write(data)
        return load_design(path)


def direct(spec: Spec) -> list[float]:
    """Seconds of each case's computation called directly (the designs loaded first)."""
    designs: dict[str, Any] = {}
    times = []
    for case in spec.cases():
        req = design_request(spec, case)
        if req.digest not in designs:
            designs[req.digest] = _loaded(compute_design(req))
        t0 = time.perf_counter()
        case_results(spec, case, designs[req.digest])
        times.append(time.perf_counter() - t0)
    return times


def direct_with_trim(seeds: int, duration: float) -> list[float]:
    """:func:`direct` of the identification cases in a child process that has Dask's
    worker setting ``MALLOC_TRIM_THRESHOLD_=65536`` (glibc reads it at start-up), which the
    study's LocalCluster takes away (:func:`blade_study.runner._worker_settings`)."""
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536")
    res = subprocess.run([sys.executable, __file__, "--direct-only", "--seeds", str(seeds),
                          "--duration", str(duration)], env=env, capture_output=True,
                         text=True, check=True)
    return [float(t) for t in json.loads(res.stdout.splitlines()[-1])]


def direct_beside_cluster(spec: Spec) -> list[float]:
    """:func:`direct` again, here, while the study's LocalCluster of one worker is up (idle):
    what the cluster's presence alone costs a computation on this machine."""
    from blade_study.runner import _cluster

    client, cluster, _ = _cluster(None, 1)
    try:
        return direct(spec)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _warm(spec: Spec, case: Any, data: bytes) -> None:
    """What a study's worker has after its first case: the design and the plant loaded."""
    from blade_study.task import _design_file, _plant, case_omega

    _design_file(design_request(spec, case).digest, data)
    _plant(spec, case_omega(spec, case))


def paired(spec: Spec, repeat: int) -> None:
    """Each case twice in a row, ``repeat`` times over the cases: called directly here (no
    cluster up), then as a study task on a fresh LocalCluster of one worker whose design
    and plant are already loaded (as after a study's first case), timed from submit to
    result. The two of a pair are seconds apart, so the host's drift over minutes cancels
    in their ratio."""
    from blade_study.runner import _cluster
    from blade_study.task import run_case

    print(f"\npaired, {len(spec.cases())} cases x {repeat}: direct, then the same case as a "
          f"task (submit to result)", flush=True)
    ratios = []
    for r in range(repeat):
        for case in spec.cases():
            req = design_request(spec, case)
            data = compute_design(req)
            des = _loaded(data)
            _warm(spec, case, data)
            t0 = time.perf_counter()
            case_results(spec, case, des)
            direct_s = time.perf_counter() - t0
            client, cluster, _ = _cluster(None, 1)
            try:
                design = client.submit(compute_design, req, pure=False)
                client.submit(_warm, spec, case, design, pure=False).result()
                t0 = time.perf_counter()
                row = client.submit(run_case, spec, case, design, pure=False).result()
                task_s = time.perf_counter() - t0
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
            ratios.append(task_s / direct_s)
            print(f"  repeat {r + 1}, case {case.index}: direct {direct_s:.2f} s, task "
                  f"{task_s:.2f} s (inside the worker {float(row['elapsed_s']):.2f} s): "
                  f"{100 * (ratios[-1] - 1):+.1f} %", flush=True)
    print(f"  paired overhead per case: median {100 * (statistics.median(ratios) - 1):+.1f} % "
          f"over {len(ratios)} pairs (from {100 * (min(ratios) - 1):+.1f} to "
          f"{100 * (max(ratios) - 1):+.1f} %); load average now {_load()}")


def study(spec: Spec, workers: int) -> tuple[Outcome, list[float]]:
    """A study of ``spec`` on a LocalCluster of ``workers``; its outcome and the time each
    case's task took in its worker."""
    out = tempfile.mkdtemp(prefix=f"bench-study-{workers}w-")
    res = run_study(spec, out, workers=workers, log=lambda _: None)
    if res.failed or res.computed != res.total:
        msg = f"the study did not run every case: {res}"
        raise RuntimeError(msg)
    return res, [float(r["elapsed_s"]) for r in read_rows(res.path)]


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def compare(name: str, spec: Spec, speedup: bool, repeat: int,
            trim: tuple[int, float] | None = None) -> None:
    """Direct, 1 worker (and 2 workers) ``repeat`` times in turn; per repeat and median."""
    n = len(spec.cases())
    print(f"\n{name}: {n} cases, {repeat} repeats of direct, 1 worker"
          + (", 2 workers" if speedup else ""), flush=True)
    over_direct, over_inside, ratios, ratios_busy = [], [], [], []
    for r in range(repeat):
        print(f"  repeat {r + 1} (load average {_load()}):", flush=True)
        times = direct(spec)
        one, inside = study(spec, 1)
        total, med = sum(times), statistics.median(times)
        busy = one.wall_s - one.startup_s
        outside = (busy - sum(inside)) / n  # the worker was not running a case
        over_direct.append(100 * (busy - total) / n / med)
        over_inside.append(100 * outside / statistics.median(inside))
        print(f"    direct: median {med:.2f} s per case, {total:.1f} s in all")
        if trim is not None:
            with_trim = direct_with_trim(*trim)
            print(f"    direct, with Dask's MALLOC_TRIM_THRESHOLD_=65536: median "
                  f"{statistics.median(with_trim):.2f} s per case, {sum(with_trim):.1f} s in "
                  f"all ({100 * (sum(with_trim) / total - 1):+.1f} %)")
        print(f"    study, 1 worker: {one.wall_s:.1f} s wall, {one.startup_s:.1f} s of it the "
              f"cluster's start; the case tasks {sum(inside):.1f} s (median "
              f"{statistics.median(inside):.2f} s), outside them {outside:.3f} s per case")
        print(f"    overhead per case: {over_inside[-1]:+.1f} % of the median case task (same "
              f"run); {over_direct[-1]:+.1f} % against the direct calls (median)")
        if trim is not None:
            beside = direct_beside_cluster(spec)
            med_b = statistics.median(beside)
            print(f"    direct, while a 1-worker cluster is up: median {med_b:.2f} s per case, "
                  f"{sum(beside):.1f} s in all; the study's overhead per case against these "
                  f"{100 * (busy - sum(beside)) / n / med_b:+.1f} %")
        if speedup:
            two, _ = study(spec, 2)
            ratios.append(one.wall_s / two.wall_s)
            ratios_busy.append(busy / (two.wall_s - two.startup_s))
            print(f"    study, 2 workers: {two.wall_s:.1f} s wall, {two.startup_s:.1f} s start; "
                  f"speedup {ratios[-1]:.2f}x ({ratios_busy[-1]:.2f}x without the starts)")
    print(f"  medians over the repeats: overhead per case {statistics.median(over_inside):+.1f} "
          f"% (same run), {statistics.median(over_direct):+.1f} % (against direct calls)"
          + (f"; 2-worker speedup {statistics.median(ratios):.2f}x "
             f"({statistics.median(ratios_busy):.2f}x without the starts)" if speedup else "")
          + f"; load average now {_load()} ({os.cpu_count()} cores, shared)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=2, help="identification-mc seeds (default 2)")
    ap.add_argument("--duration", type=float, default=60.0, help="their loop length (s)")
    ap.add_argument("--short", type=int, default=20, help="2 s run-only cases (default 20)")
    ap.add_argument("--repeat", type=int, default=2, help="repeats of each way (default 2)")
    ap.add_argument("--paired", action="store_true",
                    help="only the paired per-case comparison of the identification cases")
    ap.add_argument("--direct-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    mc = preset_data("identification-mc")
    mc["axes"]["seed"] = mc["axes"]["seed"][: args.seeds]
    mc["fixed"]["duration"] = args.duration
    if args.direct_only:  # the child of direct_with_trim
        print(json.dumps(direct(parse_spec(mc, "identification-mc subset"))))
        return
    if args.paired:
        paired(parse_spec(mc, "identification-mc subset"), args.repeat)
        return
    short = {"study": "short", "compute": ["run"], "axes": {"seed": list(range(args.short))},
             "fixed": {"duration": 2.0, "zeta_s": 0.008}, "noise": mc["noise"]}
    compare("2 s run-only cases", parse_spec(short, "short cases"), False, args.repeat)
    compare(f"identification-mc, the first {args.seeds} seeds x (ambient, dithered), "
            f"{args.duration:g} s", parse_spec(mc, "identification-mc subset"), True,
            args.repeat, trim=(args.seeds, args.duration))


if __name__ == "__main__":
    main()

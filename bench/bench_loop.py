"""Benchmark of the closed loop over DDS against its baselines; every figure it reports is
printed here.

1. lockstep throughput, ATR design at 1 kHz: three node processes + the recorder, three
   processes without it, all nodes in one process (one executor), each with rclpy's
   SingleThreadedExecutor (the old path) and `blade_ros.executor.LoopExecutor` side by side
   (alternating, ``--reps`` times, medians), and the same loop as direct function calls
   (`blade_loop.direct.run_direct`, no DDS) -> overhead ratios;
2. realtime run at 1 kHz with the delay-aware design (d periods), 3 processes + recorder, per
   executor (``--realtime-in-process``: also all nodes in one process): fraction of the
   commands that arrive within d periods, latency sensor publish -> command received
   p50/p99/max, and the closed-loop RMS reduction at node 6 against the open loop (the
   paper's Fig. 10 measure);
3. a profile: every process of a lockstep run under cProfile (own time per step of the top
   functions of each node), and the in-process loop;
4. ``--scan``: node 6's open/closed RMS ratio for several disturbance placements and
   bandwidths.

The machine's load average is printed with the figures: these are shared 2-core VMs.

    python bench/bench_loop.py [--steps 2000] [--reps 3] [--realtime-seconds 60] [--delay-steps 2]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import itertools
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

NOISE_ARGS = (0.01, None, None, (1, 2, 3), 10.0, 1e-3)  # the plant node's defaults


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} CPUs"


def _ratio(closed: dict[str, Any], opened: dict[str, Any]) -> dict[str, float]:
    return {k: float(np.linalg.norm(opened[k]) / np.linalg.norm(closed[k])) for k in closed}


def _fmt_ratio(r: dict[str, float]) -> str:
    return "  ".join(f"|{k}| {v:.2f}x" for k, v in r.items())


EXECUTORS = ("rclpy", "loop")  # old path first: rclpy's SingleThreadedExecutor, then LoopExecutor


def _median(values: list[float]) -> float:
    return float(np.median(values))


def lockstep(design: Path, steps: int, tmp: Path, reps: int) -> dict[str, float]:
    """Each case with both executors, alternating, ``reps`` times; medians."""
    from blade_bringup import LoopConfig, run_in_process, run_processes
    from blade_loop.direct import run_direct
    from blade_model.designfile import load_design
    from blade_model.noise import NoiseSpec
    from blade_model.plant import build_plant

    dur = steps / 1000.0
    cases: list[tuple[str, dict[str, Any]]] = [
        ("3 processes + recorder", {"record": str(tmp / "bench.mcap"), "overwrite": True}),
        ("3 processes", {}),
        ("in-process", {"parameter_services": False})]
    runs: dict[tuple[str, str], list[float]] = {}
    cpus: dict[tuple[str, str], list[dict[str, float]]] = {}
    for rep in range(reps):
        for name, extra in cases:
            for ex in EXECUTORS:
                cfg = LoopConfig(str(design), duration=dur, executor=ex,
                                 authenticate=ex != "rclpy", **extra)
                load = _load()
                s = run_in_process(cfg) if name == "in-process" else run_processes(cfg)
                rate = float(s.sim["steps_per_s"])
                runs.setdefault((name, ex), []).append(rate)
                cpus.setdefault((name, ex), []).append(s.cpu_ms_per_step)
                lat = s.sim["latency_us"]
                cpu = ", ".join(f"{k} {v:.2f}" for k, v in s.cpu_ms_per_step.items())
                print(f"  rep {rep} lockstep {name:<22} executor {ex:<5}: {rate:5.0f} steps/s; "
                      f"latency p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, max "
                      f"{lat['max']:.0f} us" + (f"; CPU/step (ms) {cpu}, sum "
                                                f"{sum(s.cpu_ms_per_step.values()):.2f}"
                                                if cpu else "") + f" ({load})", flush=True)
    df = load_design(design)
    plant = build_plant(df.blade)
    direct = []
    for _ in range(reps):
        t = time.perf_counter()
        run_direct(plant, df, steps, 0, noise=NoiseSpec(*NOISE_ARGS))
        direct.append(steps / (time.perf_counter() - t))
    out = {"direct calls": _median(direct)}
    print(f"lockstep throughput, {steps} steps, medians of {reps} (steps/s; CPU per step in "
          f"ms, user + system of each whole process, on 2 cores):")
    print(f"  {'case':<24}{'rclpy executor (old)':>22}{'LoopExecutor (new)':>22}   speed-up")
    for name, _ in cases:
        old, new = _median(runs[(name, "rclpy")]), _median(runs[(name, "loop")])
        out[name] = new
        out[name + " (rclpy executor)"] = old
        print(f"  {name:<24}{old:>22.0f}{new:>22.0f}   x{new / old:.2f}")
        if name != "in-process":
            for ex in EXECUTORS:
                c = cpus[(name, ex)]
                med = {k: _median([d[k] for d in c if k in d]) for k in c[0]}
                print(f"    CPU/step, executor {ex:<5}: " + ", ".join(
                    f"{k} {v:.2f}" for k, v in med.items()) + f"; sum {sum(med.values()):.2f}")
    print(f"  direct calls (run_direct, no DDS): {out['direct calls']:.0f} steps/s")
    for name, _ in cases:
        print(f"  overhead {name}: {out['direct calls'] / out[name]:.1f}x the direct loop "
              f"(rclpy executor: {out['direct calls'] / out[name + ' (rclpy executor)']:.1f}x)")
    return out


def _sched(priority: int) -> str:
    return f"SCHED_FIFO {priority}" if priority else "default scheduler"


def realtime(design: Path, seconds: float, tmp: Path, executors: list[str],
             in_process: bool, priorities: list[int], plant_kind: str, reps: int) -> None:
    from blade_bringup import LoopConfig, LoopError, run_in_process, run_processes
    from blade_loop.direct import run_direct
    from blade_model.designfile import load_design
    from blade_model.noise import NoiseSpec
    from blade_model.plant import build_plant

    df = load_design(design)
    d = df.params.delay_steps
    opened_cache: dict[int, dict[str, Any]] = {}
    variants = [(ex, False, prio) for prio in priorities for ex in executors]
    variants += [("loop", True, prio) for prio in priorities] if in_process else []
    runs: dict[tuple[str, bool, int], list[tuple[float, ...]]] = {}
    # repetitions alternate the variants, so slow phases of the machine hit all of them
    for ex, inproc, prio in [v for _ in range(reps) for v in variants]:
        where = "in-process + recorder" if inproc else "3 processes + recorder"
        print(f"realtime, {where}, executor {ex}, {_sched(prio)}, plant {plant_kind}, "
              f"{seconds:g} s at {df.params.rate_hz:g} Hz, delay-aware design d = {d}, zeta_s = "
              f"{df.params.structural_damping:g} ... ({_load()})", flush=True)
        cfg = LoopConfig(str(design), mode="realtime", duration=seconds, executor=ex,
                         authenticate=ex != "rclpy",
                         record=str(tmp / "rt.mcap"), overwrite=True, rt_priority=prio,
                         sim={"plant": plant_kind})
        if inproc:
            cfg.parameter_services = False
        try:
            s = run_in_process(cfg) if inproc else run_processes(cfg)
        except LoopError as exc:
            print(f"  not run: {exc}")
            continue
        sim = s.sim
        frac = sim["on_time_fraction"]
        lat = sim["latency_us"]
        print(f"  steps {sim['steps']}, realtime factor {sim['realtime_factor']:.3f}, plant "
              f"steps run late to catch up {sim['tick_overruns']}, skipped periods "
              f"{sim['skipped_periods']}")
        print(f"  commands within d = {d} periods: {100 * (frac or 0.0):.3f} % "
              f"({sim['deadline_misses']} deadline misses of {sim['due_steps']})")
        print(f"  latency sensor publish -> command received: p50 {lat['p50']:.0f} us, p99 "
              f"{lat['p99']:.0f} us, max {lat['max']:.0f} us")
        if s.cpu_ms_per_step:
            print("  CPU per step (ms): " + ", ".join(
                f"{k} {v:.2f}" for k, v in s.cpu_ms_per_step.items())
                + f"; sum {sum(s.cpu_ms_per_step.values()):.2f}")
        lqr = s.lqr or {}
        print(f"  plant ua clamps {sim['clamp_count']}, lqr rate-limited "
              f"{lqr.get('rate_limited')}, voltage-limited {lqr.get('voltage_limited')}, "
              f"watchdog trips {lqr.get('watchdog_trips')}")
        n = int(sim["steps"])
        if n not in opened_cache:
            opened_cache[n] = {k: v.tolist() for k, v in run_direct(
                build_plant(df.blade), df, n, 0, noise=NoiseSpec(*NOISE_ARGS),
                open_loop=True, plant_kind=plant_kind).rms_node().items()}
        opened = opened_cache[n]
        ratio = _ratio(sim["rms"], opened)
        print(f"  RMS node 6 open/closed: {_fmt_ratio(ratio)}")
        runs.setdefault((ex, inproc, prio), []).append(
            (100 * (frac or 0.0), lat["p50"], lat["p99"], lat["max"], ratio["F"], ratio["M"]))
    if reps > 1:
        print(f"realtime medians of {reps} alternating runs:")
        for (ex, inproc, prio), rows in runs.items():
            med = [_median([r[i] for r in rows]) for i in range(6)]
            print(f"  {'in-process' if inproc else '3 processes'}, executor {ex}, "
                  f"{_sched(prio)}: within d "
                  f"{med[0]:.3f} % (runs {', '.join(f'{r[0]:.3f}' for r in rows)}), latency "
                  f"p50 {med[1]:.0f} us, p99 {med[2]:.0f} us, max {med[3]:.0f} us, RMS "
                  f"open/closed |F| {med[4]:.2f}x |M| {med[5]:.2f}x")
    n = max(opened_cache) if opened_cache else int(seconds * df.params.rate_hz)
    closed = run_direct(build_plant(df.blade), df, n, 0, noise=NoiseSpec(*NOISE_ARGS),
                        plant_kind=plant_kind).rms_node()
    opened = opened_cache.get(n) or {k: v.tolist() for k, v in run_direct(
        build_plant(df.blade), df, n, 0, noise=NoiseSpec(*NOISE_ARGS),
        open_loop=True, plant_kind=plant_kind).rms_node().items()}
    print("  reference: the same design and steps as direct calls with exactly d periods of "
          "delay (run_direct), RMS node 6 open/closed:")
    print(f"    {_fmt_ratio(_ratio({k: v.tolist() for k, v in closed.items()}, opened))}")


def _top(stats: pstats.Stats, per: float, n: int) -> list[str]:
    """The ``n`` functions with the most own time (µs per step), idle waits left out."""
    raw: Any = stats.stats  # type: ignore[attr-defined]
    rows = sorted(((tt, nc, f) for f, (_cc, nc, tt, _ct, _callers) in raw.items()),
                  reverse=True)
    out = []
    for tt, nc, (file, line, func) in rows:
        if func in ("<built-in method rclpy._rclpy_pybind11.wait>",
                    "<built-in method time.sleep>"):
            continue
        where = func if file == "~" else f"{Path(file).name}:{line}({func})"
        out.append(f"{1e6 * tt / per:7.1f} us/step {nc / per:6.2f} calls/step  {where}")
        if len(out) == n:
            break
    return out


def profile(design: Path, steps: int, tmp: Path) -> None:
    from blade_bringup import LoopConfig, run_in_process, run_processes

    prof_dir = tmp / "prof"
    prof_dir.mkdir()
    print(f"profile, 3 processes + recorder, LoopExecutor, lockstep {steps} steps, every process "
          f"spin loop under cProfile (own time per loop step; the profiler slows the loop; "
          f"idle waits left out) ({_load()}):")
    s = run_processes(LoopConfig(str(design), duration=steps / 1000.0, profile_dir=str(prof_dir),
                                 record=str(tmp / "prof.mcap"), overwrite=True))
    print(f"  {s.sim['steps_per_s']:.0f} steps/s under the profiler; CPU/step (ms) " + ", ".join(
        f"{k} {v:.2f}" for k, v in s.cpu_ms_per_step.items()))
    for name in ("blade_sim", "estimator", "lqr", "recorder"):
        path = prof_dir / f"{name}.prof"
        if not path.is_file():
            print(f"  {name}: no profile written")
            continue
        print(f"  {name}:")
        for line in _top(pstats.Stats(str(path)), float(steps), 8):
            print("    " + line)
    print(f"profile of the in-process lockstep loop, LoopExecutor, {steps} steps (cProfile, "
          "tottime):")
    prof = cProfile.Profile()
    prof.enable()
    run_in_process(LoopConfig(str(design), duration=steps / 1000.0, parameter_services=False))
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(14)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    for ln in lines[start:start + 15]:
        print("  " + ln[:150])


def scan(design: Path) -> None:
    from blade_loop.direct import run_direct
    from blade_model.designfile import load_design
    from blade_model.noise import NoiseSpec
    from blade_model.plant import build_plant

    df = load_design(design)
    plant = build_plant(df.blade)
    print("disturbance scan (run_direct, 1 s, seed 0, zeta_s = 0): RMS node 6 open/closed")
    for bw, el, dirs in itertools.product((None, 20.0, 100.0), (None, (12,), (10, 11, 12)),
                                          ((1, 2, 3), (1,), (2,), (3,))):
        nz = NoiseSpec(0.01, bw, el, dirs, 10.0, 1e-3)
        c = run_direct(plant, df, 1000, 0, noise=nz)
        o = run_direct(plant, df, 1000, 0, noise=nz, open_loop=True)
        r = _ratio(c.rms_node(), o.rms_node())
        names = ",".join(("f1", "f2", "f3", "m1", "m2", "m3")[i] for i in dirs)
        print(f"  bandwidth {bw or 'white'!s:>5} Hz, elements {el or 'all'!s:<12}, "
              f"{names:<9}: {_fmt_ratio(r)}; max |ua| {np.abs(c.ua).max():.0f} V, "
              f"clamps {c.clamp_count}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="lockstep steps per case")
    ap.add_argument("--reps", type=int, default=3,
                    help="lockstep repetitions of each case and executor (medians)")
    ap.add_argument("--realtime-executors", default="rclpy,loop",
                    help="executors of the realtime runs (3 processes), comma-separated")
    ap.add_argument("--realtime-in-process", action="store_true",
                    help="also a realtime run with every node in one process (LoopExecutor)")
    ap.add_argument("--realtime-priorities", default="0,50",
                    help="SCHED_FIFO priorities of the realtime runs' nodes, comma-separated "
                    "(0: the default scheduler)")
    ap.add_argument("--realtime-plant", choices=("linear", "reduced"), default="linear",
                    help="plant of the realtime runs: the full-order linear model (default) "
                    "or the design's modes only (the design model as the plant)")
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--realtime-reps", type=int, default=1,
                    help="repetitions of every realtime variant, alternating (medians)")
    ap.add_argument("--delay-steps", type=int, default=2, help="d of the realtime design")
    ap.add_argument("--realtime-structural-damping", type=float, default=0.008,
                    help="zeta_s of the realtime run (default 0.008: with zeta_s = 0 the "
                    "spillover mode near 185 Hz grows and a 60 s run diverges)")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--skip-profile", action="store_true")
    ap.add_argument("--scan", action="store_true", help="also the disturbance-placement scan")
    args = ap.parse_args()
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    d0 = design_for("atr", DesignParameters(), log=log)
    print(f"ATR design, 13 modes, 1 kHz, zeta_s = 0: {d0.name[:12]}; {_load()}")
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        if not args.skip_lockstep:
            lockstep(d0, args.steps, Path(tmp), args.reps)
        if not args.skip_realtime:
            dd = design_for("atr", DesignParameters(
                delay_steps=args.delay_steps,
                structural_damping=args.realtime_structural_damping), log=log)
            realtime(dd, args.realtime_seconds, Path(tmp),
                     [e for e in args.realtime_executors.split(",") if e],
                     args.realtime_in_process,
                     [int(p) for p in args.realtime_priorities.split(",") if p],
                     args.realtime_plant, args.realtime_reps)
        if not args.skip_profile:
            profile(d0, args.steps, Path(tmp))
    if args.scan:
        scan(d0)
    return 0


if __name__ == "__main__":
    sys.exit(main())

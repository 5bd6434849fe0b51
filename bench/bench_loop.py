"""Benchmark of the closed loop (issue 5, acceptance 5); every figure it reports is printed here.

1. lockstep throughput, ATR design at 1 kHz: three node processes + the recorder, three
   processes without it, all nodes in one process (one SingleThreadedExecutor), and the same
   loop as direct function calls (`blade_model.loop.run_direct`, no DDS) -> overhead ratios;
2. realtime run at 1 kHz with the delay-aware design (d periods): fraction of the commands that
   arrive within d periods, latency sensor publish -> command received p50/p99/max, and the
   closed-loop RMS reduction at node 6 against the open loop (acceptance 1's measure);
3. a profile of the in-process loop (where the time goes);
4. ``--scan``: the acceptance-1 ratio for several disturbance placements and bandwidths.

The machine's load average is printed with the figures: these are shared 2-core VMs.

    python bench/bench_loop.py [--steps 2000] [--realtime-seconds 60] [--delay-steps 2]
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


def lockstep(design: Path, steps: int, tmp: Path) -> dict[str, float]:
    from blade_model.designfile import load_design
    from blade_model.loop import NoiseSpec, run_direct
    from blade_model.plant import build_plant
    from blade_sim_node.runner import LoopConfig, run_in_process, run_processes

    out: dict[str, float] = {}
    dur = steps / 1000.0
    cases: list[tuple[str, dict[str, Any]]] = [
        ("3 processes + recorder", {"record": str(tmp / "bench.mcap"), "overwrite": True}),
        ("3 processes", {})]
    for name, extra in cases:
        print(f"lockstep, {name}, {steps} steps ... ({_load()})", flush=True)
        s = run_processes(LoopConfig(str(design), duration=dur, **extra))
        out[name] = float(s.sim["steps_per_s"])
        lat = s.sim["latency_us"]
        print(f"  {out[name]:.0f} steps/s (x{out[name] / 1000:.2f} real time); latency p50 "
              f"{lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us; "
              f"total with start-up {s.wall_time_s:.1f} s", flush=True)
        cpu = ", ".join(f"{k} {v:.2f}" for k, v in s.cpu_ms_per_step.items())
        print(f"  CPU per step (ms, user + system, whole process): {cpu}; sum "
              f"{sum(s.cpu_ms_per_step.values()):.2f} ms on 2 cores", flush=True)
    print(f"lockstep, in-process (one executor), {steps} steps ... ({_load()})", flush=True)
    s = run_in_process(LoopConfig(str(design), duration=dur, parameter_services=False))
    out["in-process"] = float(s.sim["steps_per_s"])
    print(f"  {out['in-process']:.0f} steps/s", flush=True)
    df = load_design(design)
    plant = build_plant(df.blade)
    t = time.perf_counter()
    run_direct(plant, df, steps, 0, noise=NoiseSpec(*NOISE_ARGS))
    out["direct calls"] = steps / (time.perf_counter() - t)
    print(f"direct calls (run_direct, no DDS): {out['direct calls']:.0f} steps/s")
    for name in ("3 processes + recorder", "3 processes", "in-process"):
        print(f"  overhead {name}: {out['direct calls'] / out[name]:.1f}x the direct loop")
    return out


def realtime(design: Path, seconds: float, tmp: Path) -> None:
    from blade_model.designfile import load_design
    from blade_model.loop import NoiseSpec, run_direct
    from blade_model.plant import build_plant
    from blade_sim_node.runner import LoopConfig, run_processes

    df = load_design(design)
    d = df.params.delay_steps
    print(f"realtime, 3 processes + recorder, {seconds:g} s at {df.params.rate_hz:g} Hz, "
          f"delay-aware design d = {d}, zeta_s = {df.params.structural_damping:g} ... "
          f"({_load()})", flush=True)
    s = run_processes(LoopConfig(str(design), mode="realtime", duration=seconds,
                                 record=str(tmp / "rt.mcap"), overwrite=True))
    sim = s.sim
    frac = sim["on_time_fraction"]
    lat = sim["latency_us"]
    print(f"  steps {sim['steps']}, realtime factor {sim['realtime_factor']:.3f}, plant steps "
          f"run late to catch up {sim['tick_overruns']}, skipped periods "
          f"{sim['skipped_periods']}")
    print(f"  commands within d = {d} periods: {100 * (frac or 0.0):.3f} % "
          f"({sim['deadline_misses']} deadline misses of {sim['due_steps']})")
    print(f"  latency sensor publish -> command received: p50 {lat['p50']:.0f} us, p99 "
          f"{lat['p99']:.0f} us, max {lat['max']:.0f} us")
    lqr = s.lqr or {}
    print(f"  plant ua clamps {sim['clamp_count']}, lqr rate-limited "
          f"{lqr.get('rate_limited')}, voltage-limited {lqr.get('voltage_limited')}, "
          f"watchdog trips {lqr.get('watchdog_trips')}")
    opened = run_direct(build_plant(df.blade), df, int(sim["steps"]), 0,
                        noise=NoiseSpec(*NOISE_ARGS), open_loop=True).rms_node()
    r = _ratio(sim["rms"], {k: v.tolist() for k, v in opened.items()})
    print(f"  RMS node 6 open/closed: {_fmt_ratio(r)}")
    print("  reference: the same design and steps as direct calls with exactly d periods of "
          "delay (run_direct), RMS node 6 open/closed:")
    closed = run_direct(build_plant(df.blade), df, int(sim["steps"]), 0,
                        noise=NoiseSpec(*NOISE_ARGS)).rms_node()
    print(f"    {_fmt_ratio(_ratio({k: v.tolist() for k, v in closed.items()}, opened))}")


def profile(design: Path, steps: int) -> None:
    from blade_sim_node.runner import LoopConfig, run_in_process

    print(f"profile of the in-process lockstep loop, {steps} steps (cProfile, tottime):")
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
    from blade_model.designfile import load_design
    from blade_model.loop import NoiseSpec, run_direct
    from blade_model.plant import build_plant

    df = load_design(design)
    plant = build_plant(df.blade)
    print("acceptance-1 scan (run_direct, 1 s, seed 0, zeta_s = 0): RMS node 6 open/closed")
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
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--delay-steps", type=int, default=2, help="d of the realtime design")
    ap.add_argument("--realtime-structural-damping", type=float, default=0.008,
                    help="zeta_s of the realtime run (default 0.008: with zeta_s = 0 the "
                    "spillover mode near 185 Hz grows and a 60 s run diverges)")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--skip-profile", action="store_true")
    ap.add_argument("--scan", action="store_true", help="also the acceptance-1 scan")
    args = ap.parse_args()
    from blade_model.control import DesignParameters
    from blade_sim_node.common import design_for

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    d0 = design_for("atr", DesignParameters(), log=log)
    print(f"ATR design, 13 modes, 1 kHz, zeta_s = 0: {d0.name[:12]}; {_load()}")
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        if not args.skip_lockstep:
            lockstep(d0, args.steps, Path(tmp))
        if not args.skip_realtime:
            dd = design_for("atr", DesignParameters(
                delay_steps=args.delay_steps,
                structural_damping=args.realtime_structural_damping), log=log)
            realtime(dd, args.realtime_seconds, Path(tmp))
    if not args.skip_profile:
        profile(d0, min(args.steps, 1000))
    if args.scan:
        scan(d0)
    return 0


if __name__ == "__main__":
    sys.exit(main())

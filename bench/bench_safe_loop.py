"""Safe by default on the real plant: the figures of the safe-loop requirements.

1. ``blade loop --in-process --duration 60`` with no flags (full plant, ζs = 0, the default
   design) and the same with ``--structural-damping 0`` spelled out, against the open loop
   of the same seed (``--open-loop``): node-6 RMS ratios open/closed of |F|, |M|, |V|, |Ω|,
   clamps, monitor trips, verdict (the commands a user types, run as child processes).
2. The stability monitor on an unstable loop (the paper's controller on the full plant at
   ζs = 0, direct-call loop, the nodes' numbers bit for bit): trip time, largest |ua| before
   the trip, the 100 ms node-6 |F|, |M| RMS before the trip over the open-loop RMS.
3. The paper's setup (reduced plant, ζs = 0, its 13-mode controller, 1 s): open/closed RMS of
   |F|, |M|; the full plant at ζs = 0.008 (60 s): the |F|, |M| ratio in the band of the
   design modes (below tors3 + 10 %) and over all frequencies.

    python bench/bench_safe_loop.py [--parts 123] [--seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design
from blade_model.feedback import StabilityMonitor
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant

NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)
KEYS = ("F", "M", "V", "Omega")


def _norm(v: list[float] | np.ndarray) -> float:
    return float(np.linalg.norm(v))


def _blade_loop(*args: str) -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    res = subprocess.run([sys.executable, "-m", "blade_cli.main", "loop", *args, "--json"],
                         capture_output=True, text=True, check=False, env=env)
    out = json.loads(res.stdout) if res.stdout.strip() else {}
    out["exit"] = res.returncode
    return out


def part1(seeds: list[int]) -> None:
    print("1. blade loop --in-process --duration 60 (defaults), vs --open-loop, same seed")
    for extra in ((), ("--structural-damping", "0")):
        for seed in seeds:
            t0 = time.perf_counter()
            common = ("--in-process", "--duration", "60", "--seed", str(seed), *extra)
            c = _blade_loop(*common)
            o = _blade_loop(*common, "--open-loop")
            r = {k: _norm(o["rms_node6"][k]) / _norm(c["rms_node6"][k]) for k in KEYS}
            print(f"  {' '.join(extra) or '(no flags)':<24} seed {seed}: open/closed "
                  + "  ".join(f"|{k}| {r[k]:.3f}x" for k in KEYS)
                  + f"; verdict {c['verdict']} (exit {c['exit']}), reasons {c['reasons']}"
                  f" [{time.perf_counter() - t0:.0f} s]", flush=True)


def part2(seeds: list[int]) -> None:
    plant = build_plant(load_blade("atr"))
    paper = design(plant, DesignParameters.paper())
    print(f"\n2. monitor on an unstable loop: {paper.stability['linear'].describe()}")
    for seed in seeds:
        mon = StabilityMonitor()
        res = run_direct(plant, paper, 8000, seed, noise=NOISE, monitor=mon)
        opened = run_direct(plant, paper, 8000, seed, noise=NOISE, open_loop=True)
        off = run_direct(plant, paper, 8000, seed, noise=NOISE,
                         monitor=StabilityMonitor(ratio=1e300))
        k = mon.trip_step
        if k is None:
            print(f"  seed {seed}: no trip in 8 s")
            continue
        x, xo = res.node_states[:k, 0], opened.node_states[:, 0]
        ratio = []
        for sl in (slice(0, 3), slice(3, 6)):
            w = np.sqrt(np.mean(np.sum(x[-100:, sl] ** 2, axis=1)))
            ratio.append(w / np.sqrt(np.mean(np.sum(xo[:, sl] ** 2, axis=1))))
        ua = np.abs(res.ua[:k]).max()
        print(f"  seed {seed}: trip at {k / 1000:.2f} s, max |ua| before {ua:.0f} V"
              f" (limit 1500), |F| {ratio[0]:.2f}x and |M| {ratio[1]:.2f}x the 8 s open-loop "
              f"RMS in the last 100 ms; clamps with the monitor {res.clamp_count}, without it "
              f"{off.clamp_count}")


def _band_rms(x: np.ndarray, dt: float, f_max: float) -> float:
    """RMS of |x| (x: (n, 3)) from its spectrum below f_max (Parseval, one-sided)."""
    spec = np.fft.rfft(x - x.mean(axis=0), axis=0)
    f = np.fft.rfftfreq(x.shape[0], dt)
    power = np.sum(np.abs(spec) ** 2, axis=1)
    power[1:] *= 2.0
    return float(np.sqrt(power[f <= f_max].sum()) / x.shape[0])


def part3(seeds: list[int]) -> None:
    plant = build_plant(load_blade("atr"))
    paper = design(plant, DesignParameters.paper())
    print("\n3. the paper's setup (reduced plant, zeta_s = 0, 13-mode controller, 1 s)")
    for seed in seeds:
        c = run_direct(plant, paper, 1000, seed, noise=NOISE, plant_kind="reduced").rms_node()
        o = run_direct(plant, paper, 1000, seed, noise=NOISE, plant_kind="reduced",
                       open_loop=True).rms_node()
        print(f"  seed {seed}: open/closed |F| {_norm(o['F']) / _norm(c['F']):.3f}x  "
              f"|M| {_norm(o['M']) / _norm(c['M']):.3f}x")
    real = design(plant, DesignParameters(structural_damping=0.008))
    f_band = 1.1 * float(plant.modes.frequency_hz[plant.modes.index_of("tors3")])
    print(f"   full plant, zeta_s = 0.008, 60 s, default design ({real.controller_modes} "
          f"modes): band below {f_band:.1f} Hz (tors3 + 10 %) and all frequencies")
    for seed in seeds:
        c = run_direct(plant, real, 60_000, seed, noise=NOISE)
        o = run_direct(plant, real, 60_000, seed, noise=NOISE, open_loop=True)
        out = []
        for name, sl in (("F", slice(0, 3)), ("M", slice(3, 6))):
            band = (_band_rms(o.node_states[:, 0, sl], 1e-3, f_band)
                    / _band_rms(c.node_states[:, 0, sl], 1e-3, f_band))
            full = (_band_rms(o.node_states[:, 0, sl], 1e-3, 1e9)
                    / _band_rms(c.node_states[:, 0, sl], 1e-3, 1e9))
            out.append(f"|{name}| band {band:.3f}x, all {full:.3f}x")
        print(f"  seed {seed}: " + ";  ".join(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="123")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    for part, fn in (("1", part1), ("2", part2), ("3", part3)):
        if part in args.parts:
            fn(seeds)


if __name__ == "__main__":
    main()

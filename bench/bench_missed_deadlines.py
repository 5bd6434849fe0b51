"""Does a missed deadline by itself destabilize the loop? The direct-call loop with commands
dropped at random.

The realtime plant applies the command of step k − d over [k, k+1); when it has not arrived
(a deadline miss) it applies the newest older one (``older``, what the plant node does) — or
zero rate (``zero``, the alternative). This script emulates independent misses with
probability p in the direct-call loop (the nodes' classes, no DDS, no bursts, no dropped
sensor messages) for the delay-aware default designs (d = 2) at ζs = 0 and 0.008 and prints
node-6 |F|, |M| RMS over 10 s against the open loop, monitor trips and clamps. If the loop
stays stable here at the miss rates a realtime run shows, its failures come from elsewhere
(bursts, bridged sensor steps, the watchdog), not from the miss rate.

    python bench/bench_missed_deadlines.py [--seconds 10] [--p 0,0.1,0.27]
"""

from __future__ import annotations

import argparse

import numpy as np

from blade_model.blade import load_blade
from blade_model.control import Design, DesignParameters, design
from blade_model.feedback import KalmanEstimator, LqrController, StabilityMonitor
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant, build_plant
from blade_model.simplant import simulated_plant

NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


def run(plant: Plant, des: Design, steps: int, seed: int, p_miss: float, policy: str,
        open_loop: bool = False) -> tuple[float, float, int | None, int]:
    """|F|, |M| RMS at node 6, the monitor's trip step, the plant's clamp count."""
    rng = np.random.default_rng(100 + seed)
    sim = simulated_plant("linear", plant, des.params, des.params.structural_damping, NOISE,
                          seed, (6,))
    est = KalmanEstimator.from_design(des)
    d = des.params.delay_steps
    n_act = plant.layout.n_actuators
    ctl = LqrController(des.K, des.params.dt, plant.layout.max_voltage, 1e6, delay_steps=d)
    mon = StabilityMonitor()
    cmds: dict[int, np.ndarray] = {}
    applied, newest = np.zeros(n_act), -1
    x6 = np.zeros((steps, 12))
    for k in range(steps):
        us = sim.measure()
        w = sim.draw_disturbance()
        x6[k] = sim.node_states()[0]
        if not open_loop:
            x = est.step(us, applied)
            cmds[k] = (ctl.fallback(mon.since_trip) if mon.update(k, est.innovation_norm)
                       else ctl.command(x))
        due = k - d
        if open_loop or due < 0:
            applied = np.zeros(n_act)
        elif rng.random() < p_miss:
            keep = policy == "older" and newest >= 0
            applied = cmds[newest] if keep else np.zeros(n_act)
        else:
            applied, newest = cmds[due], due
        sim.advance(applied, w)
    f = float(np.sqrt(np.mean(np.sum(x6[:, 0:3] ** 2, axis=1))))
    m = float(np.sqrt(np.mean(np.sum(x6[:, 3:6] ** 2, axis=1))))
    return f, m, mon.trip_step, sim.clamp_count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--p", default="0,0.1,0.27")
    args = ap.parse_args()
    plant = build_plant(load_blade("atr"))
    steps = round(args.seconds * 1000)
    for zs in (0.0, 0.008):
        des = design(plant, DesignParameters(delay_steps=2, structural_damping=zs))
        f, m, _, _ = run(plant, des, steps, 0, 0.0, "older", open_loop=True)
        print(f"zeta_s = {zs:g}, d = 2, controller model {des.controller_modes} modes: open loop "
              f"|F| {f:.3f} N  |M| {m:.4f} N m")
        for p in (float(x) for x in args.p.split(",")):
            for policy in ("older", "zero"):
                f, m, trip, clamps = run(plant, des, steps, 0, p, policy)
                print(f"  p_miss {p:<5g} {policy:<5}: |F| {f:.3f}  |M| {m:.4f}  monitor trip "
                      f"{trip}  clamps {clamps}", flush=True)


if __name__ == "__main__":
    main()

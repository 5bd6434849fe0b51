"""Which anti-aliasing filter: stability margin and design-mode damping on the full plant.

For each sensor filter (none, Butterworth of several orders and corners) and structural
damping ζs, the ATR design (13 design modes, 1 kHz, d = 0, controller model chosen
automatically: the paper's 13 modes when that is stable on the full plant, else every mode)
is closed around the full sampled plant (every mode, the filter, ZOH) and the script prints:

- the controller model's size and why;
- the worst closed-loop pole: growth rate (1/s; the margin is its negative), frequency and
  the physical mode it belongs to;
- the paper's 13-mode controller on the same plant (what the filter alone does);
- the damping ratio the design modes reach in the *full* closed loop (not the design model):
  the smallest, and each mode more than 10 % below the 0.05 target;
- the predicted node-6 RMS of |F| and |M| over 60 s, closed / open loop (the sim loop's
  default noise: 0.01 N, N m on f2, f3, m1; 10 V/s command noise; 1 mV sensor noise).

    python bench/bench_sensor_filter.py [--zeta 0,0.008] [--filters none,butterworth:2:300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design, modal_damping
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant
from blade_model.sampled_loop import loop_system, plant_model, predicted_rms
from blade_model.sensorchain import parse_filter

FILTERS = ("none,butterworth:2:150,butterworth:2:200,butterworth:2:250,butterworth:2:300,"
           "butterworth:2:400,butterworth:4:300")


def _norm(v: np.ndarray) -> float:
    return float(np.sqrt(np.sum(np.asarray(v) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zeta", default="0,0.008", help="structural damping values")
    ap.add_argument("--filters", default=FILTERS)
    ap.add_argument("--seconds", type=float, default=60.0, help="run length of the RMS")
    args = ap.parse_args()
    plant = build_plant(load_blade("atr"))
    noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, plant.sensors.noise_std)
    steps = round(args.seconds * 1000)
    print(f"ATR, 13 design modes, 1 kHz, d = 0; RMS over {args.seconds:g} s, node 6")
    for zs in (float(z) for z in args.zeta.split(",")):
        print(f"\nzeta_s = {zs:g}")
        print(f"{'filter':<22} {'ctrl':>4} {'worst pole (1/s, Hz, mode)':<44} "
              f"{'13-mode ctrl':>12} {'min zeta':>8}  {'|F| c/o':>7} {'|M| c/o':>7}  "
              f"below target (full loop)")
        for spec in args.filters.split(","):
            filt = parse_filter(spec)
            t0 = time.perf_counter()
            des = design(plant, DesignParameters(structural_damping=zs, sensor_filter=spec))
            t_design = time.perf_counter() - t0
            st = des.stability["linear"]
            paper = design(plant, DesignParameters(structural_damping=zs, sensor_filter=spec,
                                                   controller_modes=13))
            paper_growth = paper.stability["linear"].growth_rate
            pm = plant_model(plant, "linear", zs, 13, filt)
            cl = loop_system(des, pm, des.params.dt)
            _, zeta = modal_damping(cl.A, des.kept.frequency_rad_s, des.params.dt,
                                    modal_states=pm.n_modal)
            low = [f"{c} {z:.3f}" for c, z in zip(des.kept.classes, zeta, strict=True)
                   if c != "bf1" and z < 0.045]
            closed = predicted_rms(des, plant, "linear", zs, filt, noise, steps, des.params.dt,
                                   13)
            opened = predicted_rms(None, plant, "linear", zs, filt, noise, steps,
                                   des.params.dt, 13)
            worst = f"{st.growth_rate:+.2e} {st.frequency_hz:6.1f} {st.mode}"
            print(f"{spec:<22} {des.controller_modes:>4} {worst:<44} {paper_growth:>+12.3g} "
                  f"{np.nanmin(zeta):>8.4f}  {_norm(closed['F']) / _norm(opened['F']):>7.3f} "
                  f"{_norm(closed['M']) / _norm(opened['M']):>7.3f}  "
                  f"{', '.join(low) or '-'}  ({t_design:.1f} s)", flush=True)


if __name__ == "__main__":
    main()

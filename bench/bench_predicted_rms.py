"""Predicted vs measured node-6 RMS, open and closed loop, over several seeds.

The prediction is :func:`blade_model.sampled_loop.predicted_rms` (the sampled closed loop's
covariance averaged over the run, from rest, with the run's noise), what ``blade loop``
prints next to the measurement; the measurement is the direct-call loop
(:func:`blade_loop.direct.run_direct`: the same classes and numbers as the nodes, bit
for bit). Cases: the full plant with ζs = 0.008 (the default design: the paper's 13-mode
controller, which is stable there, with the blade's anti-aliasing filter) and the paper's
setup (the reduced plant, ζs = 0, the paper's reduced-order controller). Prints |F|, |M|,
|V|, |Ω| (RMS of the vector magnitude) and measured/predicted − 1 per seed, and the largest
deviation per case. ``--ensemble N``: also the mean square over N seeds of the paper
setup's open loop, whose undamped modes (ζs = 0) make each run's RMS a random variable with
a wide spread (the energy of an undamped mode under white noise is a random walk): the
prediction is the ensemble's mean square.

    python bench/bench_predicted_rms.py [--seconds 60] [--seeds 11,12,13] [--ensemble 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant
from blade_model.sampled_loop import predicted_rms

KEYS = ("F", "M", "V", "Omega")


def _norms(r: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: float(np.linalg.norm(r[k])) for k in KEYS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", default="11,12,13")
    ap.add_argument("--ensemble", type=int, default=0, metavar="N")
    args = ap.parse_args()
    plant = build_plant(load_blade("atr"))
    noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, plant.sensors.noise_std)
    steps = round(args.seconds * 1000)
    seeds = [int(s) for s in args.seeds.split(",")]
    cases = (("full plant, zeta_s = 0.008", "linear", DesignParameters(structural_damping=0.008)),
             ("paper setup: reduced plant, zeta_s = 0", "reduced", DesignParameters.paper()))
    print(f"node 6, {args.seconds:g} s, seeds {seeds}; values: predicted, measured (deviation)")
    for title, kind, params in cases:
        des = design(plant, params)
        zs = params.structural_damping
        print(f"\n{title} (controller model {des.controller_modes} modes, filter "
              f"{'none' if des.filter is None else des.filter.spec})")
        worst = {"open": 0.0, "closed": 0.0}
        for loop in ("open", "closed"):
            t0 = time.perf_counter()
            pred = _norms(predicted_rms(None if loop == "open" else des, plant, kind, zs,
                                        des.filter, noise, steps, params.dt, params.modes))
            t_pred = time.perf_counter() - t0
            for seed in seeds:
                res = run_direct(plant, des, steps, seed, noise=noise, plant_kind=kind,
                                 open_loop=loop == "open")
                meas = _norms(res.rms_node())
                dev = {k: meas[k] / pred[k] - 1 for k in KEYS}
                worst[loop] = max(worst[loop], abs(dev["F"]), abs(dev["M"]))
                print(f"  {loop:<6} seed {seed}: " + "  ".join(
                    f"|{k}| {pred[k]:.4g} {meas[k]:.4g} ({100 * dev[k]:+.1f} %)" for k in KEYS)
                    + f"   [prediction {t_pred:.1f} s]")
        print(f"  largest |deviation| of |F|, |M|: open {100 * worst['open']:.1f} %, closed "
              f"{100 * worst['closed']:.1f} %")
        if args.ensemble and kind == "reduced":
            pred = _norms(predicted_rms(None, plant, kind, zs, des.filter, noise, steps,
                                        params.dt, params.modes))
            ms = np.array([[v**2 for v in _norms(run_direct(
                plant, des, steps, 1000 + s, noise=noise, plant_kind=kind,
                open_loop=True).rms_node()).values()] for s in range(args.ensemble)])
            mean = np.sqrt(ms.mean(axis=0))
            spread = ms.std(axis=0) / ms.mean(axis=0)
            print(f"  open loop, ensemble of {args.ensemble} seeds: sqrt(mean square) / "
                  "predicted: " + "  ".join(
                      f"|{k}| {mean[i] / pred[k]:.3f} (spread of the MS {100 * spread[i]:.0f} %)"
                      for i, k in enumerate(KEYS)))


if __name__ == "__main__":
    main()

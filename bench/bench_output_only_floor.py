"""The statistical floor of output-only damping estimates: how well *any* method can know ζ
from an ambient record of a given length, against the dither method's measured spread.

An ambient record's excitation is itself random: a mode excited by white noise rings with a
random envelope, and T seconds of it hold only about 2π ζ f T independent "decays". Even
with no sensor noise, no other mode and the exact model order, the damping estimate
scatters with a relative standard deviation near ``1 / sqrt(2π ζ f T)`` (an approximation
printed beside the measured spread; T times the half-power bandwidth 2ζf, times π, is the
record's number of independent correlation times). This script measures that floor per
design mode of the loop that ran
(:func:`blade_analysis.predict.ran_loop`: the physical pole's f and ζ; ``--open-loop``:
the plant modes at ζs):

- **ideal output-only estimator**: ``--trials`` records of the mode alone, the exact
  sampled pole pair driven by white noise at the loop's rate (an AR(2) process, no
  measurement noise), each fitted by least squares with the exact order 2 (the conditional
  maximum-likelihood estimate of an AR(2), asymptotically efficient). Printed: the spread
  σ(ζ̂)/ζ, the closed form above, and the fraction of records with |Δζ| within the
  acceptance bound (10 %; 15 % for bf1 and for the open loop);
- the probability that such an ideal estimator meets the bound on **every** design mode in
  ``--seeds`` independent records (the product over modes of the per-mode fraction to the
  power ``--seeds``): what an output-only acceptance on |Δζ| can ask of 60 s records.

Real output-only identification is worse than this floor (close modes, sensor noise, the
dynamic range between modes); the dither method, which knows its input, is not bound by
it (``bench/bench_identification_mc.py`` prints its measured spread).

    python bench/bench_output_only_floor.py [--duration 60] [--open-loop] [--trials 400]
        [--seeds 3]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np
import scipy.signal

from blade_analysis.predict import predictions, ran_loop
from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design
from blade_model.plant import build_plant


def ideal_estimates(frequency_hz: float, damping: float, dt: float, steps: int, trials: int,
                    rng: np.random.Generator) -> np.ndarray:
    """ζ̂ of ``trials`` noise-free single-mode records of ``steps`` samples (AR(2) fits)."""
    s = complex(-damping * 2 * np.pi * frequency_hz,
                2 * np.pi * frequency_hz * np.sqrt(1 - damping**2))
    lam = np.exp(s * dt)
    den = [1.0, -2.0 * lam.real, abs(lam) ** 2]
    warm = int(10 / (damping * 2 * np.pi * frequency_hz * dt)) + 1  # 10 decay times
    out = np.empty(trials)
    for k in range(trials):
        x = scipy.signal.lfilter([1.0], den, rng.standard_normal(steps + warm))[warm:]
        coef = np.linalg.lstsq(np.column_stack([x[1:-1], x[:-2]]), x[2:], rcond=None)[0]
        roots = np.roots([1.0, -coef[0], -coef[1]])
        sh = np.log(roots[np.argmax(roots.imag)].astype(complex)) / dt
        out[k] = -sh.real / abs(sh)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="record length (s)")
    ap.add_argument("--open-loop", action="store_true", help="the open loop (ζ = ζs)")
    ap.add_argument("--trials", type=int, default=400, help="records per mode (default 400)")
    ap.add_argument("--seeds", type=int, default=3,
                    help="records of an acceptance that must all meet the bound (default 3)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    plant = build_plant(load_blade("atr"))
    des = design(plant, DesignParameters(structural_damping=0.008))
    dt = des.params.dt
    classes = predictions(plant, des).closed_classes
    loop = ran_loop(plant, None if args.open_loop else des, "linear",
                    des.params.structural_damping, dt, des.params.modes, des.filter)
    steps = round(args.duration / dt)
    rng = np.random.default_rng(20261217)
    name = "open loop (ζ = ζs)" if args.open_loop else "closed loop"
    print(f"ideal output-only estimator, {args.duration:g} s records at {1 / dt:g} Hz, {name}, "
          f"{args.trials} records per mode")
    print(f"{'mode':6s} {'f [Hz]':>8s} {'ζ':>7s} {'σ(ζ̂)/ζ %':>10s} {'closed form %':>13s} "
          f"{'bias %':>7s} {'bound':>6s} {'P(within)':>9s} {f'P(all {args.seeds})':>9s}")
    p_all = 1.0
    for c in classes:
        pole = loop.physical[c]
        f, z = pole.frequency_hz, pole.damping_ratio
        est = ideal_estimates(f, z, dt, steps, args.trials, rng)
        bound = 0.15 if (args.open_loop or c == "bf1") else 0.10
        within = float(np.mean(np.abs(est / z - 1) <= bound))
        p_all *= within ** args.seeds
        form = 1 / np.sqrt(2 * np.pi * z * f * args.duration)
        print(f"{c:6s} {f:8.2f} {z:7.4f} {100 * est.std() / z:10.1f} {100 * form:13.1f} "
              f"{100 * (est.mean() / z - 1):+7.1f} {100 * bound:5.0f}% {within:9.2f} "
              f"{within ** args.seeds:9.2f}")
    print(f"probability that an ideal output-only estimator meets the bound on every design "
          f"mode in {args.seeds} records: {p_all:.2f}")
    print(f"time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

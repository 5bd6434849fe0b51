"""The statistical floor of output-only damping estimates: how well *any* method can know ζ
from an ambient record of a given length, against the dither method's measured spread.

An ambient record's excitation is itself random: a mode excited by white noise rings with a
random envelope, and T seconds of it hold only about 2π ζ f T independent "decays". Even
with no sensor noise, no other mode and the exact model order, the damping estimate
scatters with a relative standard deviation near ``1 / sqrt(2π ζ f T)`` (an approximation
printed beside the measured spread; T times the half-power bandwidth 2ζf, times π, is the
record's number of independent correlation times). This script measures that floor per
design mode of the loop that ran
(:func:`blade_analysis.predict.loop_model`: the physical pole's f and ζ; ``--open-loop``:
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
it (``bench/bench_identification_mc.py`` prints its measured spread). The script also
prints how visible each mode is in the ambient sensor spectra of the loop that ran (the
Monte-Carlo bench's disturbance and noise), from the loop's own matrices: at the mode's
frequency, the spectral density of its pole pair's part of the sensor voltages against
that of everything else (the other poles, the sensor noise directly and through the
loop) — along the mode's own shape, and along the best direction of the sensor space (the
largest generalized eigenvalue of the two spectral matrices). A mode whose best ratio is
near 1 cannot be told from the rest by any output-only method.

    python bench/bench_output_only_floor.py [--duration 60] [--open-loop] [--trials 400]
        [--seeds 3]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np
import scipy.linalg
import scipy.signal
from bench_identification_mc import NOISE

from blade_analysis.predict import LoopModel, LoopPole, loop_model, predictions
from blade_model.blade import load_blade
from blade_model.control import Design, DesignParameters, design
from blade_model.plant import Plant, build_plant
from blade_model.sampled_loop import loop_system, plant_model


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


def visibility(plant: Plant, des: Design, loop: LoopModel, classes: tuple[str, ...],
               open_loop: bool) -> dict[str, tuple[float, float]]:
    """Per design mode: (own-shape, best-direction) ratio of its pole pair's sensor spectral
    density to the rest's at its frequency (module docstring)."""
    pm = plant_model(plant, "linear", des.params.structural_damping, des.params.modes,
                     des.filter)
    cl = loop_system(None if open_loop else des, pm, des.params.dt)
    w_std = NOISE.disturbance_std * NOISE.mask(plant.disc.n_elements).reshape(-1)
    g = np.hstack([cl.G_w * w_std, cl.G_c * NOISE.command_std, cl.G_v * NOISE.sensor_std])
    n_s = pm.C.shape[0]
    h = np.zeros((n_s, cl.A.shape[0]))
    h[:, :pm.n_states] = pm.C
    d = np.zeros((n_s, g.shape[1]))
    d[:, -n_s:] = NOISE.sensor_std * np.eye(n_s)  # y = h s + v: v also drives the loop
    ab, (scale, _) = scipy.linalg.matrix_balance(cl.A, permute=False, separate=True)
    lam, vec = np.linalg.eig(ab)
    hv, vg = (h * scale) @ vec, np.linalg.solve(vec, g / scale[:, None])
    out = {}
    for c in classes:
        p = loop.physical[c]
        wn = 2 * np.pi * p.frequency_hz
        s_pole = complex(-p.damping_ratio * wn, wn * np.sqrt(1 - p.damping_ratio**2))
        i = int(np.argmin(np.abs(lam - np.exp(s_pole * des.params.dt))))
        j = int(np.argmin(np.abs(lam - np.conj(lam[i]))))
        z = np.exp(1j * wn * des.params.dt)
        part = hv / (z - lam)[None, :]
        own = np.outer(part[:, i], vg[i]) + np.outer(part[:, j], vg[j])
        rest = part @ vg + d - own
        s_own, s_rest = own @ own.conj().T, rest @ rest.conj().T
        u = part[:, i] / np.linalg.norm(part[:, i])
        along = float((u.conj() @ s_own @ u).real / (u.conj() @ s_rest @ u).real)
        best = float(scipy.linalg.eigh(s_own, s_rest, eigvals_only=True)[-1])
        out[c] = (along, best)
    return out


def nearest(loop: LoopModel, pole: LoopPole) -> str:
    """The loop's other pole with ζ < 0.3 (one an identification may report) closest in
    frequency to ``pole``, and their separation in units of ``pole``'s half-power bandwidth
    2ζf."""
    other = min((p for p in loop.poles if p is not pole and p.damping_ratio < 0.3),
                key=lambda p: abs(p.frequency_hz - pole.frequency_hz))
    sep = abs(other.frequency_hz - pole.frequency_hz) / (
        2 * pole.damping_ratio * pole.frequency_hz)
    return (f"{other.name} {other.frequency_hz:.2f} Hz ζ {other.damping_ratio:.3f} "
            f"({sep:.2f} bandwidths)")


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
    loop = loop_model(plant, None if args.open_loop else des, "linear",
                      des.params.structural_damping, dt, des.params.modes, des.filter)
    steps = round(args.duration / dt)
    rng = np.random.default_rng(20261217)
    name = "open loop (ζ = ζs)" if args.open_loop else "closed loop"
    print(f"ideal output-only estimator, {args.duration:g} s records at {1 / dt:g} Hz, {name}, "
          f"{args.trials} records per mode")
    vis = visibility(plant, des, loop, classes, args.open_loop)
    print(f"{'mode':6s} {'f [Hz]':>8s} {'ζ':>7s} {'σ(ζ̂)/ζ %':>10s} {'closed form %':>13s} "
          f"{'bias %':>7s} {'bound':>6s} {'P(within)':>9s} {f'P(all {args.seeds})':>9s} "
          f"{'peak/rest: own shape':>20s} {'best dir':>9s}  nearest other loop pole, ζ < 0.3")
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
              f"{within ** args.seeds:9.2f} {vis[c][0]:20.3g} {vis[c][1]:9.3g}  "
              f"{nearest(loop, pole)}")
    print(f"probability that an ideal output-only estimator meets the bound on every design "
          f"mode in {args.seeds} records: {p_all:.2f}")
    print(f"time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

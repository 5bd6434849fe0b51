"""Real-time factor of the nonlinear plant: the numpy path against the compiled kernels.

The plant of ``blade simulate atr --plant nonlinear --dt 0.001`` (ATR, its 12 elements,
Kelvin-Voigt damping ζ = 0.008 on modes 0 and 3, ρ∞ = 0.5): ``NonlinearStepper(...,
kernels=False)`` (numpy: the reference) and ``kernels=True`` (blade_model.kernels, numba),
stepped side by side in one process, alternating old and new ``--reps`` times; medians of
the wall-clock real-time factor (simulated time over the stepping loop's wall time, as the
CLI reports it), Newton iterations per step, factorizations, and the largest difference of
the two trajectories (relative to the largest |z|).

Cases: at rest; the 1 N dead tip force of ``--tip-force 0,0,1`` applied at t = 0; a
loop-like run (a new random u̇a every step, 20 V/s rms, as bench_timeint part 1).

Then the cold start of the kernels, in fresh processes: numba's import, the first-ever
compile (an empty cache directory, NUMBA_CACHE_DIR) and the load from that cache (the cost
every later process pays once, when it builds its first stepper).

The machine's load average is printed with the figures: these are shared 2-core VMs.

    python bench/bench_nonlinear_plant.py [--duration 2] [--reps 3] [--no-cold]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from blade_model.blade import load_blade
from blade_model.damping import StructuralDamping, tune
from blade_model.fe import Discretization, discretize
from blade_model.linear import linearize
from blade_model.nonlinear import NonlinearStepper
from blade_model.steady import SteadyState, solve_steady

REPO = Path(__file__).resolve().parents[1]
CASES = ("at rest", "1 N tip force", "loop: random ua_dot each step")

# run in a fresh process: import time of numba, then of the kernels' first calls
_COLD = """
import time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
import numpy as np
from blade_model import kernels as k
n, na = 12, 4
xn, xd = np.random.rand(n + 1, 12), np.random.rand(n + 1, 12)
ua, w = np.zeros(na), np.zeros((n, 6))
m3, act, dl = np.random.rand(n, 6, 6), np.random.rand(n, 6, na), np.full(n, 0.1)
idx = np.arange(12 * (n + 1), dtype=np.intp).reshape(n + 1, 12) - 6
t2 = time.perf_counter()
k.element_blocks(xn, xd, ua, 1 / dl, m3, m3, act, 0.1, 0.1, 1.0, 1.0, np.empty((n, 12, 24)))
k.problem_residual(np.zeros(12 * n + 6), np.zeros(12 * n + 6), idx, 12 * n, True, np.zeros(6),
                   np.zeros(6), ua, ua, w, dl, 1 / dl, m3, m3, act, 0.1, 0.1, w, np.ones(3),
                   np.ones(3), xn, xd, np.empty(12 * n + 6))
t3 = time.perf_counter()
print(t1 - t0, t3 - t2)
"""


def _setup() -> tuple[Discretization, SteadyState, StructuralDamping]:
    blade = load_blade("atr")
    n = blade.elements
    act = blade.actuators.actuation_matrices(n) if blade.actuators is not None else None
    disc = discretize(blade, n, actuation=act)
    ss = solve_steady(disc, blade.motion)
    return disc, ss, tune(linearize(ss), 0.008, (0, 3))


def _run(disc: Discretization, ss: SteadyState, damping: StructuralDamping, case: str,
         kernels: bool, steps: int, dt: float) -> tuple[float, float, int, np.ndarray]:
    """(real-time factor, Newton iterations per step, factorizations, trajectory)."""
    tip = np.array([0.0, 0.0, 1.0]) if case == "1 N tip force" else None
    plant = NonlinearStepper(disc, ss.motion, dt, initial=ss, tip_force=tip, damping=damping,
                             rho_inf=0.5, kernels=kernels)
    na = disc.n_actuators
    cmds = (20.0 * np.random.default_rng(0).standard_normal((steps, na))
            if case.startswith("loop") else None)
    zs = np.empty((steps + 1, plant.integrator.z.size))
    zs[0] = plant.integrator.z
    its = 0
    t0 = time.perf_counter()
    for k in range(steps):
        its += plant.step(None if cmds is None else cmds[k]).iterations
        zs[k + 1] = plant.integrator.z
    wall = time.perf_counter() - t0
    return steps * dt / wall, its / steps, plant.integrator.factorizations, zs


def side_by_side(duration: float, reps: int, dt: float = 1e-3) -> None:
    disc, ss, damping = _setup()
    steps = round(duration / dt)
    _run(disc, ss, damping, "1 N tip force", True, 2, dt)  # compile or load the kernels
    print(f"real-time factor: atr, {disc.n_elements} elements, dt = {dt * 1e3:g} ms, "
          f"{duration:g} s, rho_inf = 0.5, Kelvin-Voigt {damping.anchors}; medians of {reps} "
          f"alternating runs (load average {os.getloadavg()[0]:.2f})")
    print(f"{'case':<32} {'numpy x rt':>11} {'kernels x rt':>13} {'speed-up':>9} "
          f"{'Newton/step':>12} {'factorizations':>15} {'max |dz|/max |z|':>17}")
    for case in CASES:
        rtf: dict[bool, list[float]] = {False: [], True: []}
        info: dict[bool, tuple[float, int, np.ndarray]] = {}
        for _ in range(reps):
            for kernels in (False, True):
                r, it, nf, zs = _run(disc, ss, damping, case, kernels, steps, dt)
                rtf[kernels].append(r)
                info[kernels] = (it, nf, zs)
        old, new = statistics.median(rtf[False]), statistics.median(rtf[True])
        (it_o, nf_o, z_o), (it_n, nf_n, z_n) = info[False], info[True]
        diff = float(np.max(np.abs(z_n - z_o)) / np.max(np.abs(z_o)))
        its = f"{it_o:.2f}" if it_o == it_n else f"{it_o:.2f}/{it_n:.2f}"
        nfs = f"{nf_o}" if nf_o == nf_n else f"{nf_o}/{nf_n}"
        print(f"{case:<32} {old:>11.2f} {new:>13.2f} {new / old:>8.2f}x {its:>12} {nfs:>15} "
              f"{diff:>17.1e}")


def cold_start(reps: int) -> None:
    print(f"\ncold start of the kernels, fresh processes (load average "
          f"{os.getloadavg()[0]:.2f}): numba import, first calls of element_blocks and "
          "problem_residual")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        for label in ["compile (empty cache)"] + ["load from the cache"] * reps:
            out = subprocess.run([sys.executable, "-c", _COLD], env=env, check=True,
                                 capture_output=True, text=True, cwd=cache).stdout.split()
            imp, first = float(out[0]), float(out[1])
            print(f"  {label:<24} numba import {imp:6.3f} s, kernels {first:6.3f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--reps", type=int, default=3, help="alternating repetitions (medians)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start processes")
    args = ap.parse_args()
    side_by_side(args.duration, args.reps)
    if not args.no_cold:
        cold_start(2)


if __name__ == "__main__":
    main()

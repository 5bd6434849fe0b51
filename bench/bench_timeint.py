"""Nonlinear stepper performance: real-time factor, Jacobian reuse, solve_ivp, cost vs N.

Run on one core (the script sets OPENBLAS_NUM_THREADS=1 before importing numpy):

    python bench/bench_timeint.py [--blade atr] [--budget 60] [--quick]

1. Real-time factor of the nonlinear plant (12 elements, Δt = 1 ms, 1 s): at rest, after a
   released tip load, and in a control-loop-like run (a new random u̇a every step), each with
   and without Jacobian reuse.
2. Against scipy ``solve_ivp`` (BDF, Radau) on the same equations written as the ODE
   ẋ = −J_Ẋ(x)⁻¹ R(x, 0, t) with the analytic Jacobian: a smooth flap-load pulse (sin², 50 ms)
   from the steady state, 0.3 s. Errors (energy norm of the deviation from the steady
   state, RMS over 1 ms samples) against a generalized-α reference at Δt/32 (generalized-α
   also at Δt/2 and Δt/4: its work-precision line); solve_ivp's rtol is tightened from 1e-2
   until it is at least as accurate as generalized-α at Δt = 1 ms, and its CPU time at that
   error is interpolated log-log between the bracketing tolerances (a bound when its
   loosest run is already more accurate: Radau's steps are capped at 5 ms, a tenth of the
   pulse). Undamped and with the default damping; a run that exceeds the budget is aborted
   and reported as such.
2b. The sim-node use: a new u̇a held every Δt, so solve_ivp restarts on every interval; same
   error measure and matching.
3. Cost per step vs number of elements (dense vs banded LU).
Times are CPU seconds of this process (time.process_time, one BLAS thread), so that other
load on a shared machine does not distort them; the real-time factor is simulated time over
CPU time.

4. Energy of a 10 s free vibration (ρ∞ = 1, 0.9, 0.5, no structural damping): kinetic +
   strain T + U and the conserved T + U − ω·h, first vs last second.
5. The damping ratio every lower mode gets from the structural damping presets.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from blade_model.blade import Blade, load_blade, packaged_blades
from blade_model.damping import StructuralDamping, tune
from blade_model.energy import energy, jacobi_integral
from blade_model.errors import ConvergenceError
from blade_model.fe import Discretization, discretize
from blade_model.genalpha import GeneralizedAlpha
from blade_model.linear import linearize
from blade_model.nonlinear import BladeProblem, Excitation, LinearCorrection, NonlinearStepper
from blade_model.steady import Loads, SteadyState, root_values, solve_steady


def _disc(blade: Blade, n: int) -> Discretization:
    act = blade.actuators.actuation_matrices(n) if blade.actuators is not None else None
    return discretize(blade, n, actuation=act)


def _tip_load(blade: Blade) -> float:
    """A flap tip force giving a tip deflection of ~1 % of the span without rotation."""
    ei2 = 1.0 / blade.section.flexibility[4, 4]
    return 0.03 * ei2 / blade.span**2


# --------------------------------------------------------------------------- 1. real time


def real_time(blade: Blade, ss: SteadyState, damping: StructuralDamping, dt: float,
              duration: float) -> None:
    disc = ss.disc
    steps = round(duration / dt)
    loaded = solve_steady(disc, ss.motion, Loads(tip_force=np.array([0.0, 0.0,
                                                                     _tip_load(blade)])))
    rng = np.random.default_rng(0)
    na = disc.n_actuators
    print(f"\n1. real-time factor: {blade.name}, {disc.n_elements} elements, dt = {dt * 1e3:g} ms,"
          f" {duration:g} s, rho_inf = 0.5, damping {damping.anchors}")
    print(f"{'case':<34} {'reuse':>6} {'cpu s':>8} {'x real time':>12} {'Newton/step':>12} "
          f"{'factorizations':>15}")
    for case in ("at rest", "released tip load", "loop: new random ua_dot each step"):
        for reuse in (True, False):
            start = loaded if case == "released tip load" else ss
            plant = NonlinearStepper(disc, ss.motion, dt, initial=start, damping=damping,
                                     reuse_jacobian=reuse)
            cmds = 20.0 * rng.standard_normal((steps, na)) if na and case.startswith("loop") \
                else None
            its = 0
            t0 = time.process_time()
            for k in range(steps):
                its += plant.step(None if cmds is None else cmds[k]).iterations
            wall = time.process_time() - t0
            print(f"{case:<34} {'yes' if reuse else 'no':>6} {wall:>8.3f} "
                  f"{duration / wall:>12.2f} {its / steps:>12.2f} "
                  f"{plant.integrator.factorizations:>15d}")


# --------------------------------------------------------------------------- 2. solve_ivp


class _BudgetError(Exception):
    pass


def _ivp_functions(prob: Any, ss: SteadyState, constant_e: bool, budget: float,
                   wall0: float) -> tuple[Callable[..., np.ndarray], Callable[..., np.ndarray]]:
    """Right-hand side ẋ = −E(x)⁻¹ f(x, 0, t) and its Jacobian for solve_ivp (E factored once
    when it is constant); the right-hand side stops the run past ``budget`` wall seconds."""
    z0 = np.zeros(prob.size)
    e_lu = sla.lu_factor(prob.rate_matrix(ss.x, 0.0))

    def rate_lu(x: np.ndarray) -> Any:
        return e_lu if constant_e else sla.lu_factor(prob.rate_matrix(x, 0.0))

    def f(t: float, x: np.ndarray) -> np.ndarray:
        if time.perf_counter() - wall0 > budget:
            raise _BudgetError
        out: np.ndarray = -sla.lu_solve(rate_lu(x), prob.residual(x, z0, t))
        return out

    def jac(t: float, x: np.ndarray) -> np.ndarray:
        out: np.ndarray = -sla.lu_solve(rate_lu(x), prob.state_matrix(x, z0, t))
        return out

    return f, jac


def versus_solve_ivp(blade: Blade, ss: SteadyState, damping: StructuralDamping, label: str,
                     budget: float, dt: float = 1e-3, duration: float = 0.3) -> None:
    disc = ss.disc
    n, na = disc.n_elements, disc.n_actuators
    w0 = np.zeros((n, 6))
    w0[:, 2] = 0.05 * blade.section.mass_per_length * 9.81 * disc.dl  # 0.05 g flap load
    tau = 0.05
    root = root_values(ss.motion)

    def exc(t: float) -> Excitation:
        s = math.sin(math.pi * t / tau) ** 2 if t < tau else 0.0
        return Excitation(s * w0, np.zeros(na), np.zeros(na), root, np.zeros(6))

    damp = damping.with_reference(ss.nodal) if damping.mass_coefficient > 0 else damping
    prob = BladeProblem(disc, exc, damping=damp)
    zero6 = np.zeros(6)
    samples = round(duration / dt)

    def ga(h: float) -> tuple[np.ndarray, float, float]:
        integ = GeneralizedAlpha(prob, h, ss.x, rho_inf=0.5)
        every = round(dt / h)
        out = [ss.x.copy()]
        its = 0
        t0 = time.process_time()
        for k in range(samples * every):
            its += integ.step().iterations
            if (k + 1) % every == 0:
                out.append(integ.z.copy())
        return np.asarray(out), time.process_time() - t0, its / (samples * every)

    x_ref, wall_ref, _ = ga(dt / 32)

    def en(d: np.ndarray) -> np.ndarray:
        return np.array([sum(energy(disc, prob.nodal(r, zero6))) for r in d])

    ref_norm = math.sqrt(float(np.mean(en(x_ref - ss.x))))

    def err(x: np.ndarray) -> float:
        return math.sqrt(float(np.mean(en(x - x_ref)))) / ref_norm

    x_ga, wall_ga, its_ga = ga(dt)
    e_ga = err(x_ga)
    print(f"\n2. versus solve_ivp ({label}): smooth flap-load pulse, {duration:g} s, reference "
          f"generalized-alpha dt/32 ({wall_ref:.1f} s)")
    print(f"generalized-alpha dt = {dt * 1e3:g} ms: {wall_ga:.3f} s cpu, {its_ga:.2f} Newton/step,"
          f" error {e_ga:.3e}")
    scale = prob.scale(ss.x)
    constant_e = not damp.time_constant > 0
    t_eval = np.arange(samples + 1) * dt
    line = [(e_ga, wall_ga)]
    for h in (dt / 2, dt / 4):
        x_h, wall_h, _ = ga(h)
        line.append((err(x_h), wall_h))
        print(f"generalized-alpha dt = {h * 1e3:g} ms: {wall_h:.3f} s cpu, error "
              f"{line[-1][0]:.3e}")
    for method in ("BDF", "Radau"):
        runs: list[tuple[float, float]] = []
        for rtol in (1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
            start = time.process_time()
            wall0 = time.perf_counter()

            f, jac = _ivp_functions(prob, ss, constant_e, budget, wall0)

            try:
                sol = solve_ivp(f, (0.0, duration), ss.x, method=method, jac=jac, rtol=rtol,
                                atol=rtol * scale, t_eval=t_eval, max_step=tau / 10)
            except _BudgetError:
                print(f"  {method:<6} rtol {rtol:.0e}: aborted after the {budget:g} s budget")
                break
            wall = time.process_time() - start
            e = err(sol.y.T) if sol.status == 0 else float("nan")
            print(f"  {method:<6} rtol {rtol:.0e}: {wall:8.3f} s cpu, {sol.nfev:7d} f, "
                  f"{sol.nlu:6d} LU, error {e:.3e}")
            runs.append((e, wall))
            if e <= e_ga:
                break
        print(f"  -> {method}: {_matched(runs, e_ga, wall_ga)}")
        print(f"     {_at_their_error(runs, line)}")


def _at_their_error(runs: list[tuple[float, float]], line: list[tuple[float, float]]) -> str:
    """The other way round: generalized-α's CPU time at the error of solve_ivp's most
    accurate run (the one that matched, or the best it reached), from generalized-α's
    work-precision line (log-log, extrapolated past its ends)."""
    ok = [(e, c) for e, c in runs if math.isfinite(e)]
    if not ok:
        return "no finite solve_ivp run"
    e_t, c_t = min(ok)
    (e0, c0), (e1, c1) = line[-2], line[-1]
    if e_t >= line[0][0]:
        (e0, c0), (e1, c1) = line[0], line[1]
    slope = math.log(c1 / c0) / math.log(e1 / e0)
    c = c0 * (e_t / e0) ** slope
    return (f"at that run's error {e_t:.3e}, generalized-alpha would need {c:.3f} s cpu "
            f"(its dt/1, dt/2, dt/4 line): {c_t / c:.1f}x")


def _matched(runs: list[tuple[float, float]], e_target: float, cpu_target: float) -> str:
    """solve_ivp's CPU time at the target error, interpolated (log-log) between the two runs
    that bracket it, as a ratio to generalized-alpha's; a bound when nothing brackets it."""
    ok = [(e, c) for e, c in runs if math.isfinite(e)]
    below = [r for r in ok if r[0] <= e_target]
    above = [r for r in ok if r[0] > e_target]
    if not below:
        worst = max((c for _, c in ok), default=0.0)
        return (f"never reached generalized-alpha's error {e_target:.3e} "
                f"(> {worst / cpu_target:.1f}x its CPU time; goal >= 10x)")
    e1, c1 = below[0]
    if not above:
        return (f"already below generalized-alpha's error at the loosest tolerance "
                f"({e1:.3e}): at most {c1 / cpu_target:.1f}x its CPU time at matched accuracy "
                "(goal >= 10x)")
    e0, c0 = above[-1]
    w = math.log(e_target / e0) / math.log(e1 / e0)
    c = math.exp((1 - w) * math.log(c0) + w * math.log(c1))
    return (f"at generalized-alpha's error {e_target:.3e}: {c:.3f} s cpu (log-log between "
            f"the bracketing tolerances) = {c / cpu_target:.1f}x slower (goal >= 10x)")


# --------------------------------------------------------------------------- 3. cost vs N


def cost_vs_n(blade: Blade, sizes: tuple[int, ...], dt: float, steps: int) -> None:
    print(f"\n3. cost per step vs elements (released tip load, dt = {dt * 1e3:g} ms, {steps} "
          "steps, no damping)")
    print(f"{'N':>5} {'unknowns':>9} {'solver':>8} {'ms/step':>9} {'Newton/step':>12} "
          f"{'factor ms':>10} {'x real time':>12}")
    times: dict[str, list[float]] = {"dense": [], "banded": []}
    for n in sizes:
        disc = _disc(blade, n)
        ss = solve_steady(disc, blade.motion)
        loaded = solve_steady(disc, blade.motion,
                              Loads(tip_force=np.array([0.0, 0.0, _tip_load(blade)])))
        for solver in ("dense", "banded"):
            plant = NonlinearStepper(disc, blade.motion, dt, initial=loaded, solver=solver)
            its = 0
            t0 = time.process_time()
            for _ in range(steps):
                its += plant.step().iterations
            per = (time.process_time() - t0) / steps
            t1 = time.process_time()
            for _ in range(5):
                plant.problem.factor(plant.integrator.z, plant.integrator.zdot, 0.0, 1.0, 1e3)
            fac = (time.process_time() - t1) / 5
            times[solver].append(per)
            print(f"{n:>5} {12 * n:>9} {solver:>8} {per * 1e3:>9.3f} {its / steps:>12.2f} "
                  f"{fac * 1e3:>10.3f} {dt / per:>12.2f}")
        del ss
    for solver, t in times.items():
        p = math.log(t[-1] / t[0]) / math.log(sizes[-1] / sizes[0])
        print(f"{solver}: time per step ~ N^{p:.2f} between N = {sizes[0]} and {sizes[-1]}")


# --------------------------------------------------------------------------- 4. energy


def energy_trend(blade: Blade, ss: SteadyState, duration: float, dt: float) -> None:
    disc = ss.disc
    tip = _tip_load(blade)
    loaded = solve_steady(disc, ss.motion, Loads(tip_force=np.array([0.0, 0.0, tip])))
    e_ss = sum(energy(disc, ss.nodal))
    j_ss = jacobi_integral(disc, ss.nodal, ss.motion)
    corrected = LinearCorrection.pole_correction(linearize(ss))
    print(f"\n4. free vibration after releasing a {tip:.3g} N flap tip load: {duration:g} s, "
          f"dt = {dt * 1e3:g} ms, no structural damping (energies relative to the steady "
          "state, J); Eq. 15 as discretized, and with the pole correction (LinearCorrection)")
    print(f"{'equations':>10} {'rho_inf':>7} {'T+U first s':>12} {'T+U last s':>11} "
          f"{'J first s (mean)':>17} {'J last s (mean)':>16} {'J change %':>11} "
          f"{'J slope %/s':>12}")
    for label, corr in (("Eq. 15", None), ("corrected", corrected)):
        for rho in (1.0, 0.9, 0.5):
            plant = NonlinearStepper(disc, ss.motion, dt, initial=loaded, rho_inf=rho,
                                     correction=corr)
            es, js, ts = [], [], []
            failed = ""
            for k in range(round(duration / dt)):
                try:
                    plant.step()
                except ConvergenceError:
                    failed = f"  Newton failed at t = {plant.t:.3f} s (the run stops there)"
                    break
                if k % 5 == 0:
                    ts.append(plant.t)
                    es.append(sum(energy(disc, plant.nodal)) - e_ss)
                    js.append(jacobi_integral(disc, plant.nodal, ss.motion, plant.ua) - j_ss)
            e, j, t = np.asarray(es), np.asarray(js), np.asarray(ts)
            first, last = t <= t[0] + 1.0, t >= t[-1] - 1.0
            slope = np.polyfit(t, j, 1)[0]
            print(f"{label:>10} {rho:>7.2f} {e[first].mean():>12.6g} {e[last].mean():>11.6g} "
                  f"{j[first].mean():>17.6g} {j[last].mean():>16.6g} "
                  f"{100 * (j[last].mean() / j[first].mean() - 1):>11.3f} "
                  f"{100 * slope / j[first].mean():>12.4f}{failed}")


def versus_solve_ivp_loop(ss: SteadyState, damping: StructuralDamping,
                          label: str, budget: float, dt: float = 1e-3,
                          duration: float = 0.1) -> None:
    """The sim-node use: a new u̇a every Δt (ZOH); solve_ivp restarts on every interval."""
    disc = ss.disc
    na = disc.n_actuators
    if na == 0:
        print("\n2b. skipped: the blade has no actuators")
        return
    steps = round(duration / dt)
    # higher-harmonic-control-like commands: 1/rev and 2/rev, random phase per channel,
    # sampled and held every Δt (ua amplitude ~ 20 V)
    rng = np.random.default_rng(1)
    rev = float(np.linalg.norm(ss.motion.angular_velocity)) or 2 * np.pi * 10.0
    tk = np.arange(steps)[:, None] * dt
    ph = rng.uniform(0, 2 * np.pi, (2, na))
    cmds = 20.0 * rev * (np.cos(rev * tk + ph[0]) + np.cos(2 * rev * tk + ph[1]))  # V/s
    zero6 = np.zeros(6)

    def plant_run(h: float) -> tuple[np.ndarray, float]:
        plant = NonlinearStepper(disc, ss.motion, h, initial=ss, damping=damping)
        sub = round(dt / h)
        out = [plant.x.copy()]
        t0 = time.process_time()
        for k in range(steps):
            for _ in range(sub):
                plant.step(cmds[k])
            out.append(plant.x.copy())
        return np.asarray(out), time.process_time() - t0

    x_ref, wall_ref = plant_run(dt / 32)
    x_ga, wall_ga = plant_run(dt)
    x_h2, wall_h2 = plant_run(dt / 2)
    x_h4, wall_h4 = plant_run(dt / 4)
    plant = NonlinearStepper(disc, ss.motion, dt, initial=ss, damping=damping)
    prob = plant.problem

    def en(d: np.ndarray) -> np.ndarray:
        return np.array([sum(energy(disc, prob.nodal(r, zero6))) for r in d])

    ref_norm = math.sqrt(float(np.mean(en(x_ref - ss.x))))

    def err(x: np.ndarray) -> float:
        return math.sqrt(float(np.mean(en(x - x_ref)))) / ref_norm

    e_ga = err(x_ga)
    line = [(e_ga, wall_ga), (err(x_h2), wall_h2), (err(x_h4), wall_h4)]
    print(f"\n2b. control-loop inputs ({label}): 1/rev + 2/rev ua_dot held every {dt * 1e3:g} ms, "
          f"{duration:g} s, reference generalized-alpha dt/32 ({wall_ref:.1f} s)")
    for (e_h, c_h), h in zip(line, (dt, dt / 2, dt / 4), strict=True):
        print(f"generalized-alpha dt = {h * 1e3:g} ms: {c_h:.3f} s cpu, error {e_h:.3e}")
    scale = prob.scale(ss.x)
    constant_e = not damping.time_constant > 0
    root = root_values(ss.motion)
    for method in ("BDF", "Radau"):
        runs: list[tuple[float, float]] = []
        for rtol in (1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
            start = time.process_time()
            wall0 = time.perf_counter()
            x = ss.x.copy()
            ua = np.zeros(na)
            xs = [x.copy()]
            try:
                for k in range(steps):
                    t_k, ua_k, uad = k * dt, ua.copy(), cmds[k]
                    plant._excitation = (  # type: ignore[method-assign]
                        lambda t, t_k=t_k, ua_k=ua_k, uad=uad: Excitation(
                            None, ua_k + (t - t_k) * uad, uad, root, zero6))
                    prob.excitation = plant._excitation

                    f, jac = _ivp_functions(prob, ss, constant_e, budget, wall0)

                    sol = solve_ivp(f, (t_k, t_k + dt), x, method=method, jac=jac, rtol=rtol,
                                    atol=rtol * scale)
                    x = sol.y[:, -1].copy()
                    ua = ua_k + dt * uad
                    xs.append(x.copy())
            except _BudgetError:
                print(f"  {method:<6} rtol {rtol:.0e}: aborted after the {budget:g} s budget")
                break
            wall = time.process_time() - start
            e = err(np.asarray(xs))
            print(f"  {method:<6} rtol {rtol:.0e}: {wall:8.3f} s cpu, error {e:.3e}")
            runs.append((e, wall))
            if e <= e_ga:
                break
        print(f"  -> {method}: {_matched(runs, e_ga, wall_ga)}")
        print(f"     {_at_their_error(runs, line)}")


def _part2(blade: Blade, ss: SteadyState, damping: StructuralDamping, budget: float,
           quick: bool) -> None:
    dur = 0.1 if quick else 0.3
    versus_solve_ivp(blade, ss, StructuralDamping(), "no damping", budget, duration=dur)
    versus_solve_ivp(blade, ss, damping, "default damping", budget, duration=dur)
    versus_solve_ivp_loop(ss, StructuralDamping(), "no damping", budget,
                          duration=0.05 if quick else 0.1)
    versus_solve_ivp_loop(ss, damping, "default damping", budget,
                          duration=0.05 if quick else 0.1)


def damping_table(blade: Blade, ss: SteadyState, count: int = 10) -> None:
    """Which modes get which ζ: the damped linearization's ratios for the default preset."""
    from blade_model.damping import damping_ratios
    from blade_model.modal import compute_modes

    lin = linearize(ss)
    undamped = compute_modes(lin)
    print(f"\n5. damping ratios, {blade.name}, {ss.disc.n_elements} elements "
          f"(undamped minimum zeta over all modes: {undamped.damping_ratio.min():.3e})")
    for label, anchors in (("Kelvin-Voigt only, zeta = 0.008 on mode 1", (0,)),
                           ("default: Rayleigh-like, zeta = 0.008 on modes 1 and 4", (0, 3))):
        d = tune(lin, 0.008, anchors)
        m = damping_ratios(lin, d, count)
        print(f"{label} (beta = {d.time_constant:.4g} s, alpha = {d.mass_coefficient:.4g} 1/s):")
        print("  " + "  ".join(f"{c} {w:.4g} rad/s: {z:.4f}" for c, w, z in
                               zip(m.classes, m.frequency_rad_s, m.damping_ratio, strict=True)))


def main() -> None:
    default = "atr" if "atr" in packaged_blades() else "table1"
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--blade", default=default)
    ap.add_argument("--budget", type=float, default=60.0,
                    help="wall-clock budget per solve_ivp run (s)")
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    ap.add_argument("--parts", default="12345", help="which parts to run (default 12345)")
    args = ap.parse_args()
    blade = load_blade(args.blade)
    disc = _disc(blade, 12)
    ss = solve_steady(disc, blade.motion)
    om = blade.motion.angular_velocity
    print(f"blade {blade.name!r}, omega = ({om[0]:g}, {om[1]:g}, {om[2]:g}) rad/s, "
          f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    damping = tune(linearize(ss), 0.008, (0, 3))
    runs: dict[str, Callable[[], None]] = {
        "1": lambda: real_time(blade, ss, damping, 1e-3, 0.2 if args.quick else 1.0),
        "2": lambda: _part2(blade, ss, damping, args.budget, args.quick),
        "3": lambda: cost_vs_n(blade, (12, 24, 48) if args.quick else (12, 24, 48, 96, 192),
                               1e-3, 50 if args.quick else 200),
        "4": lambda: energy_trend(blade, ss, 2.0 if args.quick else 10.0, 1e-3),
        "5": lambda: damping_table(blade, ss),
    }
    for part in args.parts:
        runs[part]()


if __name__ == "__main__":
    main()

"""`blade simulate`: offline time simulation of the nonlinear or the linear (ZOH) plant."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blade_model.blade import Blade, load_blade, packaged_blades
from blade_model.damping import StructuralDamping, tune
from blade_model.discrete import linear_stepper
from blade_model.energy import deformed_line, energy
from blade_model.errors import BladeError, BladeFileError, ConvergenceError
from blade_model.fe import Discretization, discretize
from blade_model.linear import linearize
from blade_model.nonlinear import LinearCorrection, NonlinearStepper
from blade_model.steady import Loads, SteadyState, solve_steady

from .common import (
    DAMPING_RATIO,
    POSITIVE,
    UNIT,
    Subcommands,
    error,
    positive_int,
    print_json,
    vector3,
)

FloatArray = NDArray[np.float64]


def default_blade() -> str:
    """``atr`` once it is packaged, else ``table1``."""
    return "atr" if "atr" in packaged_blades() else "table1"


def _anchors(text: str) -> tuple[int | str, ...]:
    out: list[int | str] = []
    for part in text.split(","):
        p = part.strip()
        out.append(int(p) if p.isdigit() else p)
    if len(out) not in (1, 2) or any(p == "" for p in out):
        msg = f"expected one or two mode indices or labels like 0,3 or bf1,tors1, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return tuple(out)


def register(sub: Subcommands) -> None:
    """Add `blade simulate` to the `blade` parser."""
    p = sub.add_parser(
        "simulate", help="time simulation: nonlinear plant (generalized-alpha) or linear ZOH",
        description="Simulate the blade from its rotating steady state. A tip load is applied "
        "suddenly at t = 0 (dead load, b frame), or released at t = 0 with --release. "
        "The nonlinear plant integrates Eq. (15) with generalized-alpha; the linear plant "
        "steps the exact ZOH discretization of Eq. (19). Both carry the same damping: "
        "Kelvin-Voigt (blade_model.damping, --zeta on the anchor modes) or modal (pole "
        "correction, --zeta on every mode: the sim loop's plants).")
    p.add_argument("blade", metavar="BLADE", nargs="?", default=None,
                   help=f"blade YAML file or packaged name (default: {default_blade()})")
    p.add_argument("--duration", type=POSITIVE, default=1.0, metavar="S",
                   help="simulated time (s, default 1)")
    p.add_argument("--dt", type=POSITIVE, default=1e-3, metavar="DT",
                   help="time step (s, default 0.001)")
    p.add_argument("--rho-inf", type=UNIT, default=0.5, metavar="R",
                   help="generalized-alpha spectral radius at infinity, 0..1 (1 = trapezoidal "
                   "rule; default 0.5)")
    p.add_argument("--plant", choices=("nonlinear", "linear"), default="nonlinear")
    p.add_argument("--elements", type=positive_int, help="number of finite elements "
                   "(default: the blade file's)")
    p.add_argument("--omega", type=vector3, metavar="WX,WY,WZ",
                   help="root angular velocity, b frame (rad/s); overrides the file's")
    p.add_argument("--root-velocity", type=vector3, metavar="VX,VY,VZ",
                   help="root velocity, b frame (m/s); overrides the file's")
    p.add_argument("--tip-force", type=vector3, default=np.zeros(3), metavar="FX,FY,FZ",
                   help="dead tip force, b frame (N), applied at t = 0")
    p.add_argument("--tip-moment", type=vector3, default=np.zeros(3), metavar="MX,MY,MZ",
                   help="dead tip moment, b frame (N m), applied at t = 0")
    p.add_argument("--release", action="store_true",
                   help="start from the steady state under the tip load and remove it at t = 0")
    p.add_argument("--zeta", type=DAMPING_RATIO, default=0.008,
                   help="structural damping ratio on the anchor modes (kelvin-voigt) or on "
                   "every mode (modal); default 0.008; 0: none")
    p.add_argument("--damping", choices=("kelvin-voigt", "modal"), default="kelvin-voigt",
                   help="kelvin-voigt: strain-rate damping tuned on --damping-anchors (Eq. 15 "
                   "as discretized otherwise); modal: every pole of the linearization moved "
                   "to the imaginary axis and then to --zeta, in the nonlinear equations too "
                   "(nonlinear.LinearCorrection; no growth from the discretization's damping "
                   "errors even with --zeta 0 and --rho-inf 0.9)")
    p.add_argument("--damping-anchors", type=_anchors, default=(0, 3), metavar="I[,J]",
                   help="modes that get exactly --zeta: one (Kelvin-Voigt only) or two "
                   "(Rayleigh-like), indices in frequency order or labels (default 0,3)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-o", "--output", metavar="FILE.npz",
                   help="write t, x, energy, tip displacement, iterations to an .npz file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=cmd_simulate)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run `blade simulate`; returns the exit code (2: bad input, 1: no convergence)."""
    try:
        return _simulate(args)
    except BladeFileError as exc:
        return error(str(exc), 2)
    except ValueError as exc:
        return error(str(exc), 2)
    except (ConvergenceError, BladeError) as exc:
        return error(str(exc), 1)


def _disc(blade: Blade, elements: int | None) -> Discretization:
    n = blade.elements if elements is None else elements
    act = blade.actuators.actuation_matrices(n) if blade.actuators is not None else None
    return discretize(blade, n, actuation=act)


class _Progress:
    """A plain-text progress bar on stderr, shown once a run has taken more than a second."""

    def __init__(self, enabled: bool, duration: float) -> None:
        self.enabled = enabled
        self.duration = duration
        self.last = 0.0

    def __call__(self, k: int, steps: int, t: float, wall: float) -> None:
        if not self.enabled or wall < 1.0:
            return
        tty = sys.stderr.isatty()
        # a terminal gets a redrawn bar (5 per second), a log one line per 10 %
        if k < steps and (wall - self.last < 0.2 if tty else
                          int(10 * k / steps) == int(10 * (k - 1) / steps)):
            return
        self.last = wall
        frac = k / steps
        bar = "#" * int(30 * frac)
        rtf = t / wall if wall > 0 else float("inf")
        head = "\r" if tty else ""
        tail = "" if tty and k < steps else "\n"
        sys.stderr.write(f"{head}simulate [{bar:<30}] {100 * frac:5.1f} % t = {t:.3f}/"
                         f"{self.duration:.3f} s, {rtf:.2f}x real time{tail}")
        sys.stderr.flush()


def _simulate(args: argparse.Namespace) -> int:
    blade = load_blade(args.blade or default_blade())
    disc = _disc(blade, args.elements)
    motion = blade.motion.replace(args.omega, args.root_velocity)
    loads = Loads(tip_force=args.tip_force, tip_moment=args.tip_moment)
    ss = solve_steady(disc, motion)
    lin = linearize(ss)
    if args.zeta < 0 or args.zeta >= 1:
        return error(f"--zeta must be in [0, 1), got {args.zeta}")
    correction = None
    if args.damping == "modal":
        damping = StructuralDamping()
        correction = LinearCorrection.pole_correction(lin, args.zeta)
    else:
        damping = tune(lin, args.zeta, args.damping_anchors) if args.zeta > 0 \
            else StructuralDamping()
    start = solve_steady(disc, motion, loads) if args.release else ss
    steps = max(1, round(args.duration / args.dt))
    progress = _Progress(not args.no_progress, steps * args.dt)
    zero6 = np.zeros(6)
    na = disc.n_actuators
    ts = np.arange(steps + 1) * args.dt
    xs = np.empty((steps + 1, disc.n_unknowns))
    es = np.empty(steps + 1)
    tips = np.empty((steps + 1, 3))
    iters = np.zeros(steps, dtype=np.int64)
    ua0 = np.zeros(na)

    nodals = np.empty((steps + 1, disc.n_elements + 1, 12))

    def record(k: int, x: FloatArray, nodal: FloatArray) -> None:
        xs[k] = x
        nodals[k] = nodal

    wall0 = time.perf_counter()
    if args.plant == "nonlinear":
        tip_f = None if args.release else args.tip_force
        tip_m = None if args.release else args.tip_moment
        plant = NonlinearStepper(disc, motion, args.dt, initial=start, tip_force=tip_f,
                                 tip_moment=tip_m, damping=damping, rho_inf=args.rho_inf,
                                 correction=correction)
        record(0, plant.x, plant.nodal)
        wall0 = time.perf_counter()
        for k in range(steps):
            rep = plant.step()
            iters[k] = rep.iterations
            record(k + 1, plant.x, plant.nodal)
            progress(k + 1, steps, (k + 1) * args.dt, time.perf_counter() - wall0)
    else:
        lp, _ = linear_stepper(lin, args.dt, damping=damping, tip_load_inputs=True,
                               correction=correction)
        n_in = lp.system.Bd.shape[1]
        u = np.zeros(n_in)
        if not args.release:
            u[n_in - 6:n_in - 3] = args.tip_force
            u[n_in - 3:] = args.tip_moment
        lp.s[: lin.n_x] = start.x - ss.x

        def nodal_of(dx: FloatArray) -> FloatArray:
            return np.asarray(ss.nodal + _perturbation_nodal(disc, dx, zero6))

        record(0, ss.x + lp.s[: lin.n_x], nodal_of(lp.s[: lin.n_x]))
        wall0 = time.perf_counter()
        for k in range(steps):
            lp.step(u)
            dx = lp.s[: lin.n_x]
            record(k + 1, ss.x + dx, nodal_of(dx))
            progress(k + 1, steps, (k + 1) * args.dt, time.perf_counter() - wall0)
    wall = time.perf_counter() - wall0
    for k in range(steps + 1):  # post-processing, outside the timed loop
        t_, u_ = energy(disc, nodals[k])
        es[k] = t_ + u_
        tips[k] = deformed_line(disc, nodals[k], ua0).displacement[-1]
    summary: dict[str, Any] = {
        "steps": steps,
        "wall_time_s": wall,
        "real_time_factor": steps * args.dt / wall if wall > 0 else float("inf"),
        "newton_iterations_mean": float(iters.mean()) if args.plant == "nonlinear" else 0.0,
        "energy": [float(es[0]), float(es[-1])],
    }
    if args.output:
        np.savez(args.output, t=ts, x=xs, energy=es, tip_displacement=tips,
                 newton_iterations=iters, blade=blade.name, plant=args.plant, dt=args.dt,
                 rho_inf=args.rho_inf, damping_time_constant=damping.time_constant,
                 damping_mass_coefficient=damping.mass_coefficient,
                 steady_x=ss.x, steady_nodal=ss.nodal)
    if args.json:
        print_json(summary)
        return 0
    _print_summary(blade, ss, args, damping, summary, tips)
    return 0


def _perturbation_nodal(disc: Discretization, dx: FloatArray, zero6: FloatArray) -> FloatArray:
    from blade_model.fe import nodal_values

    return np.asarray(nodal_values(disc, dx, zero6, zero6), dtype=float)


def _print_summary(blade: Blade, ss: SteadyState, args: argparse.Namespace,
                   damping: StructuralDamping, summary: dict[str, Any],
                   tips: FloatArray) -> None:
    om = ss.motion.angular_velocity
    print(f"{blade.name}: {ss.disc.n_elements} elements, omega = ({om[0]:g}, {om[1]:g}, "
          f"{om[2]:g}) rad/s, {args.plant} plant, dt = {args.dt:g} s, rho_inf = "
          f"{args.rho_inf:g}")
    if args.damping == "modal":
        print(f"damping: modal, pole-corrected, zeta = {args.zeta:g} on every mode")
    elif damping.enabled:
        print(f"damping: zeta = {args.zeta:g} on {', '.join(damping.anchors)} (Kelvin-Voigt "
              f"beta = {damping.time_constant:.4g} s, relative-velocity alpha = "
              f"{damping.mass_coefficient:.4g} 1/s)")
    else:
        print("damping: none")
    print(f"{summary['steps']} steps in {summary['wall_time_s']:.3f} s wall "
          f"({summary['real_time_factor']:.2f}x real time), Newton iterations per step "
          f"{summary['newton_iterations_mean']:.2f}")
    e0, e1 = summary["energy"]
    print(f"kinetic + strain energy: {e0:.6g} J -> {e1:.6g} J")
    print(f"tip displacement (b frame, m): start ({tips[0, 0]:.4g}, {tips[0, 1]:.4g}, "
          f"{tips[0, 2]:.4g}), end ({tips[-1, 0]:.4g}, {tips[-1, 1]:.4g}, {tips[-1, 2]:.4g})")
    if args.output:
        print(f"wrote {args.output}")

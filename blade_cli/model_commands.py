"""`blade modes`, `blade steady`, `blade validate`: the physics core from the command line."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from blade_model.blade import Blade, load_blade
from blade_model.errors import BladeError, BladeFileError, ConvergenceError
from blade_model.fe import discretize
from blade_model.linear import linearize
from blade_model.modal import compute_modes
from blade_model.steady import Loads, SteadyState, solve_steady
from blade_model.validation import table2, table3, table4_paper

from .common import Subcommands, error, positive_int, print_json, vector3


def register(sub: Subcommands) -> None:
    """Add the model subcommands to the `blade` parser."""
    p = sub.add_parser("modes", help="eigen-frequencies and damping of a blade about its "
                       "steady state")
    _blade_args(p)
    p.add_argument("--count", type=positive_int, default=12,
                   help="number of modes to list (default 12)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("steady", help="steady state (internal forces, velocities, "
                       "displacements) along the span")
    _blade_args(p)
    p.add_argument("--tip-force", type=vector3, default=np.zeros(3), metavar="FX,FY,FZ",
                   help="dead tip force, b frame (N)")
    p.add_argument("--tip-moment", type=vector3, default=np.zeros(3), metavar="MX,MY,MZ",
                   help="dead tip moment, b frame (N m)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_steady)

    p = sub.add_parser("validate", help="the paper's validation tables side by side with ours")
    p.add_argument("--elements", type=positive_int, default=10,
                   help="elements of the 'present' column (default 10, as the paper)")
    p.add_argument("--converged-elements", type=positive_int, default=160,
                   help="elements of the converged column (default 160)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_validate)


def _blade_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("blade", metavar="BLADE",
                   help="blade YAML file, or a packaged blade name (e.g. table1)")
    p.add_argument("--elements", type=positive_int, help="number of finite elements "
                   "(default: the blade file's)")
    p.add_argument("--omega", type=vector3, metavar="WX,WY,WZ",
                   help="root angular velocity, b frame (rad/s); overrides the file's motion. "
                   "Write --omega=-1,0,0 for a leading minus")
    p.add_argument("--root-velocity", type=vector3, metavar="VX,VY,VZ",
                   help="root velocity, b frame (m/s); overrides the file's motion")


def _steady(args: argparse.Namespace, loads: Loads | None = None) -> tuple[Blade, SteadyState]:
    blade = load_blade(args.blade)
    disc = discretize(blade, args.elements)
    motion = blade.motion.replace(args.omega, args.root_velocity)
    return blade, solve_steady(disc, motion, loads)


def _guard(func: Any, args: argparse.Namespace) -> int:
    try:
        code: int = func(args)
    except BladeFileError as exc:
        return error(str(exc), 2)
    except ConvergenceError as exc:
        return error(str(exc), 1)
    except BladeError as exc:
        return error(str(exc), 1)
    return code


def cmd_modes(args: argparse.Namespace) -> int:
    """Run `blade modes`; returns the exit code."""
    return _guard(_modes, args)


def cmd_steady(args: argparse.Namespace) -> int:
    """Run `blade steady`; returns the exit code."""
    return _guard(_steady_cmd, args)


def cmd_validate(args: argparse.Namespace) -> int:
    """Run `blade validate`; returns the exit code."""
    return _guard(_validate, args)


def _modes(args: argparse.Namespace) -> int:
    blade, ss = _steady(args)
    modes = compute_modes(linearize(ss), args.count)
    rows = [
        {"class": c, "frequency_rad_s": float(w), "frequency_hz": float(f),
         "damping_ratio": float(z)}
        for c, w, f, z in zip(modes.classes, modes.frequency_rad_s, modes.frequency_hz,
                              modes.damping_ratio, strict=True)
    ]
    if args.json:
        print_json({"blade": blade.name, "elements": ss.disc.n_elements, "modes": rows,
                    "steady_state": {"iterations": ss.iterations, "residual": ss.residual}})
        return 0
    om, v = ss.motion.angular_velocity, ss.motion.root_velocity
    print(f"{blade.name}: {ss.disc.n_elements} elements, omega = {_fmt(om)} rad/s, "
          f"v = {_fmt(v)} m/s")
    print(f"steady state: {ss.iterations} Newton iterations, residual {ss.residual:.2e}")
    print(f"{'#':>3} {'class':<7} {'rad/s':>12} {'Hz':>11} {'damping':>11}")
    for i, r in enumerate(rows, 1):
        print(f"{i:>3} {r['class']:<7} {r['frequency_rad_s']:>12.5g} {r['frequency_hz']:>11.5g} "
              f"{r['damping_ratio']:>11.3e}")
    return 0


def _fmt(v: np.ndarray[Any, Any]) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _steady_cmd(args: argparse.Namespace) -> int:
    loads = Loads(tip_force=args.tip_force, tip_moment=args.tip_moment)
    blade, ss = _steady(args, loads)
    line = ss.reference_line()
    nodes = [
        {"s": float(ss.disc.s[j]), "F": ss.nodal[j, 0:3], "M": ss.nodal[j, 3:6],
         "V": ss.nodal[j, 6:9], "Omega": ss.nodal[j, 9:12], "u": line.displacement[j],
         "rotation_matrix": line.rotation[j]}
        for j in range(ss.disc.n_elements + 1)
    ]
    if args.json:
        print_json({"blade": blade.name, "nodes": nodes,
                    "steady_state": {"iterations": ss.iterations, "residual": ss.residual}})
        return 0
    print(f"{blade.name}: {ss.disc.n_elements} elements; {ss.iterations} Newton iterations "
          f"({ss.continuation_steps} load step(s)), residual {ss.residual:.2e}")
    print("F, M: B frame (N, N m); V, Omega: B frame (m/s, rad/s); u: b frame (m)")
    head = ("s", "F1", "F2", "F3", "M1", "M2", "M3", "V1", "V2", "V3", "Om1", "Om2", "Om3",
            "u1", "u2", "u3")
    print(" ".join(f"{h:>10}" for h in head))
    for nd in nodes:
        vals = [nd["s"], *nd["F"], *nd["M"], *nd["V"], *nd["Omega"], *nd["u"]]
        print(" ".join(f"{x:>10.4g}" for x in vals))
    return 0


def _validate(args: argparse.Namespace) -> int:
    rows = table2(args.elements, args.converged_elements)
    t3 = table3()
    t4 = _table4()
    if args.json:
        print_json({
            "table2": [
                {"case": r.case, "mode": r.mode, "paper_present": r.paper_present,
                 "paper_exact": r.paper_exact, "ours": r.ours,
                 "diff_present_pct": r.diff_present_pct, "ours_converged": r.ours_converged,
                 "converged_elements": r.converged_elements, "diff_exact_pct": r.diff_exact_pct}
                for r in rows],
            "table3": [
                {"omega_rad_s": r.omega, "index": r.index, "class": r.paper_class,
                 "paper_rad_s": r.paper, "ours_rad_s": r.ours_same_class,
                 "diff_pct": r.diff_pct, "ours_class_at_index": r.ours_class_at_index,
                 "ours_rad_s_at_index": r.ours_at_index} for r in t3],
            "table4": t4,
        })
        return 0
    _print_table2(rows, args.elements, args.converged_elements)
    _print_table3(t3)
    _print_table4(t4)
    return 0


def _print_table2(rows: list[Any], n: int, nc: int) -> None:
    print("Table 2 — blade structural frequencies (rad/s), Table 1 blade")
    print(f"{'mode':<10} {'paper ' + str(n) + ' el.':>12} {'ours ' + str(n) + ' el.':>12} "
          f"{'diff %':>8} | {'exact':>8} {'ours ' + str(nc) + ' el.':>13} {'diff %':>8}")
    case = ""
    for r in rows:
        if r.case != case:
            case = r.case
            print(f"-- {case}")
        print(f"{r.mode:<10} {r.paper_present:>12.4g} {r.ours:>12.5g} "
              f"{r.diff_present_pct:>8.3f} | {r.paper_exact:>8.4g} {r.ours_converged:>13.5g} "
              f"{r.diff_exact_pct:>8.3f}")
    worst_p = max(abs(r.diff_present_pct) for r in rows)
    worst_e = max(abs(r.diff_exact_pct) for r in rows)
    print(f"worst |diff|: {worst_p:.3f} % against the paper's {n}-element model, "
          f"{worst_e:.3f} % against the exact values at {nc} elements")


def _print_table3(t3: list[Any]) -> None:
    print("\nTable 3 — ATR-equivalent blade, 12 elements (rad/s); 0 rad/s fitted, "
          "72 rad/s is the independent check")
    print(f"{'#':>3} {'class':<6} {'paper 0':>9} {'ours 0':>9} {'diff %':>7} | "
          f"{'class':<6} {'paper 72':>9} {'ours 72':>9} {'diff %':>7} {'ours #n at 72':>15}")
    zero = [r for r in t3 if r.omega == 0.0]
    rot = [r for r in t3 if r.omega != 0.0]
    for a, b in zip(zero, rot, strict=True):
        print(f"{a.index:>3} {a.paper_class:<6} {a.paper:>9.2f} {a.ours_same_class:>9.2f} "
              f"{a.diff_pct:>7.2f} | {b.paper_class:<6} {b.paper:>9.2f} "
              f"{b.ours_same_class:>9.2f} {b.diff_pct:>7.2f} "
              f"{b.ours_class_at_index + ' ' + format(b.ours_at_index, '.1f'):>15}")


def _table4() -> list[dict[str, Any]]:
    from blade_model.blade import load_blade as _load
    from blade_model.control import design
    from blade_model.plant import build_plant

    des = design(build_plant(_load("atr")))
    paper = table4_paper()
    return [{"class": c, "frequency_hz": float(f / (2 * np.pi)), "damping_ratio": float(z),
             "continuous_damping_ratio": float(zc), "paper_damping_ratio": paper.get(c)}
            for c, f, z, zc in zip(des.kept.classes, des.closed_loop_freq,
                                   des.closed_loop_damping, des.continuous_damping, strict=True)]


def _print_table4(t4: list[dict[str, Any]]) -> None:
    print("\nTable 4 — closed-loop damping, 13-mode model at 72 rad/s (blade design atr)")
    print(f"{'class':<7} {'Hz':>8} {'ours (1 kHz)':>13} {'ours (cont.)':>13} {'paper':>8}")
    for r in t4:
        pz = "" if r["paper_damping_ratio"] is None else f"{r['paper_damping_ratio']:.4f}"
        print(f"{r['class']:<7} {r['frequency_hz']:>8.2f} {r['damping_ratio']:>13.4f} "
              f"{r['continuous_damping_ratio']:>13.4f} {pz:>8}")

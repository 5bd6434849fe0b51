"""`blade design` and `blade controllability`: control design on the actuated blade."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from blade_model.blade import load_blade
from blade_model.control import (
    DesignParameters,
    controllability,
    design,
)
from blade_model.designfile import save_design
from blade_model.errors import BladeError
from blade_model.plant import build_plant
from blade_model.sampled_loop import UnstableLoopError
from blade_model.validation import table4_paper

from .common import (
    DAMPING_RATIO,
    EXIT_UNSTABLE,
    POSITIVE,
    Subcommands,
    error,
    nonneg_int,
    positive_int,
    print_json,
    vector3,
)


def _sweep(text: str) -> np.ndarray[Any, Any]:
    try:
        lo, hi, n = text.split(":")
        values = np.linspace(float(lo), float(hi), int(n))
    except ValueError:
        msg = f"expected START:STOP:COUNT like 0:72:13, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if values.size < 1:
        msg = f"COUNT must be >= 1 in {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return values


def register(sub: Subcommands) -> None:
    """Add `design` and `controllability`."""
    p = sub.add_parser("design", help="LQR + Kalman design on the reduced modal model; "
                       "closed-loop damping and spillover")
    p.add_argument("blade", nargs="?", default="atr", metavar="BLADE",
                   help="blade file or packaged name with actuators (default: atr)")
    p.add_argument("--modes", type=positive_int, default=13, help="modes kept (default 13)")
    p.add_argument("--rate", type=POSITIVE, default=1000.0, metavar="HZ",
                   help="loop rate of the discrete design (default 1000)")
    p.add_argument("--omega", type=vector3, metavar="WX,WY,WZ",
                   help="rotor angular velocity (rad/s); default: the blade file's")
    p.add_argument("--structural-damping", type=DAMPING_RATIO, default=0.0, metavar="Z",
                   help="modal damping ratio of the plant/design model after pole correction "
                   "(default 0 as the paper; 0.008 is a realistic preset)")
    p.add_argument("--sensor-filter", default=None, metavar="SPEC",
                   help="anti-aliasing filter in front of the sampler: none or "
                   "butterworth:ORDER:CORNER_HZ (default: the blade file's sensors.anti_alias)")
    p.add_argument("--controller-modes", type=positive_int, default=None, metavar="N",
                   help="modes in the controller's model (default: the design modes when "
                   "that controller is stable on the full plant, else every mode)")
    p.add_argument("--delay-steps", type=nonneg_int, default=0, metavar="D",
                   help="loop delay in control periods that the design accounts for (the "
                   "commands in flight enter the LQR state; realtime loops need D >= 1; "
                   "default 0, lockstep)")
    p.add_argument("--allow-unstable", action="store_true",
                   help="write the design file even when its sampled closed loop on the full "
                   "plant is unstable (the command exits 3 otherwise)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("-o", "--output", metavar="DESIGN_FILE",
                   help="write the design file (.npz) the nodes load")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("controllability", help="PBH modal controllability per mode and "
                       "station, swept over rotor speed (Fig. 8)")
    p.add_argument("blade", nargs="?", default="atr", metavar="BLADE")
    p.add_argument("--omega-sweep", type=_sweep, default=_sweep("0:72:13"),
                   metavar="START:STOP:COUNT", help="rotor speeds about b3 (rad/s)")
    p.add_argument("--modes", type=positive_int, default=8, help="modes listed (default 8)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_controllability)


def cmd_design(args: argparse.Namespace) -> int:
    """Run `blade design`; returns the exit code."""
    try:
        return _design(args)
    except (BladeError, ValueError) as exc:
        return error(str(exc))


def _design(args: argparse.Namespace) -> int:
    blade = load_blade(args.blade)
    omega = None if args.omega is None else (float(args.omega[0]), float(args.omega[1]),
                                             float(args.omega[2]))
    params = DesignParameters(modes=args.modes, rate_hz=args.rate, omega=omega,
                              structural_damping=args.structural_damping,
                              sensor_filter=args.sensor_filter,
                              controller_modes=args.controller_modes,
                              delay_steps=args.delay_steps)
    t0 = time.perf_counter()
    plant = build_plant(blade, None if omega is None else np.array(omega))
    des = design(plant, params)
    elapsed = time.perf_counter() - t0
    full = des.stability["linear"]
    unstable = None if full.stable else UnstableLoopError(full)
    worst_zeta = full.worst_damping_ratio
    ctrl = controllability(plant, args.modes)
    kept = des.kept
    paper4 = table4_paper()
    closed = [{"class": c, "frequency_hz": float(f / (2 * np.pi)), "damping_ratio": float(z),
               "continuous_damping_ratio": float(zc), "paper_damping_ratio": paper4.get(c)}
              for c, f, z, zc in zip(kept.classes, des.closed_loop_freq,
                                     des.closed_loop_damping, des.continuous_damping,
                                     strict=True)]
    opened = [{"class": c, "frequency_hz": float(f), "damping_ratio": params.structural_damping,
               "uncorrected_damping_ratio": float(z)}
              for c, f, z in zip(kept.classes, kept.frequency_hz, kept.damping_ratio,
                                 strict=True)]
    ctrl_rows = [{"class": c, "measure": float(m), "per_station": ps.tolist()}
                 for c, m, ps in zip(ctrl.classes, ctrl.measure, ctrl.per_station, strict=True)]
    written = bool(args.output) and (unstable is None or args.allow_unstable)
    if written:
        try:
            save_design(des, blade, args.output)
        except OSError as exc:
            return error(f"cannot write design file {args.output}: {exc.strerror}")
    code = EXIT_UNSTABLE if unstable is not None and not args.allow_unstable else 0
    if args.json:
        print_json({"blade": blade.name, "digest": des.digest, "rate_hz": params.rate_hz,
                    "structural_damping": params.structural_damping,
                    "closed_loop": closed, "open_loop": opened,
                    "sensor_filter": "none" if des.filter is None else des.filter.spec,
                    "controller_modes": des.controller_modes,
                    "controller_modes_why": des.why,
                    "worst_spillover_damping_ratio": worst_zeta,
                    "spillover": {"frequency_hz": full.frequency_hz, "stable": full.stable,
                                  "states": full.n_states, "growth_rate": full.growth_rate,
                                  "mode": full.mode},
                    "stability": {k: v.as_dict() for k, v in des.stability.items()},
                    "controllability": ctrl_rows, "design_time_s": elapsed,
                    "output": args.output if written else None})
        if unstable is not None:
            print(f"blade design: {unstable}", file=sys.stderr)
        return code
    om = plant.omega
    filt = "no anti-aliasing filter" if des.filter is None else des.filter.describe()
    print(f"{blade.name}: {args.modes} design modes + {plant.layout.n_actuators} ua states, "
          f"discrete at {params.rate_hz:g} Hz, omega = {om[2]:g} rad/s, "
          f"structural damping {params.structural_damping:g}, {filt}; design {elapsed:.2f} s")
    print(f"controller model: {des.why}")
    print(f"{'mode':<7} {'Hz':>8} {'open zeta':>10} {'closed':>8} {'contin.':>8} "
          f"{'paper T4':>9} {'ctrl. measure':>14}")
    for o, c, r in zip(opened, closed, ctrl_rows, strict=True):
        pz = "" if c["paper_damping_ratio"] is None else f"{c['paper_damping_ratio']:.4f}"
        print(f"{o['class']:<7} {o['frequency_hz']:>8.2f} {o['uncorrected_damping_ratio']:>10.2e} "
              f"{c['damping_ratio']:>8.4f} {c['continuous_damping_ratio']:>8.4f} {pz:>9} "
              f"{r['measure']:>14.3e}")
    for st in des.stability.values():
        print(f"closed loop: {st.describe()}")
    print(f"worst damping ratio on the full plant {worst_zeta:.5f} at "
          f"{full.worst_damping_frequency_hz:.1f} Hz (the paper's continuous controller: "
          "-0.0021)")
    print(f"design digest {des.digest[:16]}" + (f", written to {args.output}"
                                                 if written else ""))
    if unstable is not None:
        print(f"blade design: {unstable}" + ("" if args.allow_unstable or not args.output
                                             else f"; {args.output} not written"),
              file=sys.stderr)
    return code


def cmd_controllability(args: argparse.Namespace) -> int:
    """Run `blade controllability`; returns the exit code."""
    try:
        return _controllability(args)
    except (BladeError, ValueError) as exc:
        return error(str(exc))


def _speeds(values: list[float]) -> str:
    return ", ".join(f"{v:g}" for v in values)


def _controllability(args: argparse.Namespace) -> int:
    blade = load_blade(args.blade)
    table: dict[str, dict[str, list[Any]]] = {}
    order: list[str] = []
    present: dict[str, list[float]] = {}  # the speeds at which a class is among the modes
    for om in args.omega_sweep:
        c = controllability(build_plant(blade, np.array([0.0, 0.0, om])), args.modes)
        for cls, m, ps in zip(c.classes, c.measure, c.per_station, strict=True):
            if cls not in table:
                table[cls] = {"measure": [], "per_station": []}
                order.append(cls)
            table[cls]["measure"].append(float(m))
            table[cls]["per_station"].append(ps.tolist())
            present.setdefault(cls, []).append(float(om))
    omegas = [float(x) for x in args.omega_sweep]
    complete = [cls for cls in order if len(table[cls]["measure"]) == len(omegas)]
    # A mode whose frequency crosses another's over the sweep is among the first --modes
    # modes at some speeds only: a column would have holes, so it is left out, and said so.
    dropped: list[dict[str, Any]] = [{"class": cls, "omega_present": present[cls],
                "omega_absent": [om for om in omegas if om not in present[cls]]}
               for cls in order if cls not in complete]
    if args.json:
        print_json({"blade": blade.name, "omega": omegas, "n_modes": args.modes,
                    "modes": [{"class": cls, **table[cls]} for cls in complete],
                    "dropped": dropped})
        return 0
    for d in dropped:
        print(f"note: {d['class']} is among the first {args.modes} modes at omega "
              f"{_speeds(d['omega_present'])} rad/s only (another mode takes its place at "
              f"{_speeds(d['omega_absent'])}): left out of the table; raise --modes to "
              f"include it", file=sys.stderr)
    print(f"{blade.name}: modal controllability (modal amplitude in sqrt(J) at full voltage)")
    print(f"{'omega':>6} " + " ".join(f"{cls:>9}" for cls in complete))
    for i, om in enumerate(omegas):
        print(f"{om:>6.1f} " + " ".join(f"{table[cls]['measure'][i]:>9.2e}" for cls in complete))
    print("\nper station at the last speed (root = station 1), normalized to each mode's max:")
    for cls in complete:
        ps = np.array(table[cls]["per_station"][-1])
        print(f"{cls:<7}" + " ".join(f"{x:6.3f}" for x in ps / ps.max()))
    return 0

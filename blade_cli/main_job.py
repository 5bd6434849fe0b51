"""`blade main-job`: the project's main job, one command.

Designs the controller for the packaged ATR-equivalent blade, runs the loop open and closed
(lockstep; the three ROS 2 nodes and the recorder talk over DDS, on one executor in one
process for speed — `--processes` runs them as separate processes); an identification
run, the closed loop with a known excitation (the dither, :data:`IDENTIFICATION_DITHER`)
added to the commands, identified input–output from it into its own report
(`--no-identification-run` skips it); then the modal damping of the open- and closed-loop
recordings and the main report, which links the identification report (a report links the
reports in its folder's subfolders). Each step is the public `blade` subcommand, run as a
child process, so the job is exactly what a user can do by hand:

    blade design --structural-damping Z -o OUT/design.npz
    blade loop --design OUT/design.npz --open-loop --duration S --record OUT/open --in-process
    blade loop --design OUT/design.npz --duration S --record OUT/closed --in-process
    blade loop --design OUT/design.npz --duration S --dither 350@8-320/0.4 \
        --record OUT/identification --in-process
    blade analyze OUT/identification --design OUT/design.npz -o OUT/report/identification
    blade analyze OUT/closed --baseline OUT/open --design OUT/design.npz -o OUT/report
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from .common import DAMPING_RATIO, POSITIVE, Subcommands, error

#: The identification run's dither: 350 V RMS per channel, 8-320 Hz, tilt 0.4 (from 60 s it
#: identifies every design mode of the closed loop; the node loads it costs are in that
#: run's report and summary).
IDENTIFICATION_DITHER = "350@8-320/0.4"


def register(sub: Subcommands) -> None:
    """Add `main-job`."""
    p = sub.add_parser("main-job", help="design, open- and closed-loop recorded runs of the "
                       "ATR, damping identification and the report (the README's main job)")
    p.add_argument("-o", "--output", default="out", metavar="DIR",
                   help="output folder (default ./out)")
    p.add_argument("--duration", type=POSITIVE, default=30.0, metavar="S",
                   help="simulated seconds of each run (default 30; 60 for tighter "
                   "damping estimates)")
    p.add_argument("--processes", action="store_true",
                   help="run the nodes as separate processes (slower on 2 cores)")
    p.add_argument("--structural-damping", type=DAMPING_RATIO, default=0.008, metavar="Z",
                   help="structural damping of plant and design (default 0.008, realistic)")
    p.add_argument("--seed", type=int, default=1, help="noise seed (default 1)")
    p.add_argument("--no-identification-run", dest="identification", action="store_false",
                   help="skip the closed-loop run with the dither "
                   f"({IDENTIFICATION_DITHER}) and its input-output identification")
    p.set_defaults(func=cmd_main_job)


def _blade(*args: str) -> list[str]:
    return [sys.executable, "-m", "blade_cli.main", *args]


def cmd_main_job(args: argparse.Namespace) -> int:
    """Run `blade main-job`, each step a `blade` subprocess; returns the failed step's code."""
    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return error(f"cannot create output folder {out}: {exc.strerror}")
    design = out / "design.npz"
    where = [] if args.processes else ["--in-process"]
    steps = [
        ("design", _blade("design", "--structural-damping", str(args.structural_damping),
                          "-o", str(design))),
        ("open-loop run", _blade("loop", "--design", str(design), "--open-loop", "--duration",
                                 str(args.duration), "--seed", str(args.seed), "--record",
                                 str(out / "open"), "--force", *where)),
        ("closed-loop run", _blade("loop", "--design", str(design), "--duration",
                                   str(args.duration), "--seed", str(args.seed), "--record",
                                   str(out / "closed"), "--force", *where)),
    ]
    if args.identification:
        steps += [
            ("identification run (closed loop with the dither)", _blade(
                "loop", "--design", str(design), "--duration", str(args.duration), "--seed",
                str(args.seed), "--dither", IDENTIFICATION_DITHER, "--record",
                str(out / "identification"), "--force", *where)),
            ("identification analysis", _blade(
                "analyze", str(out / "identification"), "--design", str(design), "-o",
                str(out / "report" / "identification"))),
        ]
    steps.append(("analysis", _blade("analyze", str(out / "closed"), "--baseline",
                                     str(out / "open"), "--design", str(design), "-o",
                                     str(out / "report"))))
    # A private DDS domain on loopback: another loop running on this machine must not leak
    # into the recordings (a mixed recording is refused by the analysis).
    from blade_ros.session import loop_environment

    env = loop_environment(dict(os.environ))
    t0 = time.perf_counter()
    for i, (name, cmd) in enumerate(steps, 1):
        print(f"[{i}/{len(steps)}] {name}: {' '.join(cmd[2:])}", flush=True)
        t = time.perf_counter()
        res = subprocess.run(cmd, check=False, env=env)
        if res.returncode != 0:
            return error(f"main job stopped: step '{name}' exited with {res.returncode}",
                         res.returncode)
        print(f"[{i}/{len(steps)}] {name} done in {time.perf_counter() - t:.1f} s", flush=True)
    report = out / "report" / "index.html"
    print(f"main job done in {time.perf_counter() - t0:.0f} s; report: {report.resolve()}")
    if args.identification:
        ident = out / "report" / "identification" / "index.html"
        print(f"identification report (closed loop, input-output from the dither): "
              f"{ident.resolve()}")
    return 0

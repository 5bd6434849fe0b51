"""`blade study`: grids of cases on Dask (a LocalCluster, or a scheduler by address), the
resumable Parquet table, and its report."""

from __future__ import annotations

import argparse
import sys

from .common import Subcommands, error, positive_int

#: Exit code of `blade study` when some cases failed (their rows name the error).
EXIT_CASES_FAILED = 4
#: Exit code of an interrupted study (SIGINT): rerun the same command to resume.
EXIT_INTERRUPTED = 130

_EPILOG = """\
forms:
  blade study SPEC.yaml|PRESET -o DIR [--scheduler ADDRESS] [--workers N] [--serial]
  blade study report DIR        the figures and tables of DIR/results.parquet ->
                                DIR/report/index.html
  blade study --list            the packaged presets

The cases run as Dask tasks: on a LocalCluster of N single-threaded worker processes
(default: one per core), or on a running cluster (--scheduler tcp://HOST:8786, started with
`dask scheduler` and `dask worker tcp://HOST:8786` anywhere; dask-jobqueue starts such
workers on Slurm/PBS queues). Each distinct design is computed once (cached by digest).
Rows are written to DIR as cases finish; rerunning the same command after an interruption
or a failure runs only the cases without an ok row.

exit codes: 0 every case ok; 2 bad spec, option or folder (one line naming file and key,
before any task starts); 4 some cases failed (their rows hold the error); 130 interrupted
(rerun to resume).
"""


def register(sub: Subcommands) -> None:
    """Add `study`."""
    p = sub.add_parser(
        "study", help="run a study (a grid of seeds, rotor speeds, damping, design "
        "parameters, ...) on Dask into DIR/results.parquet; `blade study report DIR`",
        description="Run a study: every combination of its axes is a case (a Dask task).",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", nargs="*", metavar="SPEC|PRESET",
                   help="the spec (YAML file or preset name), or: report DIR")
    p.add_argument("-o", "--output", metavar="DIR", help="the study's folder")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786) instead of a LocalCluster")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="worker processes of the LocalCluster (default: one per core)")
    p.add_argument("--serial", action="store_true",
                   help="run the cases in this process, one after the other (no Dask)")
    p.add_argument("--check", action="store_true",
                   help="check the spec and print its cases' count; run nothing")
    p.add_argument("--list", action="store_true", help="list the packaged presets")
    p.set_defaults(func=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    """Run `blade study`; returns the exit code."""
    if args.list:
        from blade_study.spec import presets

        for name, desc in presets().items():
            print(f"{name:24s} {desc}")
        return 0
    target = list(args.target)
    if target and target[0] == "report":
        if len(target) != 2:
            return error("usage: blade study report DIR")
        return _report(target[1])
    if len(target) != 1:
        return error("expected one SPEC.yaml or PRESET (or: report DIR, --list)")
    return _run(target[0], args)


def _run(target: str, args: argparse.Namespace) -> int:
    from blade_study.errors import StudyError
    from blade_study.runner import run_study
    from blade_study.spec import load_spec

    try:
        spec = load_spec(target)
        n = len(spec.cases())
    except StudyError as exc:
        return error(str(exc))
    if args.check:
        axes = ", ".join(f"{k} ({len(v)})" for k, v in spec.axes.items()) or "none"
        print(f"{spec.source}: study {spec.name}, {n} cases; axes: {axes}; computes "
              f"{', '.join(spec.compute)}")
        return 0
    problem = _options_problem(args)
    if problem:
        return error(problem)
    try:
        out = run_study(spec, args.output, scheduler=args.scheduler, workers=args.workers,
                        serial=args.serial)
    except StudyError as exc:
        return error(str(exc))
    print(f"study {spec.name}: {out.total} cases; {out.done_before} were done, computed "
          f"{out.computed} now on {out.where}; {out.failed} failed")
    print(f"table: {out.path}")
    if out.interrupted:
        print(f"blade study: interrupted; rerun the same command to resume "
              f"({out.total - out.done_before - out.computed} cases left)", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_CASES_FAILED if out.failed else 0


def _options_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with the options of a run, if anything."""
    if not args.output:
        return "-o DIR is required: the study's folder"
    if args.serial and (args.scheduler or args.workers):
        return "--serial runs without Dask: no --scheduler or --workers with it"
    if args.scheduler and args.workers:
        return ("--workers sizes the LocalCluster: the scheduler at --scheduler has its own "
                "workers")
    return None


def _report(folder: str) -> int:
    from blade_study.errors import StudyError
    from blade_study.report import summary_lines, write_report

    try:
        page = write_report(folder)
        lines = summary_lines(folder)
    except StudyError as exc:
        return error(str(exc))
    except OSError as exc:
        return error(f"{exc.filename or folder}: cannot write the report ({exc.strerror or exc})")
    print("\n".join(lines))
    print(f"report: {page}")
    return 0

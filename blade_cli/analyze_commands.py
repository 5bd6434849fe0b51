"""`blade analyze`: modal identification of recorded runs, comparison with the design, report."""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from .common import Subcommands, error, positive_int, print_json

if TYPE_CHECKING:
    from blade_analysis.recording import RunData


def register(sub: Subcommands) -> None:
    """Add `analyze`."""
    p = sub.add_parser(
        "analyze", help="identify frequencies and damping ratios of a recording (input–output "
        "with the recorded disturbance, output-only as cross-check); report directory")
    p.add_argument("recording", metavar="RUN",
                   help="recording of the loop topics: a bag folder or its .mcap file")
    p.add_argument("--baseline", metavar="OPEN",
                   help="open-loop recording to compare (bag folder or .mcap)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR",
                   help="write the report (index.html, analysis.json, PNG figures) here")
    p.add_argument("--json", action="store_true", help="print the identified modes as JSON")
    p.add_argument("--design", metavar="DESIGN_FILE",
                   help="design file (.npz) for predictions and labels when the recording "
                   "carries none")
    p.add_argument("--blade", metavar="BLADE",
                   help="blade file or packaged name when neither recording nor design has one")
    p.add_argument("--segments", type=positive_int, default=4,
                   help="segments for the standard errors of ζ (default 4)")
    p.add_argument("--campbell-speeds", type=positive_int, default=13, metavar="N",
                   help="rotor speeds of the Campbell diagram, 0 … nominal (default 13)")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    p.set_defaults(func=cmd_analyze)


def _table(doc: dict[str, object]) -> str:
    modes = doc.get("modes")
    lines = [f"{'class':7s} {'f [Hz]':>9s} {'ζ':>8s} {'σ(ζ)':>8s} {'f pred':>9s} "
             f"{'ζ pred':>8s} method (pred: the loop that ran)"]
    if isinstance(modes, list):
        for m in modes:
            def fmt(v: object, spec: str) -> str:
                if isinstance(v, (int, float)):
                    return format(v, spec)
                return "–".rjust(int(spec.split(".", maxsplit=1)[0]))
            lines.append(f"{m['class']!s:7s} {fmt(m['frequency_hz'], '9.3f')} "
                         f"{fmt(m['damping_ratio'], '8.4f')} {fmt(m['damping_ratio_std'], '8.4f')} "
                         f"{fmt(m['predicted_frequency_hz'], '9.3f')} "
                         f"{fmt(m['predicted_damping_ratio'], '8.4f')} {m['method']}"
                         + (f"  not identified: {m['reason']}" if m.get("reason") else ""))
    return "\n".join(lines)


def _about(message: str, runs: list[RunData]) -> str:
    """An analysis error as one line that names the recording(s) it is about, and for an
    incomplete recording what it lacks and the ``blade record --recover`` command (the likely
    reason for e.g. too few samples)."""
    if not any(r.source in message for r in runs):
        message = " and ".join(r.source for r in runs) + f": {message}"
    hints = [r.incomplete for r in runs if r.incomplete is not None]
    return "; ".join([" ".join(message.split()), *hints])


def cmd_analyze(args: argparse.Namespace) -> int:
    """Run `blade analyze` (identification, comparison, report); returns the exit code."""
    from blade_analysis.compute import analyze
    from blade_analysis.errors import AnalysisError
    from blade_analysis.identify import Settings
    from blade_analysis.progress import Progress, StderrProgress, quiet
    from blade_analysis.recording import read_recording
    from blade_analysis.tables import json_summary
    from blade_model.blade import load_blade
    from blade_model.designfile import DesignFileError, load_design
    from blade_model.errors import BladeError

    progress: Progress = quiet if args.quiet else StderrProgress()
    t0 = time.monotonic()
    try:
        design = load_design(args.design) if args.design else None
        blade = load_blade(args.blade) if args.blade else None
        progress("reading " + args.recording, 0.0)
        run = read_recording(args.recording, quiet=True)
        base = read_recording(args.baseline, quiet=True) if args.baseline else None
        progress("reading " + args.recording, 1.0)
    except (AnalysisError, DesignFileError, BladeError, OSError) as exc:
        return error(str(exc))  # these name the file
    runs = [r for r in (run, base) if r is not None]
    try:
        an = analyze(run, base, design=design, blade=blade,
                     settings=Settings(segments=args.segments), progress=progress)
    except (AnalysisError, DesignFileError, BladeError) as exc:
        return error(_about(str(exc), runs))
    page = None
    if args.output:
        from blade_analysis.report import write_report  # matplotlib: only for a report

        try:
            page = write_report(an, args.output, campbell_speeds=args.campbell_speeds,
                                progress=progress)
        except AnalysisError as exc:  # names the report directory
            return error(str(exc))
        except OSError as exc:
            return error(f"{exc.filename or args.output}: cannot write the report "
                         f"({exc.strerror or exc})")
    for r in runs:
        if r.incomplete is not None:
            print(f"blade analyze: warning: {r.incomplete}", file=sys.stderr)
    doc = json_summary(an)
    if args.json:
        print_json({k: v for k, v in doc.items() if k != "provenance"})
    else:
        print(f"{an.closed.source}: {an.closed.duration_s:g} s")
        print(_table(doc))
    if page is not None:
        print(f"report: {page}", file=sys.stderr if args.json else sys.stdout)
    if not args.quiet:
        print(f"analysis took {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0

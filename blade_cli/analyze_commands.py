"""`blade analyze`: modal identification of recorded runs, comparison with the design, report."""

from __future__ import annotations

import argparse
import sys
import time

from .common import Subcommands, error, positive_int, print_json


def register(sub: Subcommands) -> None:
    """Add `analyze`."""
    p = sub.add_parser(
        "analyze", help="identify frequencies and damping ratios of a recording (input–output "
        "with the recorded disturbance, output-only as cross-check); report directory")
    p.add_argument("recording", metavar="RUN.mcap", help="recording of the loop topics")
    p.add_argument("--baseline", metavar="OPEN.mcap", help="open-loop recording to compare")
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
             f"{'ζ pred':>8s} method"]
    if isinstance(modes, list):
        for m in modes:
            def fmt(v: object, spec: str) -> str:
                if isinstance(v, (int, float)):
                    return format(v, spec)
                return "–".rjust(int(spec.split(".", maxsplit=1)[0]))
            lines.append(f"{m['class']!s:7s} {fmt(m['frequency_hz'], '9.3f')} "
                         f"{fmt(m['damping_ratio'], '8.4f')} {fmt(m['damping_ratio_std'], '8.4f')} "
                         f"{fmt(m['predicted_frequency_hz'], '9.3f')} "
                         f"{fmt(m['predicted_damping_ratio'], '8.4f')} {m['method']}")
    return "\n".join(lines)


def cmd_analyze(args: argparse.Namespace) -> int:
    """Run `blade analyze` (identification, comparison, report); returns the exit code."""
    from blade_analysis.errors import AnalysisError
    from blade_analysis.identify import Settings
    from blade_analysis.progress import Progress, StderrProgress, quiet
    from blade_analysis.recording import read_recording
    from blade_analysis.report import analyze, json_summary, write_report
    from blade_model.blade import load_blade
    from blade_model.designfile import DesignFileError, load_design
    from blade_model.errors import BladeError

    progress: Progress = quiet if args.quiet else StderrProgress()
    t0 = time.monotonic()
    try:
        design = load_design(args.design) if args.design else None
        blade = load_blade(args.blade) if args.blade else None
        progress("reading " + args.recording, 0.0)
        run = read_recording(args.recording)
        base = read_recording(args.baseline) if args.baseline else None
        progress("reading " + args.recording, 1.0)
        an = analyze(run, base, design=design, blade=blade,
                     settings=Settings(segments=args.segments), progress=progress)
        page = None
        if args.output:
            page = write_report(an, args.output, campbell_speeds=args.campbell_speeds,
                                progress=progress)
    except (AnalysisError, DesignFileError, BladeError, OSError) as exc:
        return error(str(exc))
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

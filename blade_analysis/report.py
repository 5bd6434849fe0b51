"""The report of a closed-loop run (and an optional open-loop baseline): one directory.

:func:`write_report` renders the figures of an :class:`.compute.Analysis`
(:func:`.report_figures.report_figures`, drawn from :func:`.compute.figure_data`), writes
``analysis.json`` (:func:`.tables.json_summary`) and the HTML page
(:func:`.page.report_page`); :func:`build_report` analyses recordings or direct-call loop
results (:func:`.compute.analyze`) and writes their report.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from blade_loop.direct import LoopResult
from blade_model.control import Design
from blade_model.designfile import DesignFile
from blade_model.jsonsafe import strict
from blade_model.plant import Plant

from .compute import Analysis, analyze, figure_data
from .errors import AnalysisError
from .identify import Settings
from .page import report_page
from .progress import Progress, quiet
from .recording import RunData, read_recording
from .report_figures import report_figures
from .tables import json_summary

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from blade_model.blade import Blade

__all__ = ["build_report", "write_report"]


def _render(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _sub_reports(out: Path) -> list[tuple[str, str]]:
    """(link, description) of the reports in ``out``'s subfolders (their ``index.html``),
    described by their ``analysis.json``: recording, method, duration."""
    found = []
    for d in sorted(p for p in out.iterdir() if (p / "index.html").is_file()):
        try:
            js = json.loads((d / "analysis.json").read_text())
            what = (f"{js['recording']}: {js['duration_s']:g} s, identified "
                    f"{js['method']} ({js['input']})")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            what = f"(its analysis.json is unreadable: {exc})"
        found.append((f"{d.name}/index.html", what))
    return found


def write_report(an: Analysis, out_dir: str | Path, *, campbell_speeds: int = 13,
                 progress: Progress = quiet) -> Path:
    """Render the figures and the HTML page into ``out_dir``; returns the page's path.

    Files: ``index.html``, ``analysis.json`` and one PNG per figure (time_histories,
    time_histories_paper_setup, psd_overlay, rms_reduction, pole_map, damping, mac_matrix,
    stabilization_<run>_<method>, controllability, steady_state, mode_shapes, campbell).
    Every figure of a run says which plant, ζs, seed, duration and design it shows; the
    frequency axes of the identification figures go to the Nyquist frequency.

    Args:
        an: the analysis.
        out_dir: the report directory (created).
        campbell_speeds: rotor speeds of the Campbell diagram (0 … nominal; < 2: none).
        progress: progress callback.

    Returns:
        The path of ``index.html``.

    Raises:
        AnalysisError: the directory cannot be created.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"cannot create the report directory {out}: {exc.strerror or exc}"
        raise AnalysisError(msg) from None
    figs = report_figures(an, figure_data(an, campbell_speeds, progress))
    for j, f in enumerate(figs):
        progress("figures", j / len(figs))
        _render(f.draw(), out / f.name)
    progress("figures", 1.0)
    (out / "analysis.json").write_text(json.dumps(strict(json_summary(an)), indent=2,
                                                  allow_nan=False))
    page = report_page(an, [(f.name, f.caption) for f in figs], _sub_reports(out))
    (out / "index.html").write_text(page)
    return out / "index.html"


def _as_run(x: RunData | LoopResult | str | Path, dt: float | None, open_loop: bool,
            blade: Blade | None) -> RunData:
    if isinstance(x, RunData):
        return x
    if isinstance(x, LoopResult):
        if dt is None:
            msg = "a LoopResult needs the sampling period (pass design= or dt=)"
            raise AnalysisError(msg)
        return RunData.from_loop(x, dt, open_loop=open_loop, blade=blade,
                                 source=f"direct-call loop ({'open' if open_loop else 'closed'})")
    return read_recording(x)


def build_report(closed: RunData | LoopResult | str | Path,
                 baseline: RunData | LoopResult | str | Path | None = None, *,
                 out_dir: str | Path, plant: Plant | None = None,
                 design: Design | DesignFile | None = None, dt: float | None = None,
                 settings: Settings | None = None, campbell_speeds: int = 13,
                 progress: Progress = quiet) -> tuple[Path, Analysis]:
    """The whole report from two recordings (closed, open) or two loop results.

    Args:
        closed: the closed-loop run: an MCAP path, a :class:`RunData` or a
            :class:`~blade_loop.direct.LoopResult` of ``run_direct``.
        baseline: the open-loop run (same kinds) or None.
        out_dir: the report directory (created).
        plant, design: the plant and design (needed for loop results; recordings may
            carry them as attachments).
        dt: sampling period of loop results (default: the design's).
        settings: identification settings.
        campbell_speeds: rotor speeds of the Campbell diagram (0 … nominal).
        progress: progress callback.

    Returns:
        (path of index.html, the analysis).
    """
    if dt is None and design is not None:
        dt = design.params.dt
    blade = plant.blade if plant is not None else None
    run = _as_run(closed, dt, False, blade)
    base = None if baseline is None else _as_run(baseline, dt, True, blade)
    an = analyze(run, base, plant=plant, design=design, settings=settings, progress=progress)
    page = write_report(an, out_dir, campbell_speeds=campbell_speeds, progress=progress)
    return page, an

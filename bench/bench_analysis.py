"""Analysis timing (required: a 60 s, 1 kHz, 24-channel recording analysed in < 30 s).

Writes a 60 s closed-loop recording of the ATR (direct-call loop, ζs = 0.008, the loop
topics at 1 kHz) unless one is given, then times reading it, the input–output and the
output-only identification (the CLI's `blade analyze RUN.mcap --json`), and, with
--report, rendering the report. One BLAS thread, as `blade` uses.

    python bench/bench_analysis.py [RUN.mcap] [--seconds 60] [--report DIR]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import tempfile
import time
from pathlib import Path

from blade_analysis.compute import analyze
from blade_analysis.identify import identify_io, identify_output_only
from blade_analysis.recording import RunData, read_recording, write_recording
from blade_analysis.report import write_report
from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design
from blade_model.designfile import save_design
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant


def _make(path: Path, seconds: float) -> float:
    plant = build_plant(load_blade("atr"))
    des = design(plant, DesignParameters(structural_damping=0.008))
    t0 = time.perf_counter()
    res = run_direct(plant, des, round(seconds * 1000), 1,
                     noise=NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3))
    dfile = save_design(des, plant.blade, path.with_suffix(".npz"))
    write_recording(path, RunData.from_loop(res, des.params.dt, open_loop=False),
                    attachments={"design.npz": dfile.read_bytes()})
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", nargs="?", type=Path, help="recording (default: write one)")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the written one")
    ap.add_argument("--report", type=Path, help="also render the report into DIR")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording
        if path is None:
            path = Path(tmp) / "bench_closed.mcap"
            made = _make(path, args.seconds)
            print(f"wrote {path.name}: {args.seconds:g} s in {made:.1f} s "
                  f"({path.stat().st_size / 1e6:.1f} MB)")
        t0 = time.perf_counter()
        run = read_recording(path)
        t1 = time.perf_counter()
        assert run.w is not None
        io = identify_io(run.us, run.w, run.dt)
        t2 = time.perf_counter()
        oo = identify_output_only(run.us, run.dt)
        t3 = time.perf_counter()
        an = analyze(run)  # what `blade analyze --json` does (model, predictions, both)
        t4 = time.perf_counter()
        print(f"recording: {run.duration_s:g} s, {run.us.shape[1]} channels at "
              f"{1 / run.dt:g} Hz, disturbance {run.w.shape[1]} channels")
        print(f"read                 {t1 - t0:6.2f} s")
        print(f"identify io          {t2 - t1:6.2f} s  ({len(io.modes)} modes)")
        print(f"identify output-only {t3 - t2:6.2f} s  ({len(oo.modes)} modes)")
        print(f"analyze (both + model, predictions, labels) {t4 - t3:6.2f} s")
        print(f"total read + analyze {t1 - t0 + t4 - t3:6.2f} s (goal < 30 s)")
        if args.report:
            t5 = time.perf_counter()
            write_report(an, args.report)
            print(f"report (figures, page) {time.perf_counter() - t5:6.2f} s -> "
                  f"{args.report / 'index.html'}")


if __name__ == "__main__":
    main()

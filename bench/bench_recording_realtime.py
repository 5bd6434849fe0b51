"""Does the default zstd chunk compression cost a realtime loop its deadlines? Recorded
realtime runs with ``--compression none`` and ``zstd`` alternated, side by side in one run.

    python bench/bench_recording_realtime.py [--duration 15] [--reps 2] [--design D]

Each run is ``blade loop --mode realtime --record BAG --compression C --json`` (the recorder
composed into the plant's process, where the chunks are compressed at every flush), on the
default realtime design (`blade loop` computes or loads it from its cache) unless
``--design`` is given. Prints per compression the median on-time fraction of the commands,
deadline misses and realtime factor, and the bag size.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

BLADE = [sys.executable, "-m", "blade_cli.main"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--design", type=Path, default=None)
    args = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rows: dict[str, list[dict[str, float]]] = {"none": [], "zstd": []}
    with tempfile.TemporaryDirectory(prefix="bench-recrt-") as tmp:
        work = Path(tmp)
        design = [] if args.design is None else ["--design", str(args.design)]
        for rep in range(args.reps):
            for comp in ("none", "zstd"):
                bag = work / f"{comp}-{rep}"
                res = subprocess.run([*BLADE, "loop", "--mode", "realtime", *design,
                                      "--duration", str(args.duration),
                                      "--record", str(bag), "--compression", comp, "--json"],
                                     env=env, capture_output=True, text=True, check=False)
                if res.returncode not in (0, 5):  # 5: DEGRADED (deadlines missed) is data
                    sys.exit(f"blade loop failed ({res.returncode}): {res.stderr[-800:]}")
                s = json.loads(res.stdout)
                rows[comp].append({
                    "on_time": s["on_time_fraction"] or 0.0,
                    "misses": s["deadline_misses"], "rtf": s["realtime_factor"] or 0.0,
                    "mb": sum(p.stat().st_size for p in bag.iterdir()) / 1e6})
    print(f"realtime, {args.duration:g} s runs, {args.reps} reps each, alternated; medians")
    print(f"{'chunks':8s} {'on time':>9s} {'misses':>7s} {'RT factor':>9s} {'bag MB':>8s}")
    for comp, runs in rows.items():
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        print(f"{comp:8s} {100 * med['on_time']:8.3f}% {med['misses']:7.0f} "
              f"{med['rtf']:9.3f} {med['mb']:8.2f}")


if __name__ == "__main__":
    main()

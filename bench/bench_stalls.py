"""How quiet is this machine? A bare Python busy loop timing its own gaps.

Every real-time figure here (replay timing, realtime loop latency) has this as its floor: a
gap seen by an empty loop is scheduling the process never got, not the code under test.

    python bench/bench_stalls.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    gaps: list[float] = []
    t0 = last = time.perf_counter()
    while last - t0 < args.seconds:
        t = time.perf_counter()
        if t - last > 1e-3:
            gaps.append(t - last)
        last = t
    gaps.sort()
    load = os.getloadavg()[0]
    top = ", ".join(f"{1e3 * g:.1f}" for g in gaps[-5:])
    print(f"busy loop, {args.seconds:g} s, load average {load:.2f}: {len(gaps)} gaps > 1 ms, "
          f"max {1e3 * (gaps[-1] if gaps else 0.0):.1f} ms (largest five: {top} ms)")


if __name__ == "__main__":
    main()

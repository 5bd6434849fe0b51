"""Decoding recordings: the flat-layout CDR decoder of blade_ros.cdr against mcap_ros2's public
decoder (``mcap_ros2.decoder.DecoderFactory``) for every message.

Two recordings: one of the node set (``blade loop --in-process --record``, 1 kHz, on an
isolated ROS domain; or the file given with ``--loop``) and a synthetic one of ``--seconds``
written by `blade_analysis.recording.write_recording` (ATR sizes: 8 sensors, 120 disturbance
channels, 24 actuators, one node). For each, the median over ``--reps`` repetitions of

- read messages: `blade_ros.bag_reader.Recording.messages` (the MCAP reading alone);
- decode: `blade_ros.bag_reader.Recording.values` over the four loop topics the analysis reads
  (``flat=True``: the flat decoder; ``flat=False``: mcap_ros2 for every message);
- read_recording: the analysis's whole read (`blade_analysis.recording.read_recording`),
  as it is and with `Recording.values` forced to ``flat=False``.

    python bench/bench_decode.py [--loop RUN.mcap] [--loop-seconds 5] [--seconds 60] [--reps 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import contextlib
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from blade_analysis.recording import RunData, read_recording, write_recording
from blade_ros.bag_reader import Recording

LOOP_TOPICS = ("sensor_voltages", "disturbance", "actuator_command", "plant_state")


def _median(fn: Callable[[], object], reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@contextlib.contextmanager
def _mcap_ros2_only() -> Iterator[None]:
    """`Recording.values` with ``flat=False`` whatever the caller asks."""
    original = Recording.values

    def values(self: Recording, topics: Iterable[str], *, flat: bool = True  # noqa: ARG001
               ) -> Iterator[tuple[str, Any]]:
        return original(self, topics, flat=False)

    Recording.values = values  # type: ignore[method-assign]
    try:
        yield
    finally:
        Recording.values = original  # type: ignore[method-assign]


def _loop_recording(path: Path, seconds: float) -> None:
    env = {**os.environ, "ROS_DOMAIN_ID": str(101 + os.getpid() % 100),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    blade = Path(sys.prefix) / "bin" / "blade"
    subprocess.run([str(blade), "loop", "--in-process", "--duration", f"{seconds:g}",
                    "--record", str(path), "--force"], env=env, check=True,
                   stdout=subprocess.DEVNULL)


def _synthetic(path: Path, seconds: float) -> None:
    rng = np.random.default_rng(0)
    n = round(seconds * 1000)
    run = RunData("synthetic", 1e-3, rng.standard_normal((n, 8)),
                  rng.standard_normal((n, 120)), rng.standard_normal((n, 24)),
                  rng.standard_normal((n, 1, 12)), (6,), open_loop=False)
    write_recording(path, run)


def bench(path: Path, reps: int) -> None:
    rec = Recording(path)
    topics = [t for t in rec.topics() if t.rsplit("/", 1)[-1] in LOOP_TOPICS]
    count = sum(1 for _ in rec.messages(topics))

    def decode(flat: bool) -> Callable[[], int]:
        return lambda: sum(1 for _ in Recording(path).values(topics, flat=flat))

    raw = _median(lambda: sum(1 for _ in Recording(path).messages(topics)), reps)
    flat = _median(decode(True), reps)
    public = _median(decode(False), reps)
    read_flat = _median(lambda: read_recording(path), reps)
    with _mcap_ros2_only():
        read_public = _median(lambda: read_recording(path), reps)
    size = path.stat().st_size / 1e6
    print(f"{path.name}: {count} messages of {len(topics)} topics, {size:.1f} MB "
          f"(medians of {reps})")
    print(f"  read messages (no decoding) {raw:7.3f} s")
    print(f"  decode         flat {flat:7.3f} s   mcap_ros2 {public:7.3f} s   "
          f"x{public / flat:.1f}")
    print(f"  read_recording flat {read_flat:7.3f} s   mcap_ros2 {read_public:7.3f} s   "
          f"x{read_public / read_flat:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--loop", type=Path, help="a `blade loop --record` file (default: make one)")
    ap.add_argument("--loop-seconds", type=float, default=5.0,
                    help="simulated seconds of the loop recording made (default 5)")
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="length of the synthetic recording (default 60)")
    ap.add_argument("--reps", type=int, default=5, help="repetitions (default 5)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        loop = args.loop
        if loop is None:
            loop = Path(tmp) / "loop.mcap"
            _loop_recording(loop, args.loop_seconds)
        synthetic = Path(tmp) / "synthetic.mcap"
        _synthetic(synthetic, args.seconds)
        bench(loop, args.reps)
        bench(synthetic, args.reps)


if __name__ == "__main__":
    main()

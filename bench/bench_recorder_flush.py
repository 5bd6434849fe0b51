"""Recorder flush-period benchmark: what a short SIGKILL-loss bound costs in throughput and size.

The recorder closes its open chunk and pushes it to the OS every ``flush_period`` seconds
(`blade_ros.recorder`), which bounds what a SIGKILL loses. This writes the same synthetic
stream of loop-sized messages — 4 topics at 1 kHz (sensor_voltages, disturbance,
actuator_command, plant_state: the composed recorder's local topics, ATR sizes), ``--seconds``
of sim time — through the recorder's real write path (a `blade_ros.recorder.Recorder` with
those topics as ``local_topics``, written with `Recorder.local_sink` sinks, flushed with
`blade_ros.bag_writer.BagWriter.flush` as its flush timer does) once per flush period, as fast as
possible (``--source RUN.mcap``: those topics' messages from a recording instead). The
flush schedule runs on the stream's sim time: every ``period`` s of data
(period × 4000 messages) the chunk is closed, exactly the chunks a real 1 kHz run gets from
the wall-clock timer. Periods alternate rep by rep (no drift bias); printed per period: the
median write throughput (messages/s over the writes and flushes: wall clock, and per CPU
second of the writing thread, which a loaded machine disturbs less), the file size, the
number of flushes, and the cost relative to the first period; then the smallest period within
``--tolerance`` (default 10 %) of the first in size and in CPU throughput (the wall-clock
figure is printed next to it; on a shared machine it is the noisier one).

``--memory S`` measures instead what each chunk costs in memory: the recorder's RSS growth
over ``S`` sim seconds (600: a 10-minute run) per period, each in a fresh process.

Run: ``python bench/bench_recorder_flush.py [--seconds 5] [--reps 7] [--periods 1.0 0.1]
[--compression none]``, ``python bench/bench_recorder_flush.py --memory 600 --periods 1.0
0.25 0.1`` (in the project's venv, after tools/setup_ros.sh). Uses its own
ROS_DOMAIN_ID (the recorder's node joins a domain, nothing is published).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_DOMAIN_ID", str(180 + os.getpid() % 20))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from blade_ros import topics as topic_table

#: ATR loop sizes: 24 sensors and actuators, 12 elements, 3 plant-state nodes.
N_SENSORS, N_ACT, N_ELEMENTS, N_SEL = 24, 24, 12, 3
RATE_HZ = 1000
STREAM = (topic_table.SENSOR_VOLTAGES, topic_table.DISTURBANCE, topic_table.ACTUATOR_COMMAND,
          topic_table.PLANT_STATE)


def stream(seconds: float, seed: int = 0) -> list[tuple[int, list[bytes]]]:
    """Serialized messages of every step: (sim time ns, one message per `STREAM` topic).

    The values are seeded Gaussian noise (a loop's signals do not repeat; a periodic pattern
    would flatter the compressed sizes).
    """
    import numpy as np
    from rclpy.serialization import serialize_message

    rng = np.random.default_rng(seed)
    msgs = {s.name: topic_table.message_class(s.type_name)() for s in STREAM}
    steps = []
    for k in range(round(seconds * RATE_HZ)):
        t_ns = k * 1_000_000_000 // RATE_HZ
        for m in msgs.values():
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            m.k = k
        sv, dist, cmd, ps = (msgs[s.name] for s in STREAM)
        sv.us = rng.normal(0.0, 1e-2, N_SENSORS).tolist()
        sv.applied_k = k - 1
        sv.applied_ua_dot = rng.normal(0.0, 50.0, N_ACT).tolist()
        dist.n_elements = N_ELEMENTS
        dist.w = rng.normal(0.0, 1.0, 6 * N_ELEMENTS).tolist()
        cmd.ua_dot = sv.applied_ua_dot
        cmd.ua = rng.normal(0.0, 100.0, N_ACT).tolist()
        ps.nodes = [1, 6, 12][:N_SEL]
        for f in ("f", "m", "v", "omega"):
            setattr(ps, f, rng.normal(0.0, 1.0, 3 * N_SEL).tolist())
        steps.append((t_ns, [serialize_message(msgs[s.name]) for s in STREAM]))
    return steps


def recorded_stream(path: Path, seconds: float) -> list[tuple[int, list[bytes]]]:
    """The `STREAM` topics' messages of a recording, step by step (the steps every topic has),
    at most ``seconds`` of them."""
    from blade_ros.bag_reader import Recording
    from blade_ros.cdr import stamp_and_step

    wanted = {topic_table.resolve(s.name): i for i, s in enumerate(STREAM)}
    by_k: dict[int, list[bytes | None]] = {}
    for m in Recording(path).messages(list(wanted)):
        k = stamp_and_step(m.data)[1]
        by_k.setdefault(k, [None] * len(STREAM))[wanted[m.topic]] = m.data
    full = sorted(k for k, row in by_k.items() if all(d is not None for d in row))
    steps = []
    for k in full[: round(seconds * RATE_HZ)]:
        t_ns = k * 1_000_000_000 // RATE_HZ
        steps.append((t_ns, [d for d in by_k[k] if d is not None]))
    if not steps:
        msg = f"{path} has no step with a message on each of {', '.join(wanted)}"
        raise SystemExit(msg)
    return steps


def record(ctx: Any, steps: list[tuple[int, list[bytes]]], period: float, out: Path,
           compression: str) -> tuple[float, float, int, int]:
    """Write ``steps`` through a local-sink recorder flushing every ``period`` s of sim time.

    Returns:
        Messages/s over the writes and flushes (wall clock, then this thread's CPU time), file
        size in bytes, number of flushes.
    """
    from blade_ros.recorder import create_recorder

    names = [s.name for s in STREAM]
    rec = create_recorder(ctx, {"output": str(out), "topics": names, "local_topics": names,
                                "flush_period": period, "compression": compression,
                                "node_parameters": False, "overwrite": True})
    sinks = [rec.local_sink(n) for n in names]
    assert all(s is not None for s in sinks)
    every = max(1, round(period * RATE_HZ))
    flushes = 0
    t0, c0 = time.perf_counter(), time.thread_time()
    for k, (t_ns, datas) in enumerate(steps):
        for sink, data in zip(sinks, datas, strict=True):
            sink.write(data, t_ns, t_ns, k)  # type: ignore[union-attr]
        if (k + 1) % every == 0:
            rec.writer.flush()
            flushes += 1
    elapsed, cpu = time.perf_counter() - t0, time.thread_time() - c0
    rec.finalize()
    rec.node.destroy_node()  # type: ignore[no-untyped-call]
    n = len(steps) * len(STREAM)
    return n / elapsed, n / cpu, out.stat().st_size, flushes


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024 / 1e6
    return float("nan")


def memory(ctx: Any, period: float, seconds: float, out: Path) -> tuple[float, int]:
    """RSS growth (MB) of ``seconds`` of the loop stream written through a local-sink
    recorder flushing every ``period`` s of sim time, counted from its 50th chunk on, and
    the chunks written: what each chunk keeps in memory until the file closes (the mcap
    writer's chunk index for the summary)."""
    from blade_ros.recorder import create_recorder

    steps = stream(min(seconds, 1.0))  # one second of messages, written over and over
    names = [s.name for s in STREAM]
    rec = create_recorder(ctx, {"output": str(out), "topics": names, "local_topics": names,
                                "flush_period": period, "node_parameters": False,
                                "overwrite": True})
    sinks = [rec.local_sink(n) for n in names]
    every = max(1, round(period * RATE_HZ))
    flushes, rss0, t_ns = 0, float("nan"), 0
    for k in range(round(seconds * RATE_HZ)):
        for sink, data in zip(sinks, steps[k % len(steps)][1], strict=True):
            sink.write(data, t_ns, t_ns, k)  # type: ignore[union-attr]
        t_ns += 1_000_000_000 // RATE_HZ
        if (k + 1) % every == 0:
            rec.writer.flush()
            flushes += 1
            if flushes == 50:
                rss0 = _rss_mb()
    growth = _rss_mb() - rss0
    rec.finalize()
    rec.node.destroy_node()  # type: ignore[no-untyped-call]
    return growth, flushes - 50


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="sim seconds of data")
    parser.add_argument("--reps", type=int, default=11, help="repetitions per period")
    parser.add_argument("--periods", type=float, nargs="+", default=[1.0, 0.1],
                        help="flush periods (s); the first is the reference")
    parser.add_argument("--compression", choices=("none", "zstd", "lz4"), default="none")
    parser.add_argument("--tolerance", type=float, default=0.10,
                        help="accepted relative cost against the first period")
    parser.add_argument("--dir", type=Path, default=None, help="where to write the files")
    parser.add_argument("--source", type=Path, default=None, metavar="RUN.mcap",
                        help="the loop messages of this recording instead of synthetic ones")
    parser.add_argument("--memory", type=float, default=0.0, metavar="S",
                        help="instead: the recorder's RSS growth over S sim seconds (600: a "
                        "10-minute run) per flush period, one process per period")
    args = parser.parse_args()

    import rclpy

    if args.memory:
        return _memory_main(args)

    steps = (stream(args.seconds) if args.source is None
             else recorded_stream(args.source, args.seconds))
    n_msgs = len(steps) * len(STREAM)
    payload = sum(len(d) for _, datas in steps for d in datas)
    print(f"stream: {args.source or 'synthetic'}, {len(steps)} steps x {len(STREAM)} topics "
          f"= {n_msgs} messages, "
          f"{payload / 1e6:.2f} MB payload ({payload / n_msgs:.0f} B/message), "
          f"compression {args.compression}, {args.reps} reps")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    rates: dict[float, list[float]] = {p: [] for p in args.periods}
    cpu_rates: dict[float, list[float]] = {p: [] for p in args.periods}
    sizes: dict[float, int] = {}
    flushes: dict[float, int] = {}
    try:
        with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
            for rep in range(args.reps):
                order = args.periods if rep % 2 == 0 else args.periods[::-1]
                for p in order:
                    rate, cpu_rate, size, nf = record(
                        ctx, steps, p, Path(tmp) / f"flush_{p}.mcap", args.compression)
                    rates[p].append(rate)
                    cpu_rates[p].append(cpu_rate)
                    sizes[p], flushes[p] = size, nf
    finally:
        rclpy.shutdown(context=ctx)
    ref = args.periods[0]
    ref_rate = statistics.median(rates[ref])
    ref_cpu = statistics.median(cpu_rates[ref])
    print(f"{'flush_period':>12} {'median msg/s':>13} {'min..max msg/s':>21} "
          f"{'CPU msg/s':>10} {'file bytes':>11} {'flushes':>8} {'d msg/s':>8} "
          f"{'d CPU':>7} {'d size':>7}")
    ok = []
    for p in args.periods:
        med, med_cpu = statistics.median(rates[p]), statistics.median(cpu_rates[p])
        d_rate, d_cpu = med / ref_rate - 1.0, med_cpu / ref_cpu - 1.0
        d_size = sizes[p] / sizes[ref] - 1.0
        print(f"{p:>11.3f}s {med:>13,.0f} {min(rates[p]):>10,.0f}..{max(rates[p]):<10,.0f} "
              f"{med_cpu:>10,.0f} {sizes[p]:>11,} {flushes[p]:>8} {d_rate:>+8.1%} "
              f"{d_cpu:>+7.1%} {d_size:>+7.2%}")
        if -d_cpu <= args.tolerance and d_size <= args.tolerance:
            ok.append(p)
    if ok:
        print(f"smallest flush_period within {args.tolerance:.0%} of {ref} s in CPU "
              f"throughput and size: {min(ok)} s")
    else:
        print(f"no flush_period is within {args.tolerance:.0%} of {ref} s")
    return 0


def _memory_main(args: argparse.Namespace) -> int:
    """``--memory S``: each period in a fresh process (RSS is per process)."""
    import subprocess

    if len(args.periods) > 1:
        for p in args.periods:
            subprocess.run([sys.executable, __file__, "--memory", str(args.memory),
                            "--periods", str(p)], check=True)
        return 0
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
            growth, chunks = memory(ctx, args.periods[0], args.memory, Path(tmp) / "m.mcap")
    finally:
        rclpy.shutdown(context=ctx)
    print(f"flush_period {args.periods[0]:g} s, {args.memory:g} s of the loop stream: RSS "
          f"growth {growth:.2f} MB over {chunks} chunks ({growth * 1e6 / chunks:.0f} B per "
          "chunk)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

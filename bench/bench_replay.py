"""Replay benchmark: count, order and timing (1 ms required) of a replayed stream.

Writes a recording of the loop topic set at 1 kHz (every step k exactly at k ms, the six
messages of a step 20 us apart), replays it at ``--rate`` while `blade record` records the
replay, and compares the two: message count, order (by the replayer's send time) and bytes, and
the timing error of every message — its offset against the original minus the median offset —
on the send time stamps and on the recorder's receive time stamps. Prints median, p99 and max.

Run: ``python bench/bench_replay.py [--seconds 10] [--rate 1.0]`` in the project's venv.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording
from blade_ros.bag_writer import BagWriter
from blade_ros.replay import replay

BLADE = str(Path(sys.prefix) / "bin" / "blade")


def write_original(path: Path, seconds: float) -> int:
    """The synthetic 1 kHz recording; returns the number of messages."""
    from rclpy.serialization import serialize_message

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_recorder import loop_messages

    msgs = loop_messages()
    w = BagWriter(path)
    chans = {s.name: w.add_topic(topic_table.resolve(s.name), s.type_name,
                                 [topic_table.qos_settings(s.qos)])
             for s in topic_table.LOOP_TOPICS}
    t0 = 1_700_000_000_000_000_000
    n = 0
    for k in range(int(seconds * 1000)):
        sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
        for i, (name, m) in enumerate(msgs.items()):
            if name == "/clock":
                m.clock.sec, m.clock.nanosec = sec, nsec
            else:
                m.k = k
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            t = t0 + k * 1_000_000 + i * 20_000
            w.write(chans[name], serialize_message(m), t, t)
            n += 1
    w.close()
    return n


def _stats(errors_ns: list[int]) -> str:
    e = sorted(errors_ns)
    p99 = e[min(len(e) - 1, int(0.99 * len(e)))]
    return (f"median {statistics.median(e) / 1e6:.3f} ms, p99 {p99 / 1e6:.3f} ms, "
            f"max {e[-1] / 1e6:.3f} ms")


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=1.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as tmp:
        original = Path(tmp) / "orig.mcap"
        copy = Path(tmp) / "copy.mcap"
        n = write_original(original, args.seconds)
        proc = subprocess.Popen(
            [BLADE, "record", "-o", str(copy), "--no-node-parameters", "--topics",
             *[s.name for s in topic_table.LOOP_TOPICS]],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            stats = replay(original, rate=args.rate, wait_subscribers=30.0, delay=0.5)
        finally:
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=120)
        if proc.returncode != 0:
            print(f"recorder failed: {err}", file=sys.stderr)
            return 1
        src = list(Recording(original).messages())
        got = sorted(Recording(copy).messages(), key=lambda m: m.publish_time)
        same_order = [(m.topic, m.data) for m in got] == [(m.topic, m.data) for m in src]
        print(f"replay of {n} messages ({len(topic_table.LOOP_TOPICS)} topics, 1 kHz, "
              f"{args.seconds:.0f} s) at rate {args.rate}: recorded {len(got)}, same order and "
              f"bytes: {same_order}")
        if len(got) == len(src):
            scale = 1.0 / args.rate
            send = [g.publish_time - int(s.log_time * scale) for g, s in zip(got, src, strict=True)]
            recv = [g.log_time - int(s.log_time * scale) for g, s in zip(got, src, strict=True)]
            ms, mr = statistics.median(send), statistics.median(recv)
            print(f"timing error, send time: {_stats([abs(o - ms) for o in send])}")
            print(f"timing error, receive time: {_stats([abs(o - mr) for o in recv])}")
        print(f"replayer: {stats.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

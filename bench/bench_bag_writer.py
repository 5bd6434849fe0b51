"""Write throughput of the recorder's bag writer (`blade_ros.bag_writer.BagWriter`) against the
reference implementation `rosbags.rosbag2.Writer` (MCAP storage), side by side in one run.

    python bench/bench_bag_writer.py [--steps 30000] [--reps 3]

Both write the same pre-serialized loop messages (sensor_voltages, actuator_command,
disturbance, plant_state per step, from `blade_ros.bag_writer.write_loop_series`'s sample layout:
real CDR of the installed types, sizes as the main job's) into a bag folder; ours with its
default zstd chunks and with none, rosbags' with none and with zstd chunks (its STORAGE
compression mode). Prints median messages per second, microseconds per message and the bag
size.

What `BagWriter` does that rosbags' MCAP writer (0.10, read in its source) does not, and the
recorder needs: a flush of the open chunk every ``flush_period`` (rosbags closes a chunk only
at 1 MiB, so a SIGKILL could lose about 0.5 s of the loop instead of 0.25 s), separate log
and publish times (rosbags writes one timestamp for both), attachments (the design file) and
metadata records (``blade_run``, ``blade_recorder``, node parameters), record CRCs, and
per-message sequence numbers.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _messages(steps: int) -> list[tuple[str, str, bytes]]:
    """One step's four loop messages, serialized by rclpy, repeated ``steps`` times with the
    noise-like payload of a run (random floats; sizes as recorded)."""
    from rclpy.serialization import serialize_message

    from blade_ros import topics

    rng = np.random.default_rng(1)
    sizes = {"sensor_voltages": ("us", 24), "actuator_command": ("ua_dot", 24),
             "disturbance": ("w", 72), "plant_state": ("f", 3)}
    out = []
    for k in range(steps):
        for name, (field, n) in sizes.items():
            spec = topics.by_name(name)
            msg = topics.message_class(spec.type_name)()
            msg.k = k
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                    1_000_000_000)
            setattr(msg, field, rng.standard_normal(n).tolist())
            if name == "actuator_command":
                msg.ua = rng.standard_normal(n).tolist()
            msg.design = "ab" * 32
            if hasattr(msg, "auth"):
                msg.auth = rng.bytes(32).hex()
            out.append((topics.resolve(name), spec.type_name, bytes(serialize_message(msg))))
    return out


def _ours(path: Path, msgs: list[tuple[str, str, bytes]], compression: str) -> float:
    from blade_ros import topics
    from blade_ros.bag_writer import BagWriter

    w = BagWriter(path, compression=compression)
    chans: dict[str, Any] = {}
    t0 = time.perf_counter()
    for i, (topic, type_name, data) in enumerate(msgs):
        st = chans.get(topic)
        if st is None:
            spec = topics.by_resolved_name(topic)
            assert spec is not None
            st = chans[topic] = w.add_topic(topic, type_name, [topics.qos_settings(spec.qos)])
        w.write(st, data, i * 250_000, i * 250_000)
    w.close()
    return time.perf_counter() - t0


def _rosbags(path: Path, msgs: list[tuple[str, str, bytes]], compression: str) -> float:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from blade_ros.msgdefs import full_definition, type_hash

    t0 = time.perf_counter()
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":  # chunk compression: rosbag2's STORAGE mode
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        conns: dict[str, Any] = {}
        for i, (topic, type_name, data) in enumerate(msgs):
            c = conns.get(topic)
            if c is None:
                c = conns[topic] = w.add_connection(topic, type_name,
                                                    msgdef=full_definition(type_name),
                                                    rihs01=type_hash(type_name))
            w.write(c, i * 250_000, data)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    msgs = _messages(args.steps)
    n = len(msgs)
    times: dict[str, list[float]] = {"BagWriter zstd": [], "rosbags zstd": [],
                                     "BagWriter none": [], "rosbags none": []}
    sizes: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="bench-bagw-") as tmp:
        for rep in range(args.reps):
            for name, runs in times.items():
                bag = Path(tmp) / f"{name.replace(' ', '_')}_{rep}"
                kind, comp = name.split()
                dt = (_rosbags if kind == "rosbags" else _ours)(bag, msgs, comp)
                runs.append(dt)
                sizes[name] = sum(p.stat().st_size for p in bag.iterdir())
    print(f"{n} messages ({args.steps} steps x 4 loop topics), {args.reps} reps alternated; "
          f"medians")
    print(f"{'writer':16s} {'msgs/s':>10s} {'us/msg':>8s} {'bag MB':>8s}")
    for name, ts in times.items():
        t = statistics.median(ts)
        print(f"{name:16s} {n / t:10.0f} {1e6 * t / n:8.2f} {sizes[name] / 1e6:8.2f}")


if __name__ == "__main__":
    main()

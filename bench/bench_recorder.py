"""Recorder benchmark: every message of the loop at 1 kHz recorded, and the maximum rate.

1. The loop's topic set (sensor_voltages, disturbance, modal_estimate, actuator_command,
   plant_state, /clock: 6 messages per step) at 1 kHz for ``--seconds`` (default 60): the
   recorder (`blade record`, a separate process) must receive every message (counters equal to
   what was published, zero step gaps). Prints messages/s and the file size per minute.
2. Maximum sustained rate: small messages (SensorVoltages, 8 channels) published at increasing
   rates for ``--burst-seconds`` each; the highest rate the publisher reached with zero loss is
   printed as the maximum sustained recording rate.

Run: ``python bench/bench_recorder.py [--seconds 60] [--rates 5000 10000 20000 30000]``
(in the project's venv, after tools/setup_ros.sh). Uses its own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording

BLADE = str(Path(sys.prefix) / "bin" / "blade")
# Sizes of an ATR-like loop: 8 sensors, 20 elements, 24 actuators, 16 modal states, 3 nodes.
N_SENSORS, N_ELEMENTS, N_ACT, N_X, N_SEL = 8, 20, 24, 16, 3


def _recorder(out: Path, topics: list[str], *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [BLADE, "record", "-o", str(out), "--no-node-parameters", "--topics", *topics, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _finish(proc: subprocess.Popen[str]) -> str:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode != 0:
        msg = f"recorder failed ({proc.returncode}): {err}"
        raise RuntimeError(msg)
    return err


def _wait_matched(pubs: list[Any], timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in pubs):
        if time.monotonic() > end:
            msg = "the recorder did not subscribe within 30 s"
            raise RuntimeError(msg)
        time.sleep(0.01)
    time.sleep(0.5)  # let the reader side match too


def loop_messages() -> dict[str, Any]:
    """One message per loop topic, sized like the ATR loop."""
    m = {s.name: topic_table.message_class(s.type_name)() for s in topic_table.LOOP_TOPICS}
    m["sensor_voltages"].us = [0.1] * N_SENSORS
    m["disturbance"].n_elements = N_ELEMENTS
    m["disturbance"].w = [1.0] * (6 * N_ELEMENTS)
    m["modal_estimate"].x_hat = [0.01] * N_X
    m["actuator_command"].ua_dot = [5.0] * N_ACT
    m["actuator_command"].ua = [100.0] * N_ACT
    m["plant_state"].nodes = list(range(1, N_SEL + 1))
    for f in ("f", "m", "v", "omega"):
        setattr(m["plant_state"], f, [0.5] * (3 * N_SEL))
    return m


def bench_loop(ctx: Any, seconds: float, rate_hz: float, workdir: Path, compression: str
               ) -> None:
    """Part 1: the loop topic set at ``rate_hz`` for ``seconds``."""
    from rclpy.duration import Duration
    from rclpy.node import Node

    out = workdir / f"loop_{compression}.mcap"
    proc = _recorder(out, [s.name for s in topic_table.LOOP_TOPICS], "--compression",
                     compression)
    node = Node("bench_loop", context=ctx)
    pubs = {s.name: node.create_publisher(topic_table.message_class(s.type_name), s.name,
                                          topic_table.qos_profile(s.qos))
            for s in topic_table.LOOP_TOPICS}
    _wait_matched(list(pubs.values()))
    msgs = loop_messages()
    sent = 0
    late_ms = 0.0
    t0 = time.monotonic()
    steps = int(seconds * rate_hz)
    for k in range(steps):
        due = t0 + k / rate_hz
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        else:
            late_ms = max(late_ms, (now - due) * 1e3)
        sec, nsec = divmod(k * int(1e9 / rate_hz), 1_000_000_000)
        for name, m in msgs.items():
            if name == "/clock":
                m.clock.sec, m.clock.nanosec = sec, nsec
            else:
                m.k = k
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            pubs[name].publish(m)
            sent += 1
    elapsed = time.monotonic() - t0
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=10))
    time.sleep(0.5)
    _finish(proc)
    node.destroy_node()
    counters = Recording(out).counters()
    received = sum(c["received"] for c in counters.values())
    gaps = sum(c["gaps"] for c in counters.values())
    lost = sent - received
    size = out.stat().st_size
    print(f"loop topic set ({len(msgs)} topics) at {rate_hz:.0f} Hz for {elapsed:.1f} s, "
          f"compression {compression}: published {sent}, recorded {received}, lost {lost}, "
          f"step gaps {gaps}; {received / elapsed:.0f} msgs/s; file {size / 1e6:.1f} MB = "
          f"{size / elapsed * 60 / 1e6:.1f} MB per minute; publisher max lateness "
          f"{late_ms:.1f} ms", flush=True)
    for topic, c in counters.items():
        print(f"  {topic}: {c}", flush=True)


def bench_rate(ctx: Any, rate: float, seconds: float, workdir: Path) -> tuple[bool, float]:
    """Part 2: one burst of small messages at ``rate`` msgs/s; returns (lossless, rate done)."""
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.serialization import serialize_message

    out = workdir / f"rate_{int(rate)}.mcap"
    spec = topic_table.SENSOR_VOLTAGES
    proc = _recorder(out, [spec.name])
    node = Node("bench_rate", context=ctx)
    depth = max(1000, int(rate))  # 1 s of writer history, as the loop topics keep at 1 kHz
    pub = node.create_publisher(topic_table.message_class(spec.type_name), spec.name,
                                topic_table.qos_profile(spec.qos, depth=depth))
    _wait_matched([pub])
    m = loop_messages()["sensor_voltages"]
    template = bytearray(serialize_message(m))
    k_offset = 20  # empty frame_id: k is the first 8-aligned slot after the header
    tick = 0.001
    per_tick = rate * tick
    sent = 0
    t0 = time.monotonic()
    n_total = int(rate * seconds)
    while sent < n_total:
        due_count = min(n_total, int((time.monotonic() - t0) / tick * per_tick) + 1)
        while sent < due_count:
            struct.pack_into("<Q", template, k_offset, sent)
            pub.publish(bytes(template))
            sent += 1
        next_tick = t0 + (sent / per_tick) * tick
        delay = next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - t0
    pub.wait_for_all_acked(Duration(seconds=10))
    time.sleep(0.5)
    _finish(proc)
    node.destroy_node()
    c = Recording(out).counters()[topic_table.resolve(spec.name)]
    achieved = sent / elapsed
    ok = c["received"] == sent and c["gaps"] == 0 and c["out_of_order"] == 0
    print(f"rate {rate:.0f} msgs/s target, {achieved:.0f} achieved for {elapsed:.1f} s: "
          f"publisher depth {depth}: published {sent}, recorded {c['received']}, "
          f"gaps {c['gaps']} -> "
          f"{'no loss' if ok else 'LOSS'}", flush=True)
    return ok, achieved


def main() -> int:
    """Run both parts and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="loop run length (s)")
    parser.add_argument("--loop-rate", type=float, default=1000.0, help="loop rate (Hz)")
    parser.add_argument("--compression", default="none", choices=("none", "zstd", "lz4"))
    parser.add_argument("--rates", type=float, nargs="+",
                        default=[5000, 10000, 20000, 30000, 40000])
    parser.add_argument("--burst-seconds", type=float, default=10.0,
                        help="length of each rate step (s); longer than the 1 s writer history, "
                        "so a recorder slower than the rate cannot hide behind buffering")
    parser.add_argument("--skip-loop", action="store_true", help="skip part 1")
    parser.add_argument("--skip-rates", action="store_true", help="skip part 2")
    args = parser.parse_args()
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
            work = Path(tmp)
            if not args.skip_loop:
                bench_loop(ctx, args.seconds, args.loop_rate, work, args.compression)
            if args.skip_rates:
                return 0
            best = 0.0
            for rate in args.rates:
                ok, achieved = bench_rate(ctx, rate, args.burst_seconds, work)
                if not ok:
                    break
                best = max(best, achieved)
                if achieved < 0.95 * rate:
                    print("  (the publisher could not reach the target; stopping the ramp)")
                    break
            print(f"maximum sustained recording rate with zero loss: {best:.0f} msgs/s "
                  f"(small messages, {len(bytes(template_message()))} B each)", flush=True)
    finally:
        rclpy.shutdown(context=ctx)
    return 0


def template_message() -> bytes:
    """The serialized small message of part 2."""
    from rclpy.serialization import serialize_message

    return bytes(serialize_message(loop_messages()["sensor_voltages"]))


if __name__ == "__main__":
    sys.exit(main())

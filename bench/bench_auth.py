"""What message authentication and writer pinning cost (`blade_node_base.auth`).

1. **Per message** (one process, the ATR default design's real message sizes): encode
   without / with the HMAC tag, decode + verify + pin, and a take through rcl with the
   publisher's GID (`blade_ros.rcl_compat.take_with_source`) against rclpy's raw take
   (`blade_ros.rcl_compat.take_message`) of the same queued messages; medians over
   ``--reps`` batches. The per-step figure adds what one lockstep step of the three-node
   set does: 3 messages signed (sensor, estimate, command), 3 verified, 3 taken with the
   GID.
2. **Lockstep throughput**: three-node runs of ``--steps`` steps, authentication on (the
   default) and off (``authenticate:=false`` on every node; writer pinning stays on),
   alternating, ``--loops`` times each; medians of steps/s and their ratio.

    python bench/bench_auth.py [--reps 7] [--steps 3000] [--loops 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

N_BATCH = 2000


def _messages(n_x: int) -> dict[str, dict[str, Any]]:
    rng = np.random.default_rng(0)
    header = {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": ""}
    d = "0" * 64
    return {
        "sensor_voltages": {"header": header, "k": 7, "us": rng.normal(size=24),
                            "applied_k": 6, "applied_ua_dot": rng.normal(size=24),
                            "design": d},
        "modal_estimate": {"header": header, "k": 7, "x_hat": rng.normal(size=n_x),
                           "innovation_norm": 0.1, "covariance_trace": 1.0, "design": d},
        "actuator_command": {"header": header, "k": 7, "ua_dot": rng.normal(size=24),
                             "ua": rng.normal(size=24), "design": d},
    }


def _per_call_us(fn: Any, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(N_BATCH):
            fn()
        times.append((time.perf_counter() - t) / N_BATCH * 1e6)
    return statistics.median(times)


def codec_costs(reps: int, n_x: int) -> dict[str, float]:
    """Median µs per message of each part, summed over the three loop messages."""
    from blade_node_base.auth import Authenticator, WriterPin
    from blade_node_base.wire import FlatCodec
    from blade_ros import topics

    key = os.urandom(32)
    totals = {"encode": 0.0, "encode+tag": 0.0, "decode": 0.0, "decode+verify+pin": 0.0}
    for name, fields in _messages(n_x).items():
        spec = topics.by_name(name)
        plain, signed = FlatCodec(spec.type_name), FlatCodec(spec.type_name,
                                                             Authenticator(key, name))
        data = signed.encode(fields)
        pin = WriterPin(set)
        gid = bytes(16)

        def check(codec: FlatCodec = signed, data: bytes = data, pin: WriterPin = pin,
                  gid: bytes = gid) -> None:
            msg = codec.decode(data)
            assert codec.authentic(data, msg)
            pin.admit(gid)

        totals["encode"] += _per_call_us(lambda p=plain, f=fields: p.encode(f), reps)
        totals["encode+tag"] += _per_call_us(lambda s=signed, f=fields: s.encode(f), reps)
        totals["decode"] += _per_call_us(lambda p=plain, b=data: p.decode(b), reps)
        totals["decode+verify+pin"] += _per_call_us(check, reps)
    return totals


def take_costs(reps: int) -> tuple[float, float]:
    """Median µs per take of a queued 544-byte message: rclpy raw take, rcl take with GID."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    from blade_ros import topics
    from blade_ros.rcl_compat import take_message, take_with_source

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_auth", context=ctx)
    cls = topics.message_class(topics.ACTUATOR_COMMAND.type_name)
    qos = QoSProfile(depth=N_BATCH)
    pub = node.create_publisher(cls, "bench_auth_take", qos)
    sub = node.create_subscription(cls, "bench_auth_take", lambda _m: None, qos, raw=True)
    payload = bytes(544)
    out: dict[str, list[float]] = {"rclpy": [], "rcl+gid": []}
    try:
        time.sleep(1.0)  # discovery
        for i in range(2 * reps):
            for _ in range(N_BATCH):
                pub.publish(payload)
            time.sleep(0.3)
            kind = "rclpy" if i % 2 == 0 else "rcl+gid"
            t, n = time.perf_counter(), 0
            while True:
                got = take_message(sub) if kind == "rclpy" else take_with_source(sub)
                if got is None:
                    break
                n += 1
            out[kind].append((time.perf_counter() - t) / max(n, 1) * 1e6)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return statistics.median(out["rclpy"]), statistics.median(out["rcl+gid"])


def lockstep(steps: int, loops: int) -> tuple[list[float], list[float]]:
    """steps/s of three-node lockstep runs, authentication on / off, alternating."""
    from blade_bringup import LoopConfig, run_processes
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    design = str(design_for("atr", DesignParameters()))
    rates: dict[bool, list[float]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2 * loops):
            auth = i % 2 == 0
            off = {} if auth else {"authenticate": False}
            cfg = LoopConfig(design, duration=steps / 1000, sim=dict(off),
                             estimator=dict(off), lqr=dict(off), log_level="warn")
            wd = Path(tmp) / f"run{i}"
            wd.mkdir()
            s = run_processes(cfg, str(wd))
            rates[auth].append(float(s.sim["steps_per_s"]))
    return rates[True], rates[False]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--loops", type=int, default=3)
    args = ap.parse_args()
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for, load_design

    n_x = load_design(design_for("atr", DesignParameters())).Ad.shape[0]
    a, b, c = os.getloadavg()
    print(f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} CPUs; estimate of "
          f"{n_x} states")
    costs = codec_costs(args.reps, n_x)
    print("per step, the three loop messages summed (median us): " + ", ".join(
        f"{k} {v:.2f}" for k, v in costs.items()))
    rclpy_take, gid_take = take_costs(args.reps)
    print(f"take per message (median us): rclpy raw {rclpy_take:.2f}, rcl with publisher GID "
          f"{gid_take:.2f} (+{gid_take - rclpy_take:.2f})")
    added = (costs["encode+tag"] - costs["encode"]) + (
        costs["decode+verify+pin"] - costs["decode"]) + 3 * (gid_take - rclpy_take)
    print(f"added per lockstep step (3 signed, 3 verified + pinned, 3 taken with GID): "
          f"{added:.1f} us")
    on, off = lockstep(args.steps, args.loops)
    print(f"lockstep three-node {args.steps} steps, steps/s: authenticated "
          f"{[round(x) for x in on]} median {statistics.median(on):.0f}; authentication off "
          f"{[round(x) for x in off]} median {statistics.median(off):.0f}; ratio "
          f"{statistics.median(on) / statistics.median(off):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

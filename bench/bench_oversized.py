"""Oversized messages from a keyless peer: where their memory stays, and what the loop pays.

1. **Where** (``--where``, one reader process per variant, a writer process beside it): a raw
   subscription of ``sensor_voltages`` with the loop's lockstep QoS (reliable, KEEP_LAST
   1000), taken as the nodes take (`blade_ros.rcl_compat.take_with_source`); the writer
   publishes ``--count`` messages of each of ``--doubles`` float64 (one array) and waits until
   they are acknowledged (they are then in the reader's DDS history); the reader's RSS
   (``VmRSS``) before, with the messages queued, and after it took and dropped them all. The
   variants switch off one part of the fix each, so the differences are each source's share:

   - ``rmw default, no limit, no shrink``: before the fix (rmw_fastrtps's reader policy
     PREALLOCATED_WITH_REALLOC, every message copied into Python, the take buffer kept at
     the largest message);
   - ``rmw default, no limit``: + the take buffer shrunk after a large take (source a);
   - ``rmw default``: + the size check before the copy into Python (source b);
   - ``DYNAMIC``: + the readers' DYNAMIC policy (`blade_ros.dds_memory`; source c): the fix.

2. **The loop** (``--loop``): a lockstep three-node run (`blade_bringup.run_processes`) of
   ``--steps`` steps without a peer, and for each of ``--doubles`` one with the keyless peer
   of ``tests/nodes/oversized.py`` sending ``--count`` messages of that many doubles on
   ``sensor_voltages``, ``actuator_command`` and ``modal_estimate`` (same seed). Per node: the
   RSS of its process at its end (the last ``VmRSS`` read from ``/proc`` every 0.2 s while it
   ran, and ``rss_mb`` of its summary where it reports one) against the clean run's, its
   peak (``VmHWM``) and its rejections; then whether the node-6 RMS is the clean run's bit
   for bit, the watchdog trips and the verdict. ``--pythonpath DIR`` runs the nodes from
   another checkout (e.g. ``git archive main | tar -x -C /tmp/main``: the code before the
   fix; this process then runs from a temporary directory, so that the nodes' ``-m`` does
   not find this checkout first), ``--rmw-default`` with rmw_fastrtps's own reader policy
   (``RMW_FASTRTPS_USE_QOS_FROM_XML=0``).

3. **Throughput** (``--throughput``): lockstep three-node runs of ``--steps`` steps with the
   readers' DYNAMIC policy and with rmw_fastrtps's own (``RMW_FASTRTPS_USE_QOS_FROM_XML=0``),
   alternating, ``--loops`` times each; medians of steps/s.

    python bench/bench_oversized.py [--where] [--loop] [--throughput] [--count 10]
        [--doubles 1000000,10000000] [--steps 6000] [--loops 3] [--pythonpath DIR]
        [--rmw-default]

Without a part named, all three run. MB = 10**6 bytes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_DOMAIN_ID", str(160 + os.getpid() % 40))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

REPO = Path(__file__).resolve().parents[1]
_MB = 1e6
#: The variants of part 1: (name, environment, size limit on, shrink on).
VARIANTS = (
    ("rmw default, no limit, no shrink", {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"}, False, False),
    ("rmw default, no limit", {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"}, False, True),
    ("rmw default", {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"}, True, True),
    ("DYNAMIC (the fix)", {}, True, True),
)
NODE_MODULES = {"blade_sim_node.main": "blade_sim", "estimator_node.main": "estimator",
                "lqr_node.main": "lqr"}


def _rss(pid: int | str = "self") -> dict[str, int]:
    """VmRSS and VmHWM of a process (bytes); empty when it is gone."""
    out = {}
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0]) * 1024
    return out


# -- part 1: one reader, one writer ---------------------------------------------------------


def _reader(args: argparse.Namespace) -> int:
    """The reader of part 1 (a child process): prints one JSON line of its RSS figures."""
    from rclpy.node import Node

    from blade_ros import rcl_compat, topics
    from blade_ros.session import ros_session

    spec = topics.SENSOR_VOLTAGES
    if not args.shrink:
        rcl_compat.KEEP_CAPACITY = 2**62  # this process only: the buffer keeps its size
    limit = (topics.max_message_bytes(spec, {"n_sensors": 24, "n_actuators": 24})
             if args.limit else None)
    with ros_session(["bench_oversized_reader"]) as (context, _stop):
        node = Node("bench_reader", context=context)
        sub = node.create_subscription(topics.message_class(spec.type_name), args.topic,
                                       lambda _d, _i: None, topics.loop_qos(spec, "lockstep"),
                                       raw=True)
        ready = Path(args.ready)
        ready.write_text("subscribed\n")
        before = _rss()["VmRSS"]
        done = Path(args.done)
        end = time.monotonic() + args.timeout
        while not done.exists() and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)
        queued = _rss()["VmRSS"]
        taken = oversized = 0
        t0 = time.perf_counter()
        while (got := rcl_compat.take_with_source(sub, limit)) is not None:
            taken += 1
            oversized += "oversized" in got[1]
            del got
        take_s = time.perf_counter() - t0
        capacity = rcl_compat.take_buffer_capacity(sub)
        time.sleep(0.5)
        after = _rss()
        print(json.dumps({"before": before, "queued": queued, "after": after["VmRSS"],
                          "peak": after["VmHWM"], "taken": taken, "oversized": oversized,
                          "take_ms": 1e3 * take_s / max(taken, 1),
                          "capacity": capacity, "policy_env": os.environ.get(
                              "RMW_FASTRTPS_USE_QOS_FROM_XML", "")}), flush=True)
        node.destroy_node()
    return 0


def _writer(args: argparse.Namespace) -> int:
    """The writer of part 1 (a child process): ``--count`` messages, acknowledged."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from blade_node_base.wire import FlatCodec
    from blade_ros import topics

    spec = topics.SENSOR_VOLTAGES
    rclpy.init()
    node = Node("bench_writer")
    pub = node.create_publisher(topics.message_class(spec.type_name), args.topic, QoSProfile(
        depth=args.count, reliability=ReliabilityPolicy.RELIABLE))  # type: ignore[no-untyped-call]
    end = time.monotonic() + args.timeout
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.05)
    import numpy as np

    data = FlatCodec(spec.type_name).encode({
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "k": 1,
        "us": np.full(args.doubles, 1e-3), "applied_k": -1, "applied_ua_dot": [],
        "design": "0" * 64})
    for _ in range(args.count):
        pub.publish(data)
    acked = pub.wait_for_all_acked(Duration(seconds=max(end - time.monotonic(), 1.0)))
    Path(args.done).write_text(f"acked {acked}\n")
    time.sleep(2.0)  # stay matched until the reader has measured
    node.destroy_node()
    rclpy.shutdown()
    return 0 if acked else 1


def where(count: int, doubles: int, timeout: float) -> list[dict[str, Any]]:
    """Part 1 for one message size: every variant, its figures."""
    from blade_ros.dds_memory import dds_memory_environment

    rows = []
    for n, (name, extra, limit, shrink) in enumerate(VARIANTS):
        with tempfile.TemporaryDirectory() as tmp:
            env = {k: v for k, v in os.environ.items()
                   if k not in ("FASTRTPS_DEFAULT_PROFILES_FILE",
                                "RMW_FASTRTPS_USE_QOS_FROM_XML")}
            env.update(extra)
            dds_memory_environment(env)
            topic = f"bench_oversized_{os.getpid()}_{n}"
            ready, done = Path(tmp, "ready"), Path(tmp, "done")
            common = ["--topic", topic, "--ready", str(ready), "--done", str(done),
                      "--count", str(count), "--doubles", str(doubles),
                      "--timeout", str(timeout)]
            reader = subprocess.Popen(
                [sys.executable, __file__, "--role", "reader", *common,
                 *(["--limit"] if limit else []), *(["--shrink"] if shrink else [])],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            t_end = time.monotonic() + timeout
            while not ready.exists() and time.monotonic() < t_end and reader.poll() is None:
                time.sleep(0.05)
            writer = subprocess.Popen([sys.executable, __file__, "--role", "writer", *common],
                                      env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True)
            out, err = reader.communicate(timeout=timeout + 60)
            writer.communicate(timeout=60)
            if reader.returncode != 0 or not out.strip():
                print(f"  {name}: reader failed ({reader.returncode}): {err[-600:]}")
                continue
            row = json.loads(out.strip().splitlines()[-1])
            row["name"] = name
            rows.append(row)
    return rows


def print_where(count: int, doubles: int, rows: list[dict[str, Any]]) -> None:
    print(f"\n{count} messages of {doubles:.0e} doubles ({8 * doubles / _MB:.0f} MB each) "
          "queued on one reader, then taken:")
    print(f"  {'variant':<34} {'queued':>8} {'after':>8} {'peak':>8} {'buffer':>8} "
          f"{'taken':>6} {'dropped':>7} {'take':>7}")
    print(f"  {'':<34} {'+MB':>8} {'+MB':>8} {'MB':>8} {'MB':>8} {'':>6} {'':>7} "
          f"{'ms each':>7}")
    for r in rows:
        print(f"  {r['name']:<34} {(r['queued'] - r['before']) / _MB:>+8.1f} "
              f"{(r['after'] - r['before']) / _MB:>+8.1f} {r['peak'] / _MB:>8.1f} "
              f"{r['capacity'] / _MB:>8.2f} {r['taken']:>6} {r['oversized']:>7} "
              f"{r['take_ms']:>7.1f}")
    by = {r["name"]: r["after"] - r["before"] for r in rows}
    names = [v[0] for v in VARIANTS]
    if all(n in by for n in names):
        a, b, c, d = (by[n] for n in names)
        print(f"  what stays, by source: (a) take buffer {(a - b) / _MB:+.1f} MB, (b) the copy "
              f"into Python {(b - c) / _MB:+.1f} MB, (c) the DDS reader's payloads "
              f"{(c - d) / _MB:+.1f} MB, left with the fix {d / _MB:+.1f} MB")


# -- part 2: the loop -----------------------------------------------------------------------


def _node_children(ppid: int) -> dict[int, str]:
    out = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
            argv = Path(entry.path, "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) != ppid:
            continue
        args = [a.decode(errors="replace") for a in argv]
        for i, a in enumerate(args[:-1]):
            if a == "-m" and args[i + 1] in NODE_MODULES:
                out[int(entry.name)] = NODE_MODULES[args[i + 1]]
    return out


@contextlib.contextmanager
def sampled_nodes(period: float = 0.2) -> Iterator[dict[str, dict[str, int]]]:
    """RSS of this process's node children while the block runs: per node name, the last
    ``VmRSS`` and ``VmHWM`` read (bytes)."""
    last: dict[str, dict[str, int]] = {}
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            for pid, name in _node_children(os.getpid()).items():
                st = _rss(pid)
                if "VmRSS" in st:
                    last[name] = st
            stop.wait(period)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    try:
        yield last
    finally:
        stop.set()
        t.join()


def loop_run(design: str, steps: int, key: Path, peer: tuple[int, int] | None,
             pythonpath: str | None, extra_env: dict[str, str] | None = None
             ) -> dict[str, Any]:
    """One lockstep three-node run, with the oversized peer (count, doubles) or without."""
    from blade_bringup import LoopConfig, run_processes
    from blade_model.designfile import load_design

    node_env = dict(extra_env or {})
    if pythonpath:
        node_env["PYTHONPATH"] = pythonpath
    cfg = LoopConfig(design, duration=steps / 1000, seed=3, log_level="warn",
                     key_file=str(key),
                     node_env={n: dict(node_env) for n in ("blade_sim", "estimator", "lqr")})
    proc = None
    if peer is not None:
        env = dict(os.environ)
        env.pop("PYTHONPATH", None)
        proc = subprocess.Popen(
            [sys.executable, "-m", "tests.nodes.oversized", "--digest",
             load_design(design).digest, "--count", str(peer[0]), "--doubles", str(peer[1])],
            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent: dict[str, Any] = {}
    t0 = time.monotonic()
    try:
        with sampled_nodes() as rss:
            s = run_processes(cfg)
        returned = time.time()
    finally:
        if proc is not None:
            out, err = proc.communicate(timeout=900)
            lines = out.strip().splitlines()
            sent = json.loads(lines[-1]) if lines else {"error": err[-500:]}
    nodes = s.nodes()
    return {"summary": s, "rss": dict(rss), "sent": sent, "returned": returned,
            "wall": time.monotonic() - t0, "steps_per_s": s.sim["steps_per_s"],
            "reported": {n: c.get("rss_mb") for n, c in nodes.items()},
            "rejected": {n: c.get("rejected", {}) for n, c in nodes.items()}}


def print_loop(clean: dict[str, Any], runs: list[tuple[str, dict[str, Any]]]) -> None:
    print(f"\n{'run':<28} {'node':<10} {'RSS end':>8} {'vs clean':>9} {'reported':>9} "
          f"{'peak':>8}  rejected")
    print(f"{'':<28} {'':<10} {'MB':>8} {'MB':>9} {'MB':>9} {'MB':>8}")
    for label, r in [("clean", clean), *runs]:
        for node in ("blade_sim", "estimator", "lqr"):
            st = r["rss"].get(node, {})
            base = clean["rss"].get(node, {}).get("VmRSS")
            end = st.get("VmRSS")
            diff = "-" if end is None or base is None else f"{(end - base) / _MB:+.1f}"
            rep = r["reported"].get(node)
            print(f"{label:<28} {node:<10} "
                  f"{'-' if end is None else f'{end / _MB:.1f}':>8} {diff:>9} "
                  f"{'-' if rep is None else f'{rep:.1f}':>9} "
                  f"{st.get('VmHWM', 0) / _MB:>8.1f}  {r['rejected'].get(node) or '{}'}")
        s = r["summary"]
        verdict, reasons = s.verdict()
        same = s.sim["rms"] == clean["summary"].sim["rms"]
        lqr = s.lqr or {}
        sent = r["sent"]
        print(f"{'':<28} {s.sim['steps']} steps, {r['steps_per_s']:.0f} steps/s, "
              f"RMS {'bit-identical to' if same else 'DIFFERS from'} the clean run, watchdog "
              f"trips {lqr.get('watchdog_trips', 0)}, commands without estimate "
              f"{lqr.get('stale_commands', 0) + lqr.get('fallback_commands', 0)}, verdict "
              f"{verdict}" + (f" ({len(reasons)} reasons)" if reasons else ""))
        if sent:
            print(f"{'':<28} peer: {sent.get('count')} x {sent.get('bytes')} bytes, acked "
                  f"{sent.get('acked')} in {sent.get('seconds')} s")
        for reason in reasons:
            print(f"{'':<28} - {reason[:300]}")


# -- part 3: throughput ---------------------------------------------------------------------


def throughput(design: str, steps: int, loops: int, key: Path) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"DYNAMIC": [], "rmw default": []}
    for _ in range(loops):
        for name, env in (("DYNAMIC", {}), ("rmw default",
                                            {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"})):
            r = loop_run(design, steps, key, None, None, env)
            out[name].append(r["steps_per_s"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--where", action="store_true")
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--throughput", action="store_true")
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--doubles", default="1000000,10000000")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--loops", type=int, default=3)
    ap.add_argument("--pythonpath", default=None)
    ap.add_argument("--rmw-default", action="store_true")
    ap.add_argument("--timeout", type=float, default=300.0)
    # the children of part 1
    ap.add_argument("--role", choices=("reader", "writer"), help=argparse.SUPPRESS)
    ap.add_argument("--topic", help=argparse.SUPPRESS)
    ap.add_argument("--ready", help=argparse.SUPPRESS)
    ap.add_argument("--done", help=argparse.SUPPRESS)
    ap.add_argument("--limit", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--shrink", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "reader":
        return _reader(args)
    if args.role == "writer":
        args.doubles = int(args.doubles)
        return _writer(args)
    sizes = [int(float(d)) for d in args.doubles.split(",") if d]
    everything = not (args.where or args.loop or args.throughput)
    print(f"load average {os.getloadavg()[0]:.2f} at the start; {os.cpu_count()} cores")
    if args.where or everything:
        print("\n== 1. where the memory stays (one reader process per variant)")
        for d in sizes:
            print_where(args.count, d, where(args.count, d, args.timeout))
    if not (args.loop or args.throughput or everything):
        return 0
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for
    from blade_node_base.auth import write_key

    design = str(design_for("atr", DesignParameters()))
    with tempfile.TemporaryDirectory() as tmp:
        key = write_key(Path(tmp, "loop.key"))
        if args.loop or everything:
            env = {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"} if args.rmw_default else {}
            if args.pythonpath:
                os.chdir(tmp)
            print(f"\n== 2. lockstep three-node runs of {args.steps} steps, seed 3"
                  + (f", nodes from {args.pythonpath}" if args.pythonpath else "")
                  + (", rmw_fastrtps's reader policy" if args.rmw_default else ""))
            clean = loop_run(design, args.steps, key, None, args.pythonpath, env)
            runs = [(f"{args.count} x {d:.0e} doubles", loop_run(
                design, args.steps, key, (args.count, d), args.pythonpath, env))
                for d in sizes]
            print_loop(clean, runs)
        if args.throughput or everything:
            print(f"\n== 3. lockstep throughput, {args.steps} steps, {args.loops} alternating "
                  "runs each (steps/s)")
            res = throughput(design, args.steps, args.loops, key)
            for name, v in res.items():
                print(f"  {name:<12} median {statistics.median(v):7.1f}  "
                      f"({', '.join(f'{x:.0f}' for x in v)})")
            ratio = statistics.median(res["DYNAMIC"]) / statistics.median(res["rmw default"])
            print(f"  DYNAMIC / rmw default: {ratio:.3f}")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())

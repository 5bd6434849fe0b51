"""rclpy's ``EventsExecutor`` (``rclpy.experimental``) against the project's `LoopExecutor`
(`blade_ros.executor`), side by side in one run.

1. **Probe** (one process): is a guard condition's callback run (the lockstep plant pumps
   its steps with one), does a message reach a typed subscription, a raw one with a
   data-only callback and a raw one with ``(data, info)`` (the loop nodes' and the
   recorder's kind) under each executor? A failure is printed as the exception it raised.
2. **The loop**, all nodes in one process (`blade_bringup.run_in_process`, ATR default
   design at 1 kHz; EventsExecutor put in through `blade_ros.executor.make_executor`, which
   does not offer it): lockstep steps/s (``--lockstep-seconds`` of sim time) and realtime
   commands on time (``--realtime-seconds``, the delay-aware design for d = 2,
   ``on_time_fraction`` of the plant's summary); each run is a child process (a crash stays
   there), the executors alternate, ``--reps`` times; medians. An executor that fails is
   reported with its exception and not run again.
3. **A bare 3-process ring** with typed (not raw) subscriptions, so that both executors run
   it: plant -> estimator -> controller -> plant with the loop's message types and sizes
   (sensor 24 + 24 doubles, estimate 216, command 24 + 24) and the loop's QoS per mode, each
   process spinning the executor under test: lockstep rounds/s (``--ring-steps``) with CPU per
   round (user + system of the three processes), and realtime (plant timer at 1 kHz for
   ``--realtime-seconds``) the fraction of periods whose command arrived within d = 2 periods
   of its scheduled tick, with the command latency p50 / p99; alternating, ``--reps`` times;
   medians.

Which executor is the loop's default follows from what this prints: run

    python bench/bench_executor.py [--reps 3] [--lockstep-seconds 3] [--realtime-seconds 10]
        [--ring-steps 3000]

The machine's load average is printed with the figures: these are shared 2-core VMs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
_DOMAIN_BASE = 160 + os.getpid() % 40

EXECUTORS = ("loop", "events")
NAMES = {"loop": "LoopExecutor", "events": "EventsExecutor"}
RING_ROLES = ("plant", "estimator", "lqr")
RING_TOPICS = ("bench_ex_sensor", "bench_ex_estimate", "bench_ex_command")
DELAY = 2  # periods a realtime command may take
PERIOD_NS = 1_000_000
STOP = 2**64 - 1  # the step index (uint64) of the message that ends a ring run


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} CPUs"


def _executor(kind: str, context: Any) -> Any:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from blade_ros.executor import LoopExecutor

    return LoopExecutor(context=context)


def _failure(exc: BaseException) -> str:
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    return (f"{type(exc).__name__}: {exc} (raised by `{frame.line}` in {frame.name}, "
            f"{Path(frame.filename).name}:{frame.lineno})")


# -- 1. probe ------------------------------------------------------------------------------
def probe(kind: str) -> dict[str, str]:
    """Per subscription kind: "ok" or the exception the executor raised."""
    import rclpy
    from rclpy.node import Node

    from blade_ros import topics

    cls = topics.message_class(topics.SENSOR_VOLTAGES.type_name)
    qos = topics.qos_profile(topics.QosKind.LOOP)
    out = {}
    out["guard condition"] = _probe_guard(kind)
    for sub_kind in ("typed", "raw, data only", "raw, (data, info)"):
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        node = Node("bench_ex_probe", context=ctx)
        got: list[Any] = []
        if sub_kind == "typed":
            node.create_subscription(cls, "bench_ex_probe", got.append, qos)
        elif sub_kind == "raw, data only":
            node.create_subscription(cls, "bench_ex_probe", got.append, qos, raw=True)
        else:
            def with_info(data: Any, _info: Any, got: list[Any] = got) -> None:
                got.append(data)

            node.create_subscription(cls, "bench_ex_probe", with_info, qos, raw=True)
        pub = node.create_publisher(cls, "bench_ex_probe", qos)
        ex = _executor(kind, ctx)
        ex.add_node(node)
        try:
            end = time.monotonic() + 5
            while pub.get_subscription_count() < 1 and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            for k in range(3):
                m = cls()
                m.k = k
                pub.publish(m)
            end = time.monotonic() + 5
            while len(got) < 3 and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            out[sub_kind] = "ok" if len(got) == 3 else f"{len(got)} of 3 messages in 5 s"
        except Exception as exc:  # what the executor raises is the result
            out[sub_kind] = _failure(exc)
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    return out


def _probe_guard(kind: str) -> str:
    """A guard condition triggered once: "ok" or the exception."""
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("bench_ex_guard", context=ctx)
    fired: list[int] = []
    guard = node.create_guard_condition(lambda: fired.append(1))
    ex = _executor(kind, ctx)
    ex.add_node(node)
    try:
        guard.trigger()
        end = time.monotonic() + 2
        while not fired and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        return "ok" if fired else "not called in 2 s"
    except Exception as exc:  # what the executor raises is the result
        return _failure(exc)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


# -- 2. the loop in one process ------------------------------------------------------------
def loop_child(kind: str, mode: str, seconds: float, design: str) -> dict[str, Any]:
    """One in-process loop run under executor ``kind`` (a child process of the bench)."""
    import blade_ros.executor as bex
    from blade_bringup import LoopConfig, run_in_process

    if kind == "events":
        def events(context: Any, _kind: str | None = None) -> Any:
            return _executor("events", context)

        bex.make_executor = events  # type: ignore[assignment]
    cfg = LoopConfig(design, mode=mode, duration=seconds, parameter_services=False,
                     log_level="warn")
    try:
        s = run_in_process(cfg)
    except Exception as exc:  # what the executor raises is the result
        return {"ok": False, "error": _failure(exc)}
    sim = s.sim
    return {"ok": True, "steps": sim["steps"], "steps_per_s": sim["steps_per_s"],
            "on_time_fraction": sim.get("on_time_fraction"),
            "latency_us": sim.get("latency_us")}


def run_loop(kind: str, mode: str, seconds: float, design: str, domain: int) -> dict[str, Any]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    cmd = [sys.executable, __file__, "--loop-child", kind, mode, str(seconds), design]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False,
                             timeout=120 + 20 * seconds)
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"no result in {120 + 20 * seconds:.0f} s (hung)"}
    lines = [line for line in res.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = " | ".join(res.stderr.strip().splitlines()[-3:])
        return {"ok": False, "error": f"exit {res.returncode}: {tail}"}
    out: dict[str, Any] = json.loads(lines[-1])
    return out


# -- 3. the bare ring ----------------------------------------------------------------------
def ring_node(role: str, kind: str, mode: str, steps: int, seconds: float, out: str) -> int:
    """One process of the ring (a child of the bench); writes its figures to ``out``."""
    import numpy as np
    import rclpy
    from rclpy.node import Node

    from blade_ros import topics

    specs = (topics.SENSOR_VOLTAGES, topics.MODAL_ESTIMATE, topics.ACTUATOR_COMMAND)
    classes = [topics.message_class(s.type_name) for s in specs]
    sizes = {0: {"us": 24, "applied_ua_dot": 24}, 1: {"x_hat": 216},
             2: {"ua_dot": 24, "ua": 24}}
    i = RING_ROLES.index(role)
    prev = (i - 1) % 3
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node(f"bench_ex_{role}", context=ctx)
    pub = node.create_publisher(classes[i], RING_TOPICS[i], topics.loop_qos(specs[i], mode))
    rng = np.random.default_rng(i)
    values = {name: rng.normal(size=n).tolist() for name, n in sizes[i].items()}
    state: dict[str, Any] = {"done": False, "k": -1, "sent": {}, "recv": [], "t0": 0}

    def send(k: int) -> None:
        m = classes[i]()
        m.k = k
        for name, v in values.items():
            setattr(m, name, v)
        pub.publish(m)

    def relay(msg: Any) -> None:
        if "cpu0" not in state:  # CPU from the first message on (not discovery's)
            state["cpu0"] = os.times()
        send(int(msg.k))
        if int(msg.k) == STOP:
            state["done"] = True

    def on_command(msg: Any) -> None:
        k = int(msg.k)
        now = time.monotonic_ns()
        if k == STOP:
            state["done"] = True
        elif mode == "lockstep":
            state["recv"].append(k)
            if k + 1 < steps:
                send(k + 1)
            else:
                state["t_end"] = now
                send(STOP)
        else:
            state["recv"].append((k, now))

    def tick() -> None:
        now = time.monotonic_ns()
        k = (now - state["t0"]) // PERIOD_NS
        if k >= seconds * 1e9 / PERIOD_NS:
            if "t_end" not in state:
                state["t_end"] = now
                for _ in range(5):  # best effort: the stop message may be lost
                    send(STOP)
            return
        if k > state["k"]:
            state["k"] = k
            state["sent"][int(k)] = now
            send(int(k))

    node.create_subscription(classes[prev], RING_TOPICS[prev],
                             on_command if role == "plant" else relay,
                             topics.loop_qos(specs[prev], mode))
    ex = _executor(kind, ctx)
    ex.add_node(node)
    try:
        if role == "plant":
            end = time.monotonic() + 30
            while (pub.get_subscription_count() < 1
                   or node.count_publishers(RING_TOPICS[prev]) < 1) and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            settle = time.monotonic() + 1.5  # the rest of the ring discovers each other
            while time.monotonic() < settle:
                ex.spin_once(timeout_sec=0.05)
            cpu0 = os.times()
            state["t0"] = time.monotonic_ns()
            if mode == "lockstep":
                send(0)
            else:
                node.create_timer(PERIOD_NS / 1e9, tick)
            limit = time.monotonic() + 60 + 3 * seconds + steps / 100
            while "t_end" not in state and time.monotonic() < limit:
                ex.spin_once(timeout_sec=0.1)
            cpu = os.times()
            drain = time.monotonic() + 1.0  # the stop message goes round
            while not state["done"] and time.monotonic() < drain:
                ex.spin_once(timeout_sec=0.05)
            result: dict[str, Any] = {
                "cpu_s": cpu.user + cpu.system - cpu0.user - cpu0.system,
                "wall_s": (state.get("t_end", time.monotonic_ns()) - state["t0"]) / 1e9}
            if mode == "lockstep":
                result["rounds"] = len(state["recv"])
            else:
                periods = int(seconds * 1e9 / PERIOD_NS)
                late, lat = 0, []
                on_time = 0
                for k, t in state["recv"]:
                    sent = state["sent"].get(k)
                    if sent is not None:
                        lat.append((t - sent) / 1e3)
                    if t <= state["t0"] + (k + DELAY) * PERIOD_NS:
                        on_time += 1
                    else:
                        late += 1
                result.update(periods=periods, sent=len(state["sent"]), received=len(lat),
                              on_time=on_time, late=late,
                              latency_p50_us=float(np.percentile(lat, 50)) if lat else None,
                              latency_p99_us=float(np.percentile(lat, 99)) if lat else None)
        else:
            limit = time.monotonic() + 120 + 3 * seconds + steps / 100
            check = time.monotonic() + 5.0
            while not state["done"] and time.monotonic() < limit:
                ex.spin_once(timeout_sec=0.1)
                if time.monotonic() > check:  # (a lost stop message: the writer is gone)
                    check = time.monotonic() + 0.5
                    if node.count_publishers(RING_TOPICS[prev]) == 0:
                        break
            cpu = os.times()
            cpu0 = state.get("cpu0", cpu)
            result = {"cpu_s": cpu.user + cpu.system - cpu0.user - cpu0.system}
    except Exception as exc:  # what the executor raises is the result
        result = {"error": _failure(exc)}
    Path(out).write_text(json.dumps(result))
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return 0


def run_ring(kind: str, mode: str, steps: int, seconds: float, tmp: Path,
             domain: int) -> dict[str, Any]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), OPENBLAS_NUM_THREADS="1")
    procs = {}
    for role in RING_ROLES:
        out = tmp / f"{role}.json"
        out.unlink(missing_ok=True)
        procs[role] = (subprocess.Popen(
            [sys.executable, __file__, "--ring-node", role, kind, mode, str(steps),
             str(seconds), str(out)], env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True), out)
    limit = 180 + 4 * seconds + steps / 50
    results: dict[str, Any] = {}
    for role, (proc, out) in procs.items():
        try:
            _, err = proc.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if out.is_file():
            results[role] = json.loads(out.read_text())
        else:
            tail = " | ".join(err.strip().splitlines()[-3:])
            results[role] = {"error": f"exit {proc.returncode}: {tail}"}
    errors = [f"{r}: {v['error']}" for r, v in results.items() if "error" in v]
    if errors:
        return {"ok": False, "error": "; ".join(errors)}
    plant = results["plant"]
    cpu = sum(v["cpu_s"] for v in results.values())
    if mode == "lockstep":
        return {"ok": True, "rate": plant["rounds"] / plant["wall_s"],
                "cpu_ms": 1e3 * cpu / max(plant["rounds"], 1)}
    return {"ok": True, "on_time": plant["on_time"] / plant["periods"],
            "received": plant["received"] / plant["periods"],
            "p50": plant["latency_p50_us"], "p99": plant["latency_p99_us"],
            "cpu_ms": 1e3 * cpu / plant["periods"]}


# -- the report ----------------------------------------------------------------------------
def _med(rows: list[dict[str, Any]], key: str) -> float:
    return statistics.median(float(r[key]) for r in rows)


def _runs(rows: list[dict[str, Any]], key: str, fmt: str) -> str:
    return ", ".join(format(float(r[key]), fmt) for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--lockstep-seconds", type=float, default=3.0)
    ap.add_argument("--realtime-seconds", type=float, default=10.0)
    ap.add_argument("--ring-steps", type=int, default=3000)
    ap.add_argument("--skip-loop", action="store_true")
    ap.add_argument("--skip-ring", action="store_true")
    args = ap.parse_args()
    import importlib.metadata

    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError as exc:
        print(f"rclpy.experimental.EventsExecutor is not in this rclpy: {exc}")
        return 1
    print(f"rclpy {importlib.metadata.version('ros-jazzy-rclpy')}: "
          f"rclpy.experimental.EventsExecutor present; {_load()}", flush=True)

    print("1. probe, one process, 3 messages per subscription kind:")
    for kind in EXECUTORS:
        for sub_kind, result in probe(kind).items():
            print(f"  {NAMES[kind]:<15} {sub_kind:<19}: {result}", flush=True)

    domain = _DOMAIN_BASE
    if not args.skip_loop:
        def log(text: str) -> None:
            print(text, file=sys.stderr, flush=True)

        designs = {"lockstep": str(design_for("atr", DesignParameters(), log=log)),
                   "realtime": str(design_for("atr", DesignParameters(
                       delay_steps=DELAY, structural_damping=0.008), log=log))}
        seconds = {"lockstep": args.lockstep_seconds, "realtime": args.realtime_seconds}
        print(f"2. the loop in one process (run_in_process), ATR at 1 kHz: lockstep "
              f"{seconds['lockstep']:g} s, realtime {seconds['realtime']:g} s (d = {DELAY}), "
              f"executors alternating, {args.reps} reps", flush=True)
        loop_rows: dict[tuple[str, str], list[dict[str, Any]]] = {}
        failed: dict[tuple[str, str], str] = {}
        for rep in range(args.reps):
            for mode in ("lockstep", "realtime"):
                order = EXECUTORS if rep % 2 == 0 else EXECUTORS[::-1]
                for kind in order:
                    if (kind, mode) in failed:
                        continue
                    domain += 1
                    r = run_loop(kind, mode, seconds[mode], designs[mode], domain)
                    if not r["ok"]:
                        failed[(kind, mode)] = r["error"]
                        print(f"  rep {rep} {mode:<8} {NAMES[kind]:<15}: FAILED: {r['error']}",
                              flush=True)
                        continue
                    loop_rows.setdefault((kind, mode), []).append(r)
                    what = (f"{r['steps_per_s']:.0f} steps/s" if mode == "lockstep" else
                            f"on time {100 * (r['on_time_fraction'] or 0):.2f} %")
                    print(f"  rep {rep} {mode:<8} {NAMES[kind]:<15}: {what} ({r['steps']} "
                          f"steps; {_load()})", flush=True)
        print("  the loop, medians:")
        for mode, key, unit in (("lockstep", "steps_per_s", "steps/s"),
                                ("realtime", "on_time_fraction", "on time")):
            for kind in EXECUTORS:
                rows = loop_rows.get((kind, mode), [])
                if (kind, mode) in failed:
                    print(f"    {mode:<8} {NAMES[kind]:<15}: does not run the loop: "
                          f"{failed[(kind, mode)]}")
                elif key == "on_time_fraction":
                    print(f"    {mode:<8} {NAMES[kind]:<15}: {100 * _med(rows, key):.2f} % "
                          f"{unit} (runs {_runs(rows, key, '.4f')})")
                else:
                    print(f"    {mode:<8} {NAMES[kind]:<15}: {_med(rows, key):.0f} {unit} "
                          f"(runs {_runs(rows, key, '.0f')})")

    if not args.skip_ring:
        print(f"3. bare 3-process ring, typed subscriptions: lockstep {args.ring_steps} "
              f"rounds, realtime {args.realtime_seconds:g} s at 1 kHz (on time: within "
              f"d = {DELAY} periods of the tick), executors alternating, {args.reps} reps",
              flush=True)
        ring_rows: dict[tuple[str, str], list[dict[str, Any]]] = {}
        with tempfile.TemporaryDirectory(prefix="bench-executor-") as tmp:
            for rep in range(args.reps):
                for mode in ("lockstep", "realtime"):
                    order = EXECUTORS if rep % 2 == 0 else EXECUTORS[::-1]
                    for kind in order:
                        domain += 1
                        r = run_ring(kind, mode, args.ring_steps, args.realtime_seconds,
                                     Path(tmp), domain)
                        if not r["ok"]:
                            print(f"  rep {rep} {mode:<8} {NAMES[kind]:<15}: FAILED: "
                                  f"{r['error']}", flush=True)
                            continue
                        ring_rows.setdefault((kind, mode), []).append(r)
                        if mode == "lockstep":
                            what = f"{r['rate']:.0f} rounds/s, CPU {r['cpu_ms']:.2f} ms/round"
                        else:
                            what = (f"on time {100 * r['on_time']:.2f} %, received "
                                    f"{100 * r['received']:.2f} %, latency p50 {r['p50']:.0f} "
                                    f"us p99 {r['p99']:.0f} us, CPU {r['cpu_ms']:.2f} ms/period")
                        print(f"  rep {rep} {mode:<8} {NAMES[kind]:<15}: {what} ({_load()})",
                              flush=True)
        print("  the ring, medians:")
        for kind in EXECUTORS:
            rows = ring_rows.get((kind, "lockstep"), [])
            if rows:
                print(f"    lockstep {NAMES[kind]:<15}: {_med(rows, 'rate'):.0f} rounds/s "
                      f"(runs {_runs(rows, 'rate', '.0f')}), CPU {_med(rows, 'cpu_ms'):.2f} "
                      f"ms/round")
        for kind in EXECUTORS:
            rows = ring_rows.get((kind, "realtime"), [])
            if rows:
                print(f"    realtime {NAMES[kind]:<15}: on time {100 * _med(rows, 'on_time'):.2f}"
                      f" % (runs {_runs(rows, 'on_time', '.4f')}), latency p50 "
                      f"{_med(rows, 'p50'):.0f} us p99 {_med(rows, 'p99'):.0f} us, CPU "
                      f"{_med(rows, 'cpu_ms'):.2f} ms/period")
        rates = {k: _med(ring_rows[(k, "lockstep")], "rate") for k in EXECUTORS
                 if ring_rows.get((k, "lockstep"))}
        if len(rates) == 2:
            print(f"    lockstep ratio EventsExecutor / LoopExecutor: "
                  f"{rates['events'] / rates['loop']:.2f}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--loop-child":
        _, _, kind_, mode_, seconds_, design_ = sys.argv
        print(json.dumps(loop_child(kind_, mode_, float(seconds_), design_)), flush=True)
        sys.exit(0)
    if len(sys.argv) > 1 and sys.argv[1] == "--ring-node":
        _, _, role_, kind_, mode_, steps_, seconds_, out_ = sys.argv
        sys.exit(ring_node(role_, kind_, mode_, int(steps_), float(seconds_), out_))
    sys.exit(main())

"""The two topologies of the loop against a bare rclpy ring, side by side in one run.

1. **lockstep with recording** (ATR default design at 1 kHz, zeta_s = 0): the three-node set
   (plant, estimator, LQR processes) and the fused controller (plant + LQR process running
   the estimator's code), each with the recorder composed into the plant's process, and a
   *bare 3-process rclpy ring* of the same message sizes (sensor 24 + 24 doubles -> estimate
   216 doubles -> command 24 + 24 doubles; rclpy message objects, reliable QoS,
   SingleThreadedExecutor.spin, no recording) — alternating, ``--reps`` times; medians of
   steps/s and the ratios to the ring; CPU per step of each process (from /proc), summed;
2. **realtime with recording** (``--realtime-seconds``, the delay-aware design for d =
   ``--delay-steps``, zeta_s = 0.008): per topology the fraction of commands on time within
   d periods (deadline by the middleware's receive timestamp), latency and plant-tick
   lateness (p50 / p99 / p99.9 / max), watchdog trips, and node 6's |F| |M| RMS against the
   open loop of the same seed; ``--busy`` also with a bounded one-core busy loop beside it.

The machine's load average is printed with the figures: these are shared 2-core VMs.

    python bench/bench_topology.py [--steps 3000] [--reps 3] [--realtime-seconds 60]
        [--delay-steps 2] [--busy] [--skip-lockstep] [--skip-realtime]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

TOPOLOGIES = ("three-node", "fused")
#: The lockstep cases: the two topologies, and the fused one with the recorder's writes in
#: a thread (its ``background_writer`` parameter), to show what that costs.
LOCKSTEP_CASES = (*TOPOLOGIES, "fused+writer-thread")
RING_ROLES = ("plant", "estimator", "lqr")
RING_TOPICS = ("ring_sensor", "ring_estimate", "ring_command")


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} CPUs"


# -- the bare ring -----------------------------------------------------------------------
def ring_node(role: str, steps: int, out: str) -> int:
    """One process of the bare ring: receive on the previous topic, publish on the next."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from blade_ros import topics

    classes = [topics.message_class(s.type_name) for s in
               (topics.SENSOR_VOLTAGES, topics.MODAL_ESTIMATE, topics.ACTUATOR_COMMAND)]
    sizes = {0: {"us": 24, "applied_ua_dot": 24}, 1: {"x_hat": 216},
             2: {"ua_dot": 24, "ua": 24}}
    i = RING_ROLES.index(role)
    rclpy.init()
    node = Node(f"ring_{role}")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # type: ignore[no-untyped-call]
    pub = node.create_publisher(classes[i], RING_TOPICS[i], qos)
    prev = (i - 1) % 3
    state = {"n": 0, "t0": 0.0}
    rng = np.random.default_rng(i)
    values = {name: rng.normal(size=n).tolist() for name, n in sizes[i].items()}

    def send(k: int) -> None:
        m = classes[i]()
        m.k = k
        m.design = "ab" * 32
        for name, v in values.items():
            setattr(m, name, v)
        pub.publish(m)

    def on_msg(msg: Any) -> None:
        k = int(msg.k)
        if role == "plant":
            state["n"] += 1
            if state["n"] == 100:
                state["t0"] = time.perf_counter()
            if state["n"] == steps + 100:
                rate = steps / (time.perf_counter() - state["t0"])
                Path(out).write_text(f"{rate}\n")
                raise SystemExit(0)
            send(k + 1)
        else:
            send(k)

    node.create_subscription(classes[prev], RING_TOPICS[prev], on_msg, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if role == "plant":
        while pub.get_subscription_count() < 1 or node.count_publishers(RING_TOPICS[2]) < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        send(0)
    from rclpy.executors import ExternalShutdownException

    try:
        ex.spin()
    except (SystemExit, KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def bare_ring(steps: int, tmp: Path) -> float:
    """Rounds per second of the bare 3-process ring (``steps`` rounds after 100 warm-up)."""
    out = tmp / "ring.txt"
    out.unlink(missing_ok=True)
    procs = [subprocess.Popen([sys.executable, __file__, "--ring-node", role, "--steps",
                               str(steps), "--ring-out", str(out)])
             for role in ("estimator", "lqr", "plant")]
    try:
        procs[-1].wait(timeout=300)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait(timeout=30)
    return float(out.read_text())


# -- the loop ----------------------------------------------------------------------------
def _design(params: Any) -> str:
    from blade_model.designfile import design_for

    return str(design_for("atr", params, log=lambda text: print(f"  {text}", flush=True)))


def loop_run(design: str, case: str, mode: str, duration: float, tmp: Path,
             record: bool = True, open_loop: bool = False) -> Any:
    from blade_bringup import LoopConfig, run_processes

    topology, _, variant = case.partition("+")
    rec = str(tmp / f"{topology}-{mode}.mcap") if record else None
    cfg = LoopConfig(design, mode=mode, duration=duration, topology=topology, record=rec,
                     overwrite=True, open_loop=open_loop,
                     recorder={"background_writer": variant == "writer-thread"})
    return run_processes(cfg)


def lockstep(steps: int, reps: int, tmp: Path) -> None:
    from blade_model.control import DesignParameters

    design = _design(DesignParameters(rate_hz=1000.0))
    print(f"\n1. lockstep with recording, {steps} steps, {reps} alternating repetitions "
          f"({_load()})", flush=True)
    rates: dict[str, list[float]] = {"ring": [], **{t: [] for t in LOCKSTEP_CASES}}
    cpu: dict[str, list[dict[str, float]]] = {t: [] for t in LOCKSTEP_CASES}
    for _ in range(reps):
        rates["ring"].append(bare_ring(steps, tmp))
        for top in LOCKSTEP_CASES:
            s = loop_run(design, top, "lockstep", steps / 1000, tmp)
            rates[top].append(float(s.sim["steps_per_s"]))
            cpu[top].append(s.cpu_ms_per_step)
    ring = statistics.median(rates["ring"])
    print(f"  bare 3-process rclpy ring (same message sizes): {ring:.0f} rounds/s "
          f"(runs {', '.join(f'{r:.0f}' for r in rates['ring'])})")
    for top in LOCKSTEP_CASES:
        med = statistics.median(rates[top])
        per = {name: statistics.median(c[name] for c in cpu[top] if name in c)
               for name in cpu[top][0]}
        print(f"  {top:<19}: {med:.0f} steps/s = {med / ring:.2f}x the ring (runs "
              f"{', '.join(f'{r:.0f}' for r in rates[top])}); CPU per step "
              + ", ".join(f"{k} {v:.3f}" for k, v in per.items())
              + f" ms, sum {sum(per.values()):.3f} ms", flush=True)


def _norm(v: list[float]) -> float:
    return float(np.linalg.norm(v))


def _auto_delay(on_time_by_delay: dict[str, float] | None) -> int | None:
    """The delay ``blade loop --delay-steps auto`` would choose from a run's figures."""
    from blade_cli.loop_commands import AUTO_ON_TIME

    good = [int(d) for d, f in (on_time_by_delay or {}).items() if f >= AUTO_ON_TIME]
    return min(good) if good else None


def realtime(seconds: float, d: int, tmp: Path, busy: bool) -> None:
    from blade_model.control import DesignParameters

    def design_for_delay(delay: int) -> str:
        return _design(DesignParameters(rate_hz=1000.0, structural_damping=0.008,
                                        delay_steps=delay))

    design = design_for_delay(d)
    opened = loop_run(design, "fused", "lockstep", seconds, tmp, record=False,
                      open_loop=True).sim["rms"]
    cases = [(False, "quiet")] + ([(True, "one-core busy loop beside it")] if busy else [])
    for with_busy, label in cases:
        print(f"\n2. realtime {seconds:g} s at 1 kHz with recording, d = {d}, zeta_s = 0.008, "
              f"{label} ({_load()})", flush=True)
        hog = None
        if with_busy:
            hog = subprocess.Popen([sys.executable, "-c", "import time\nend = time.time() + "
                                    f"{2 * seconds + 120}\nwhile time.time() < end: pass"])
        try:
            cases_rt: list[tuple[str, int]] = [(top, d) for top in TOPOLOGIES]
            for top, delay in cases_rt:
                s = loop_run(design if delay == d else design_for_delay(delay), top,
                             "realtime", seconds, tmp)
                sim = s.sim
                auto = _auto_delay(sim.get("on_time_by_delay"))
                if top == "three-node" and delay == d and auto is not None and auto != d:
                    cases_rt.append((top, auto))  # again at the delay auto would choose
                frac = sim["on_time_fraction"]
                lat, late = sim["latency_us"], sim["tick_lateness_us"]
                trips = s.lqr["watchdog_trips"] if s.lqr else 0
                ratio = {k: _norm(sim["rms"][k]) / _norm(opened[k]) for k in ("F", "M")}
                print(f"  {top:<10} d = {delay}: on time {100 * frac:.3f} % "
                      f"({sim['deadline_misses']} misses of {sim['due_steps']}); latency "
                      f"p50/p99/p99.9/max {lat['p50']:.0f}/{lat['p99']:.0f}/"
                      f"{lat['p99.9']:.0f}/{lat['max']:.0f} us; "
                      f"tick lateness p50/p99/p99.9 {late['p50']:.0f}/{late['p99']:.0f}/"
                      f"{late['p99.9']:.0f} us; auto would choose d = {auto}; watchdog trips "
                      f"{trips}; node 6 RMS closed/open "
                      f"|F| {ratio['F']:.3f} |M| {ratio['M']:.3f}; verdict {s.verdict()[0]}; "
                      "CPU per step "
                      + ", ".join(f"{k} {v:.3f}" for k, v in s.cpu_ms_per_step.items()) + " ms",
                      flush=True)
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--delay-steps", type=int, default=2)
    ap.add_argument("--busy", action="store_true", help="also realtime with a busy loop")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--ring-node", choices=RING_ROLES, help=argparse.SUPPRESS)
    ap.add_argument("--ring-out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.ring_node:
        return ring_node(args.ring_node, args.steps, args.ring_out)
    with tempfile.TemporaryDirectory(prefix="bench-topology-") as tmp:
        if not args.skip_lockstep:
            lockstep(args.steps, args.reps, Path(tmp))
        if not args.skip_realtime:
            realtime(args.realtime_seconds, args.delay_steps, Path(tmp), args.busy)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

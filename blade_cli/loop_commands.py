"""`blade loop`: run the node set (plant, estimator, LQR, optionally the recorder) and print the
summary of the run.

rclpy and the nodes are imported only when the command runs, so ``blade --help`` stays fast.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from blade_model.names import PLANT_KINDS
from blade_ros.session import DISCOVERY_RANGES

from .common import (
    DAMPING_RATIO,
    EXIT_DEGRADED,
    EXIT_UNSTABLE,
    NONNEGATIVE,
    POSITIVE,
    Subcommands,
    error,
    nonneg_int,
    print_json,
)

__all__ = ["DEFAULT_TOPOLOGY", "REALTIME_DELAY_STEPS", "register"]

#: Loop delay (control periods) of the default realtime design: the measured ring latency on
#: the project's 2-core machines is about one period, so a command computed from step k is
#: applied over [k+2, k+3) (see bench/bench_loop.py for the fraction that arrives in time).
REALTIME_DELAY_STEPS = 2

#: ``--topology auto`` by mode: lockstep runs the three-node set our user designed (the
#: numbers are identical in both topologies, bit for bit); realtime runs the fused controller,
#: which keeps 1 kHz where the three-node set cannot on these 2-core machines
#: (bench/bench_topology.py prints both side by side).
DEFAULT_TOPOLOGY = {"lockstep": "three-node", "realtime": "fused"}


#: ``--delay-steps auto`` picks the smallest delay with at least this fraction on time.
AUTO_ON_TIME = 0.999


def command_wall_time() -> float:
    """Seconds since this process started (Linux: its start time in /proc against the boot
    clock), so a summary's total includes interpreter start-up and imports; elsewhere, since
    this module was imported."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        start = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: starttime
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start
    except (OSError, ValueError, IndexError, AttributeError):
        return time.monotonic() - _IMPORTED


_IMPORTED = time.monotonic()


class StepProgress:
    """``blade loop`` progress on a terminal: steps, rate and ETA, redrawn in place on
    stderr about twice a second (`LoopConfig.progress`); nothing when stderr is not a
    terminal (logs and pipes get the summary only)."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.t0: float | None = None
        self.k0 = 0
        self.drawn = False
        self.last: tuple[int, float] = (-1, 0.0)

    def __call__(self, k: int, n: int) -> None:
        now = time.monotonic()
        if k == self.last[0] and now - self.last[1] < 1.0:
            return  # nothing new (the bringup may ask more often than the plant reports)
        self.last = (k, now)
        if self.t0 is None or k < self.k0:
            self.t0, self.k0 = now, k
        rate = (k - self.k0) / (now - self.t0) if now > self.t0 else 0.0
        line = f"blade loop: step {k}" + (f"/{n} ({100 * k / n:.0f} %)" if n else "")
        if rate > 0:
            line += f", {rate:.0f} steps/s"
            if n:
                line += f", ETA {(n - k) / rate:.0f} s"
        elif k == 0:
            line += ", waiting for the nodes to start"
        self.stream.write("\r" + line.ljust(72))
        self.stream.flush()
        self.drawn = True

    def clear(self) -> None:
        """Erase the progress line (before the summary)."""
        if self.drawn:
            self.stream.write("\r" + " " * 72 + "\r")
            self.stream.flush()
            self.drawn = False


def _compression(args: argparse.Namespace) -> str:
    """``--compression auto``: zstd, except where the chunks would be compressed in the
    realtime plant's own process (the composed recorder, or an in-process run): there each
    flush's compression delays the plant's steps — measured side by side with
    bench/bench_recording_realtime.py, zstd missed more deadlines than uncompressed chunks."""
    if args.compression != "auto":
        return str(args.compression)
    in_plant = args.in_process or args.recorder == "plant"
    return "none" if args.mode == "realtime" and in_plant else "zstd"


def _dither(text: str) -> Any:
    """``--dither AMP[@LO-HI[/TILT]]`` (argparse type): a `blade_model.dither.DitherSpec`."""
    from blade_model.dither import parse_dither

    try:
        return parse_dither(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _delay_steps(text: str) -> int | str:
    if text == "auto":
        return text
    return nonneg_int(text)


def _fault(text: str) -> str:
    """An argparse type: a fault spec (`blade_loop.faults`; its channels are checked against
    the blade by the plant node)."""
    from blade_loop.faults import FaultError, parse_fault

    try:
        parse_fault(text, 1 << 30, 1 << 30)
    except FaultError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def register(sub: Subcommands) -> None:
    """Add `loop`."""
    p = sub.add_parser(
        "loop", help="run the closed loop (plant, estimator, LQR nodes) over DDS",
        description="Start blade_sim, estimator and lqr (and the recorder with --record) as "
        "separate processes, or in this process with --in-process, run DURATION seconds of "
        "simulated time, stop everything and print the summary. The design is loaded from "
        "--design or computed once from the blade and cached by digest. Every loop message "
        "is authenticated with a per-run key and every writer pinned; the run is on a private "
        "ROS domain with discovery on this host unless asked otherwise. A design whose "
        "sampled closed loop is unstable on the plant that would run is refused (exit 3).",
        epilog="The summary gives the measured node-6 RMS next to its linear prediction, the "
        "counters (clamps, slew limits, safe-state, watchdog and monitor trips, rejections by "
        "node and reason, deadline misses) and a verdict. Exit codes: 0 OK; 1 a node failed; "
        "2 bad arguments; 3 the design is unstable on this plant; 5 DEGRADED (fewer steps "
        "than asked, messages from another participant or design, inputs resynchronised "
        "after a gap, the plant's safe state, the stability monitor or the watchdog tripped, "
        "clamps or slew limits, deadlines missed, behind the wall clock, the recording "
        "stopped on a write error such as a full disk: the loop runs on, the summary names "
        "the step and the error, the file keeps what was written before it); 130 interrupted. "
        "The nodes' manual: docs/nodes.md.")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: deterministic, as fast as possible, sim time on /clock; "
                   "realtime: wall-clock steps at the loop rate (default lockstep)")
    p.add_argument("--rate", type=POSITIVE, default=None, metavar="HZ",
                   help="loop rate (default 1000, or the design file's)")
    p.add_argument("--duration", type=POSITIVE, default=1.0, metavar="S",
                   help="simulated seconds (default 1)")
    p.add_argument("--topology", choices=("auto", "three-node", "fused"), default="auto",
                   help="three-node: plant, estimator and LQR nodes; fused: plant and the "
                   "fused controller (the LQR node runs the estimator's code directly, "
                   "one hop less); auto: three-node in lockstep, fused in realtime")
    p.add_argument("--recorder", choices=("plant", "process"), default="plant",
                   help="with --record: the recorder composed into the plant's process "
                   "(default; no DDS delivery for the plant's topics) or as a process of "
                   "its own")
    p.add_argument("--open-loop", action="store_true",
                   help="zero voltage rate: only the plant node runs")
    p.add_argument("--record", type=Path, default=None, metavar="BAG",
                   help="record every loop topic: a rosbag2 bag folder BAG (metadata.yaml + "
                        "BAG_0.mcap, zstd chunks), or a single file if BAG ends in .mcap")
    p.add_argument("--compression", choices=("auto", "zstd", "lz4", "none"), default="auto",
                   help="MCAP chunk compression of the recording; auto (default): zstd, but "
                        "none for a realtime loop whose recorder shares the plant's process "
                        "(compressing there costs the plant deadlines: "
                        "bench/bench_recording_realtime.py)")
    p.add_argument("--force", action="store_true", help="overwrite the --record file")
    p.add_argument("--record-estimates", action="store_true",
                   help="also record modal_estimate (left out by default: the estimates "
                   "follow from the recorded sensor messages and the attached design, and "
                   "receiving them costs the plant's process a delivery per step)")
    p.add_argument("--seed", type=nonneg_int, default=0,
                   help="noise seed, and the dither's (default 0)")
    p.add_argument("--dither", type=_dither, default=None, metavar="AMP[@LO-HI[/TILT]]",
                   help="the LQR node adds a random-phase multisine of AMP V RMS per actuator "
                   "in the band LO-HI Hz (default: up to Nyquist) to its commands, recorded "
                   "on the dither topic (closed loop only; default: off)")
    p.add_argument("--fault", type=_fault, action="append", default=[], metavar="SPEC",
                   help="inject a fault in the plant from time T on (repeatable): "
                   "actuator:dead:CH@T, actuator:stuck:CH@T, sensor:dead:CH@T, "
                   "controller:off@T, gain:G@T (channels 0-based, A-B ranges; the run is then "
                   "DEGRADED, naming it)")
    p.add_argument("--in-process", action="store_true",
                   help="all nodes in this process on one executor (blade_ros.executor."
                   "LoopExecutor; BLADE_EXECUTOR=rclpy: rclpy's SingleThreadedExecutor)")
    p.add_argument("--json", action="store_true",
                   help="print steps, deadline_misses, latency_us, rms_node6 as JSON")
    p.add_argument("--rt-priority", type=nonneg_int, default=0, metavar="P",
                   help="run the nodes under SCHED_FIFO at priority P (1-99; needs "
                   "CAP_SYS_NICE or ulimit -r >= P; the recorder keeps the default "
                   "scheduler); realtime mode only (default 0: off)")
    g = p.add_argument_group("design and plant")
    g.add_argument("--design", type=Path, default=None, metavar="DESIGN_FILE",
                   help="design file from `blade design -o` (default: computed and cached)")
    g.add_argument("--blade", default="atr", help="blade for the computed design (atr)")
    g.add_argument("--structural-damping", type=DAMPING_RATIO, default=None, metavar="Z",
                   help="zeta_s of plant and design (default 0 as in the paper)")
    g.add_argument("--delay-steps", type=_delay_steps, default=None, metavar="D|auto",
                   help=f"loop delay the design compensates (default: 0 lockstep, "
                   f"{REALTIME_DELAY_STEPS} realtime); auto (realtime): a short calibration "
                   "run measures when the commands arrive, the smallest D with >= "
                   f"{100 * AUTO_ON_TIME:g} %% of them on time is designed for and used")
    g.add_argument("--calibration", type=POSITIVE, default=3.0, metavar="S",
                   help="seconds of the --delay-steps auto calibration run (default 3)")
    g.add_argument("--plant", choices=PLANT_KINDS, default="linear",
                   help="simulated plant: the full-order linear model (exact ZOH, default), "
                   "reduced (the design's modes only: the design model as the plant) or the full "
                   "nonlinear intrinsic equations (generalized-alpha)")
    g.add_argument("--sensor-filter", default=None, metavar="SPEC",
                   help="anti-aliasing filter of the computed design and the plant: none or "
                   "butterworth:ORDER:CORNER_HZ (default: the blade file's)")
    g.add_argument("--allow-unstable", action="store_true",
                   help="close the loop even when the design's sampled closed loop on this "
                   "plant is unstable (refused with exit code 3 otherwise); the runtime "
                   "stability monitor still trips to the safe state on sustained growth")
    g.add_argument("--disturbance-std", type=NONNEGATIVE, default=None, metavar="N",
                   help="white disturbance std per sample on f2, f3, m1 of every element "
                   "(default 0.01 N, N m)")
    g.add_argument("--disturbance-bandwidth", type=POSITIVE, default=None,
                   metavar="HZ", help="low-pass corner of the disturbance (default: white)")
    g.add_argument("--timeout", type=POSITIVE, default=None, metavar="S",
                   help="wall-clock limit of the run (default 120 + 60 x duration)")
    n = p.add_argument_group(
        "network (isolated by default: a private ROS domain, discovery on this host only; an "
        "exported ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE is honoured)")
    n.add_argument("--domain", type=nonneg_int, default=None, metavar="ID",
                   help="ROS domain id of the run (default: $ROS_DOMAIN_ID, else a private "
                   "one)")
    n.add_argument("--discovery", choices=tuple(DISCOVERY_RANGES), default=None,
                   help="subnet: multicast discovery on the LAN; localhost (default unless "
                   "$ROS_AUTOMATIC_DISCOVERY_RANGE is set): this host only; peers: only the "
                   "--peers hosts (ROS_STATIC_PEERS, no multicast)")
    n.add_argument("--peers", default=None, metavar="HOST,...",
                   help="hosts of the other nodes (ROS_STATIC_PEERS; implies --discovery "
                   "peers)")
    n.add_argument("--key", type=Path, default=None, metavar="KEY_FILE",
                   help="the run's message-authentication key (default: a new one per run, "
                   "in the run's private directory; `blade keygen` makes one to share with "
                   "nodes started by hand)")
    p.set_defaults(func=cmd_loop)

    k = sub.add_parser(
        "keygen", help="create a loop key file (message authentication of the loop topics)",
        description="Write a new random key (32 bytes, hex) to KEY_FILE with mode 0600; give "
        "it to every node of a loop run by hand (`-p auth_key_file:=KEY_FILE` or "
        "BLADE_LOOP_KEY_FILE) and to `blade loop --key`. An existing file is never "
        "overwritten.")
    k.add_argument("key_file", type=Path, metavar="KEY_FILE")
    k.set_defaults(func=cmd_keygen)
    r = sub.add_parser(
        "rearm", help="re-arm a tripped stability monitor of a running loop (an operator's "
        "authenticated request)",
        description="Ask the running LQR node to re-arm its tripped stability monitor: a "
        "request signed with the run's key, for this node and its design, acted on once; the "
        "node's diagnostics tell what it did. The loop's ROS domain: ROS_DOMAIN_ID (blade loop "
        "--key prints it). Exit 0: re-armed; 1: nothing done or no answer.")
    r.add_argument("--key", dest="key_file", required=True, type=Path, metavar="KEY_FILE",
                   help="the run's key file (blade loop --key KEY_FILE, or the nodes' "
                   "auth_key_file)")
    r.add_argument("--node", default="lqr", help="the LQR node's name (default lqr)")
    r.add_argument("--timeout", type=POSITIVE, default=10.0, metavar="S",
                   help="seconds to wait for the node's answer (default 10)")
    r.set_defaults(func=cmd_rearm)


def cmd_rearm(args: argparse.Namespace) -> int:
    """`blade rearm --key KEY_FILE`."""
    from blade_bringup.operator import send_request
    from blade_node_base.auth import read_key
    from blade_node_base.errors import NodeConfigError

    try:
        key = read_key(args.key_file)
    except NodeConfigError as exc:
        return error(str(exc))
    out = send_request(key, "rearm", args.node, args.timeout)
    print(f"blade rearm: {args.node}: {out.detail}")
    return 0 if out.done else 1


def cmd_keygen(args: argparse.Namespace) -> int:
    """`blade keygen KEY_FILE`."""
    from blade_node_base.auth import write_key

    try:
        write_key(args.key_file)
    except FileExistsError:
        return error(f"{args.key_file} exists (a key file is never overwritten)")
    except OSError as exc:
        return error(f"{args.key_file}: {exc.strerror or exc}")
    print(f"wrote {args.key_file} (mode 0600)")
    return 0


def _network(args: argparse.Namespace) -> None:
    """Settle this process's ROS environment (its node processes inherit it)."""
    import os

    from blade_ros.session import loop_environment

    peers = [h for h in (args.peers or "").split(",") if h]
    os.environ.update(loop_environment(dict(os.environ), domain=args.domain,
                                       discovery=args.discovery, peers=peers))


def _design_file(args: argparse.Namespace) -> str:
    from blade_model.control import DesignParameters
    from blade_model.designfile import design_for

    if args.design is not None:
        from blade_model.designfile import load_design

        df = load_design(args.design)
        checks = {"rate": (args.rate, df.params.rate_hz),
                  "structural-damping": (args.structural_damping,
                                         df.params.structural_damping),
                  "delay-steps": (args.delay_steps, df.params.delay_steps)}
        for name, (given, has) in checks.items():
            if given is not None and given != has:
                msg = f"--{name} {given:g} contradicts the design file {args.design} ({has:g})"
                raise ValueError(msg)
        if args.mode == "realtime" and df.params.delay_steps < 1:
            print("blade loop: warning: realtime mode with a design for delay_steps=0: every "
                  "step will miss its deadline", file=sys.stderr)
        return str(args.design)
    d = args.delay_steps
    if d is None:
        d = REALTIME_DELAY_STEPS if args.mode == "realtime" else 0
    # the reduced plant is the design's own model: the reduced-order controller is exact
    # for it (the automatic full-order one is for plants with residual modes)
    params = DesignParameters(rate_hz=args.rate or 1000.0,
                              structural_damping=args.structural_damping or 0.0,
                              delay_steps=d, sensor_filter=args.sensor_filter,
                              controller_modes=13 if args.plant == "reduced" else None)

    def log(text: str) -> None:
        print(f"blade loop: {text}", file=sys.stderr, flush=True)

    return str(design_for(args.blade, params, log=log))


def cmd_loop(args: argparse.Namespace) -> int:
    from blade_bringup import LoopConfigError
    from blade_bringup.processes import check_record_output
    from blade_model.errors import BladeError
    from blade_model.sampled_loop import UnstableLoopError
    from blade_node_base.errors import NodeConfigError
    from blade_ros import rcl_compat  # noqa: F401 - its rclpy / rmw version gate, first

    if args.open_loop and args.dither is not None and args.dither.on:
        return error("--dither needs the closed loop: the LQR node adds the dither, and "
                     "--open-loop runs no controller")
    try:  # the bringup's own check, before the design is computed
        check_record_output(args.record, args.force)
    except LoopConfigError as exc:
        return error(str(exc))
    try:
        _network(args)
        if args.key is not None:
            from blade_node_base.auth import read_key

            read_key(args.key)  # a clear error now, not one per node
        if args.delay_steps == "auto":
            if args.design is not None:
                return error("--delay-steps auto designs for the measured delay: it cannot "
                             "be combined with --design")
            args.delay_steps = _calibrate(args)
        design_file = _design_file(args)
        _check_stability(design_file, args.plant, args.allow_unstable)
        if args.dither is not None and args.dither.on:
            _check_dither(args.dither, design_file)
    except UnstableLoopError as exc:
        return error(str(exc), EXIT_UNSTABLE)
    except (BladeError, ValueError, OSError, NodeConfigError) as exc:
        return error(str(exc))
    return _run(args, design_file)


def _calibrate(args: argparse.Namespace) -> int:
    """``--delay-steps auto``: the smallest loop delay whose commands arrive on time in at
    least `AUTO_ON_TIME` of the steps of a short realtime run (lockstep: 0, it waits)."""
    from blade_bringup import LoopConfig, LoopError, run_processes
    from blade_node_base.errors import NodeError

    if args.mode != "realtime":
        print("blade loop: --delay-steps auto: lockstep waits for every command, delay 0",
              file=sys.stderr)
        return 0
    probe = argparse.Namespace(**{**vars(args), "delay_steps": REALTIME_DELAY_STEPS})
    design_file = _design_file(probe)
    cfg = LoopConfig(design_file, mode="realtime", duration=args.calibration, seed=args.seed,
                     sim={"plant": args.plant, "allow_unstable": args.allow_unstable},
                     log_level="warn", topology=_topology(args))
    print(f"blade loop: --delay-steps auto: {args.calibration:g} s calibration run "
          f"({cfg.topology}, d = {REALTIME_DELAY_STEPS})", file=sys.stderr, flush=True)
    try:
        summary = run_processes(cfg)
    except (LoopError, NodeError) as exc:
        msg = f"--delay-steps auto: the calibration run failed: {exc}"
        raise ValueError(msg) from None
    by_delay = {int(d): f for d, f in (summary.sim.get("on_time_by_delay") or {}).items()}
    if not by_delay:
        msg = "--delay-steps auto: the calibration run received no commands"
        raise ValueError(msg)
    age = summary.sim["command_age_us"]
    good = [d for d, f in sorted(by_delay.items()) if f >= AUTO_ON_TIME]
    chosen = good[0] if good else max(by_delay, key=lambda d: (by_delay[d], -d))
    table = ", ".join(f"d={d}: {100 * f:.2f} %" for d, f in sorted(by_delay.items()))
    print(f"blade loop: command arrival after its step (us): p50 {age['p50']:.0f}, p99 "
          f"{age['p99']:.0f}, p99.9 {age['p99.9']:.0f}, max {age['max']:.0f}; on time by "
          f"delay: {table}", file=sys.stderr)
    if good:
        print(f"blade loop: --delay-steps auto: d = {chosen} (the smallest with >= "
              f"{100 * AUTO_ON_TIME:g} % on time)", file=sys.stderr)
    else:
        print(f"blade loop: warning: --delay-steps auto: no delay up to {max(by_delay)} has "
              f"{100 * AUTO_ON_TIME:g} % of the commands on time on this machine now; using "
              f"d = {chosen} ({100 * by_delay[chosen]:.2f} %)", file=sys.stderr)
    _print_damping(args, chosen)
    return chosen


def _print_damping(args: argparse.Namespace, d: int) -> None:
    """The closed-loop modal damping of the design for delay ``d`` (computed or cached)."""
    import numpy as np

    from blade_model.designfile import load_design

    df = load_design(_design_file(argparse.Namespace(**{**vars(args), "delay_steps": d})))
    freq = np.asarray(df.closed_loop_freq) / (2 * np.pi)
    zeta = np.asarray(df.closed_loop_damping)
    rows = "  ".join(f"{c} {f:.1f} Hz {z:.4f}" for c, f, z in
                     zip(df.classes, freq, zeta, strict=True))
    print(f"blade loop: design for d = {d}: closed-loop damping ratio per mode: {rows}",
          file=sys.stderr)


def _check_stability(design_file: str, kind: str, allow_unstable: bool) -> None:
    """Refuse a design whose closed loop on the plant of ``kind`` is unstable (the plant
    node checks the same before it closes the loop)."""
    import numpy as np

    from blade_model.designfile import load_design
    from blade_model.plant import build_plant
    from blade_model.sampled_loop import require_stable, stability_for

    df = load_design(design_file)
    omega = df.params.omega

    def plant() -> Any:
        return build_plant(df.blade, None if omega is None else np.array(omega))

    st = stability_for(df, plant, kind, df.params.structural_damping)
    require_stable(st, allow_unstable)
    if not st.stable:
        print(f"blade loop: warning: --allow-unstable: {st.describe()}", file=sys.stderr)


def _check_dither(spec: Any, design_file: str) -> None:
    """Refuse (ValueError) a dither the LQR node could not generate at the design's rate."""
    from blade_model.designfile import load_design
    from blade_model.dither import Dither

    df = load_design(design_file)
    try:
        Dither(spec, df.K.shape[0], df.params.dt)
    except ValueError as exc:
        msg = f"--dither at the design's {df.params.rate_hz:g} Hz: {exc}"
        raise ValueError(msg) from None


def _topology(args: argparse.Namespace) -> str:
    return DEFAULT_TOPOLOGY[args.mode] if args.topology == "auto" else str(args.topology)


def _run(args: argparse.Namespace, design_file: str) -> int:
    import dataclasses

    from blade_bringup import (
        EXIT_INTERRUPTED,
        LoopConfig,
        LoopConfigError,
        LoopError,
        run_in_process,
        run_processes,
    )
    from blade_model.dither import DitherSpec
    from blade_node_base.errors import NodeError

    dither = DitherSpec() if args.dither is None else \
        dataclasses.replace(args.dither, seed=args.seed)
    sim: dict[str, Any] = {"plant": args.plant, "allow_unstable": args.allow_unstable}
    if args.disturbance_std is not None:
        sim["disturbance_std"] = args.disturbance_std
    if args.fault:
        sim["faults"] = ";".join(args.fault)
    if args.disturbance_bandwidth is not None:
        sim["disturbance_bandwidth_hz"] = args.disturbance_bandwidth
    try:
        cfg = LoopConfig(design_file, mode=args.mode, duration=args.duration,
                         open_loop=args.open_loop, seed=args.seed,
                         record=None if args.record is None else str(args.record),
                         overwrite=args.force, sim=sim, timeout=args.timeout,
                         parameter_services=not args.in_process, log_level="warn",
                         rt_priority=args.rt_priority, topology=_topology(args),
                         recorder_place=args.recorder,
                         record_estimates=args.record_estimates,
                         recorder={"compression": _compression(args)},
                         key_file=None if args.key is None else str(args.key),
                         dither=dither)
    except ValueError as exc:
        return error(str(exc))
    if args.key is not None and not args.open_loop:  # the operator shares the run's key
        import os

        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        print(f"blade loop: ROS domain {domain}; re-arm a tripped stability monitor with "
              f"`ROS_DOMAIN_ID={domain} blade rearm --key {args.key}`", file=sys.stderr)
    progress = StepProgress() if sys.stderr.isatty() else None
    cfg.progress = progress
    try:
        summary = run_in_process(cfg) if args.in_process else run_processes(cfg)
    except LoopConfigError as exc:
        return error(str(exc))
    except (LoopError, NodeError) as exc:
        return error(str(exc), 1)
    finally:
        if progress is not None:
            progress.clear()
    summary.command_time_s = command_wall_time()
    if args.json:
        print_json(summary.as_json())
    else:
        print(summary.text())
    if summary.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_DEGRADED if summary.verdict()[0] != "OK" else 0

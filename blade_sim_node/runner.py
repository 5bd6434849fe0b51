"""Run the node set without ``launch``: three processes (+ the recorder), or all nodes in one
process on one executor. What ``blade loop`` and ``bench/bench_loop.py`` call.

Every process spins the lean `blade_ros.executor.LoopExecutor` unless ``LoopConfig.executor``
is ``rclpy`` (rclpy's SingleThreadedExecutor, kept for comparisons and tests).

Multi-process: every node is ``python -m <pkg>.main --ros-args --params-file RUN.yaml`` in its
own process group, with ``PR_SET_PDEATHSIG`` so it gets SIGTERM if this process dies (no
orphans even on SIGKILL). The run ends when the plant node finishes its ``duration``; then the
estimator and LQR get SIGINT, and the recorder last (so it drains everything). SIGINT/SIGTERM
to this process, or any node exiting on its own, stops all of them the same way (SIGKILL after
a grace period). Each node writes its counters to a summary file at exit; `LoopSummary`
gathers them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

__all__ = ["LoopConfig", "LoopError", "LoopSummary", "run_in_process", "run_processes"]

EXIT_INTERRUPTED = 130


class LoopError(RuntimeError):
    """A node failed or the run timed out (the message says which and why)."""


@dataclasses.dataclass
class LoopConfig:
    """One run of the loop.

    Attributes:
        design_file: the design all nodes load.
        mode: ``lockstep`` | ``realtime``.
        duration: simulated seconds.
        open_loop: zero voltage rate; only the plant node (and the recorder) run.
        seed: noise seed.
        record: MCAP output file (None: no recording).
        overwrite: replace an existing recording.
        sim, estimator, lqr, recorder: extra ROS parameters of each node.
        timeout: wall-clock limit in seconds (None: 120 + 60 x duration).
        parameter_services: give the nodes their ROS parameter services (in-process runs
            leave them out by default: each service is one more entity per executor wake-up).
        metadata: KEY=VALUE entries stored in the recording.
        log_level: ROS log level of in-process nodes (the processes log to files).
        executor: ``loop`` (`blade_ros.executor.LoopExecutor`) or ``rclpy``
            (SingleThreadedExecutor), in every process of the run.
        profile_dir: profile the spin loop of every process (cProfile), writing
            ``<name>.prof`` there (multi-process runs; `blade_ros.executor.profiled`).
        rt_priority: SCHED_FIFO priority of the loop nodes (`blade_ros.rtsched`; 0: the
            default scheduler), realtime mode only (ValueError otherwise): every thread of
            the three node processes (the recorder, off the loop's critical path, keeps the
            default scheduler), or of this process while an in-process run lasts.
    """

    design_file: str
    mode: str = "lockstep"
    duration: float = 1.0
    open_loop: bool = False
    seed: int = 0
    record: str | None = None
    overwrite: bool = False
    sim: dict[str, Any] = dataclasses.field(default_factory=dict)
    estimator: dict[str, Any] = dataclasses.field(default_factory=dict)
    lqr: dict[str, Any] = dataclasses.field(default_factory=dict)
    recorder: dict[str, Any] = dataclasses.field(default_factory=dict)
    timeout: float | None = None
    parameter_services: bool = True
    metadata: dict[str, str] = dataclasses.field(default_factory=dict)
    log_level: str = "info"
    executor: str = "loop"
    profile_dir: str | None = None
    rt_priority: int = 0

    def __post_init__(self) -> None:
        if self.rt_priority and self.mode != "realtime":
            msg = (f"rt_priority {self.rt_priority} applies to the realtime mode only: a "
                   f"{self.mode} loop runs flat out and under SCHED_FIFO would starve every "
                   f"other process of the machine")
            raise ValueError(msg)

    def wall_limit(self) -> float:
        return self.timeout if self.timeout is not None else 120.0 + 60.0 * self.duration

    def node_parameters(self) -> dict[str, dict[str, Any]]:
        """ROS parameters of each node, by node name."""
        common = {"design_file": self.design_file, "mode": self.mode}
        expected = (0 if self.open_loop else 2) + (1 if self.record else 0)
        sim = {**common, "duration": self.duration, "seed": self.seed,
               "open_loop": self.open_loop, "expected_subscribers": expected,
               "linger": True,  # run_processes stops it (in-process runs ignore it)
               **({"start_delay": 1.0} if self.record else {})}
        rec = 1 if self.record else 0
        sim["expected_recorders"] = rec
        out = {"blade_sim": {**sim, **self.sim}}
        if not self.open_loop:
            out["estimator"] = {**common, "expected_subscribers": 1 + rec, **self.estimator}
            out["lqr"] = {**common, "expected_subscribers": 2 + rec, **self.lqr}
        return out

    def recorder_parameters(self) -> dict[str, Any]:
        meta = {"loop.mode": self.mode, "loop.duration": f"{self.duration:g}",
                "loop.seed": str(self.seed), "loop.open_loop": str(self.open_loop).lower(),
                **self.metadata}
        return {"output": str(self.record), "overwrite": self.overwrite,
                "node_parameters": self.parameter_services,
                "metadata": [f"{k}={v}" for k, v in meta.items()],
                "attachments": [self.design_file], **self.recorder}


@dataclasses.dataclass
class LoopSummary:
    """What a run reports: each node's counters (their summary files) and the wall time."""

    sim: dict[str, Any]
    estimator: dict[str, Any] | None
    lqr: dict[str, Any] | None
    wall_time_s: float
    record: str | None = None
    interrupted: bool = False
    cpu_ms_per_step: dict[str, float] = dataclasses.field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """The ``blade loop --json`` object: exactly ``steps``, ``deadline_misses``,
        ``latency_us`` {p50, p99, max}, ``rms_node6`` {F, M, V, Omega}."""
        return {"steps": self.sim["steps"], "deadline_misses": self.sim["deadline_misses"],
                "latency_us": self.sim["latency_us"], "rms_node6": self.sim["rms"]}

    def text(self) -> str:
        """The human-readable summary."""
        s = self.sim
        loop = "open loop" if s["open_loop"] else "closed loop"
        rate = s.get("steps_per_s") or 0.0
        lines = [f"blade loop: {s['mode']}, {loop}, {s['steps']} steps, seed {s['seed']}, "
                 f"design {s['design'][:12]} (delay_steps {s['delay_steps']}"
                 + (f", SCHED_FIFO {s['rt_priority']}" if s.get("rt_priority") else "")
                 + "); loop "
                 f"{s.get('wall_time_s') or 0.0:.2f} s wall ({rate:.0f} steps/s), total "
                 f"{self.wall_time_s:.1f} s"]
        if s["mode"] == "realtime":
            frac = s.get("on_time_fraction")
            lines.append(f"deadline misses: {s['deadline_misses']} of {s['due_steps']} due "
                         f"commands" + (f" (on time {100 * frac:.3f} %)" if frac is not None
                                        else "") + f", late commands {s['late_commands']}; "
                         f"plant steps run late to catch up {s['tick_overruns']}, skipped "
                         f"periods {s.get('skipped_periods', 0)}, "
                         f"realtime factor {s.get('realtime_factor') or 0.0:.3f}")
        else:
            lines.append("deadline misses: 0 (lockstep waits for every command)")
        lat = s["latency_us"]
        lines.append(f"latency sensor publish -> command received (us): p50 {lat['p50']:.0f}"
                     f"  p99 {lat['p99']:.0f}  max {lat['max']:.0f}")
        clamps = f"clamps: plant ua clamp {s['clamp_count']}"
        if self.lqr is not None:
            clamps += (f", lqr rate-limited {self.lqr['rate_limited']}, voltage-limited "
                       f"{self.lqr['voltage_limited']}; watchdog trips "
                       f"{self.lqr['watchdog_trips']}")
        lines.append(clamps)
        rejected = {"blade_sim": s["rejected"]}
        if self.estimator is not None:
            rejected["estimator"] = self.estimator["rejected"]
        if self.lqr is not None:
            rejected["lqr"] = self.lqr["rejected"]
        if any(rejected.values()):
            lines.append(f"rejected messages: {rejected}")
        units = {"F": "N", "M": "N m", "V": "m/s", "Omega": "rad/s"}
        rms = "  ".join(f"{k} [{', '.join(f'{x:.4g}' for x in v)}] {units[k]}"
                        for k, v in s["rms"].items())
        lines.append(f"RMS node {s['rms_node']}: {rms}")
        if self.record:
            lines.append(f"recorded to {self.record}")
        if self.interrupted:
            lines.append("interrupted before the end of the run")
        return "\n".join(lines)


# -- in-process ----------------------------------------------------------------------------
def _overrides(values: dict[str, Any]) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]  # type: ignore[no-untyped-call]


@contextlib.contextmanager
def _signals_to_flag() -> Iterator[dict[str, int]]:
    stop = {"signal": 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def run_in_process(cfg: LoopConfig, extra_nodes: tuple[Any, ...] = (),
                   context: Any = None) -> LoopSummary:
    """All nodes (+ the recorder) in this process on one executor (``cfg.executor``).

    Args:
        cfg: the run.
        extra_nodes: callables ``f(context) -> Node`` added to the executor (tests' probes).
        context: an initialised rclpy Context to use (default: a new one, shut down after).

    Raises:
        DesignMismatchError, NodeConfigError: from the nodes; LoopError: timeout, a refused
        ``cfg.rt_priority``.
    """
    from blade_ros.rtsched import SchedulingError, realtime_priority

    try:
        with realtime_priority(cfg.rt_priority):
            return _run_in_process(cfg, extra_nodes, context)
    except SchedulingError as exc:
        raise LoopError(str(exc)) from None


def _run_in_process(cfg: LoopConfig, extra_nodes: tuple[Any, ...], context: Any
                    ) -> LoopSummary:
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from blade_ros.executor import make_executor
    from estimator_node.node import EstimatorNode
    from lqr_node.node import LqrNode

    from .node import BladeSimNode

    own = context is None
    ctx = Context() if context is None else context
    if own:
        rclpy.init(args=["blade_loop", "--ros-args", "--log-level", cfg.log_level], context=ctx,
                   signal_handler_options=SignalHandlerOptions.NO)
    kinds = {"blade_sim": BladeSimNode, "estimator": EstimatorNode, "lqr": LqrNode}
    nodes: list[Any] = []
    rec: Any = None
    t0 = time.monotonic()
    try:
        with _signals_to_flag() as stop:
            for name, values in cfg.node_parameters().items():
                nodes.append(kinds[name](ctx, parameter_overrides=_overrides(values),
                                         start_parameter_services=cfg.parameter_services))
            sim = nodes[0]
            executor = make_executor(ctx, cfg.executor)
            for n in nodes:
                executor.add_node(n)
            extras = [f(ctx) for f in extra_nodes]
            for n in extras:
                executor.add_node(n)
            if cfg.record:
                rec = _in_process_recorder(ctx, cfg)
                executor.add_node(rec.node)
            end = time.monotonic() + cfg.wall_limit()
            while not sim.finished and not stop["signal"]:
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() > end:
                    msg = f"the loop did not finish within {cfg.wall_limit():g} s"
                    raise LoopError(msg)
            _settle(executor)
            for n in nodes[1:]:
                if n.fatal is not None:
                    raise n.fatal
            if sim.fatal is not None:
                raise LoopError(str(sim.fatal))
            if rec is not None:
                rec.drain(executor)
                rec.finalize()
            for n in nodes:
                n.close()
            counters = {n.get_name(): n.counters() for n in nodes}
            executor.shutdown()
            return LoopSummary(counters["blade_sim"], counters.get("estimator"),
                               counters.get("lqr"), time.monotonic() - t0,
                               cfg.record, bool(stop["signal"]))
    finally:
        for n in nodes:
            n.destroy_node()
        if rec is not None:
            rec.node.destroy_node()
        if own and ctx.ok():
            rclpy.shutdown(context=ctx)


def _settle(executor: Any, quiet: float = 0.1, limit: float = 2.0) -> None:
    """Spin until ``quiet`` seconds pass without a callback (the last step's messages)."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        t = time.monotonic()
        executor.spin_once(timeout_sec=quiet)
        if time.monotonic() - t >= 0.9 * quiet:
            return


def _in_process_recorder(ctx: Any, cfg: LoopConfig) -> Any:
    """The recorder on this process's executor (`blade_ros.recorder.create_recorder`)."""
    from blade_ros.recorder import create_recorder

    return create_recorder(ctx, {**cfg.recorder_parameters(), "node_parameters": False})


# -- multi-process -------------------------------------------------------------------------
_MODULES = {"blade_sim": "blade_sim_node.main", "estimator": "estimator_node.main",
            "lqr": "lqr_node.main"}
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclasses.dataclass
class _Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: Path

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(f"    {line}" for line in text[-lines:])


def child_environment(executor: str = "loop") -> dict[str, str]:
    """The node processes' environment: this one with single-threaded BLAS (unless set) and
    ``$BLADE_EXECUTOR`` = ``executor``.

    OpenBLAS results depend on its thread count (the split of each product), and idle BLAS
    threads spin on the cores the other loop processes need; one thread per node process
    makes runs reproducible across environments and faster.

    No Fast DDS setting is changed: none measured here helped (lockstep, 2000 steps, medians
    of 3 alternating runs, steps/s). LoopExecutor, 3 processes + recorder: default transports
    594, ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` 542, ``=UDPv4`` 581, an XML profile
    (``FASTRTPS_DEFAULT_PROFILES_FILE``) disabling heartbeat piggyback and positive ACKs 542,
    all within the run-to-run spread (463-672). rclpy executor, 3 processes: default 382,
    ``RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS`` 352, ``ASYNCHRONOUS`` 229 (worse: one more
    thread hop per message), SHM 374, UDPv4 442 (spread 313-498). A publish to one matched
    reader costs ~50-130 us whatever the transport, reliability (best effort: the same) or
    history depth (10: the same): the cost is the cross-process wake-up, not the protocol.
    """
    from blade_ros.executor import EXECUTOR_ENV

    env = dict(os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        env.setdefault(var, "1")
    env[EXECUTOR_ENV] = executor
    return env


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a live process (Linux /proc), None if unreadable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start(name: str, cmd: list[str], workdir: Path, cfg: LoopConfig,
           rt_priority: int = 0) -> _Child:
    from blade_ros.rtsched import RT_PRIORITY_ENV

    log = workdir / f"{name}.log"
    env = child_environment(cfg.executor)
    env[RT_PRIORITY_ENV] = str(rt_priority)
    if cfg.profile_dir is not None:
        from blade_ros.executor import PROFILE_ENV

        env[PROFILE_ENV] = cfg.profile_dir
    with log.open("wb") as fh:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=fh,
                                env=env,
                                stderr=subprocess.STDOUT, preexec_fn=_die_with_parent,  # noqa: PLW1509
                                process_group=0)
    return _Child(name, proc, log)


def _stop(children: list[_Child], grace: float) -> None:
    for c in children:
        if c.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                c.proc.send_signal(signal.SIGINT)
    end = time.monotonic() + grace
    for c in children:
        try:
            c.proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()


def run_processes(cfg: LoopConfig, workdir: str | None = None) -> LoopSummary:
    """The nodes (+ the recorder) as separate processes; see the module docstring.

    Args:
        cfg: the run.
        workdir: where the parameter file, the node logs and summaries go (default: a
            temporary directory, removed afterwards).

    Raises:
        LoopError: a node failed (its exit code and the end of its log), or the timeout.
    """
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="blade-loop-") as tmp:
            return run_processes(cfg, tmp)
    wd = Path(workdir)
    params = cfg.node_parameters()
    for name, values in params.items():
        values["summary_file"] = str(wd / f"{name}.json")
    param_file = wd / "run_params.yaml"
    sections = {name: {"ros__parameters": values} for name, values in params.items()}
    if cfg.record:  # the recorder process reads its own section of the file
        from blade_ros.recorder import NODE_NAME

        sections[NODE_NAME] = {"ros__parameters": cfg.recorder_parameters()}
    param_file.write_text(yaml.safe_dump(sections))
    py = sys.executable
    nodes: list[_Child] = []
    recorder: _Child | None = None
    t0 = time.monotonic()
    failure = ""
    interrupted = False
    with _signals_to_flag() as stop:
        try:
            if cfg.record:
                cmd = [py, "-m", "blade_ros.recorder", "--ros-args", "--params-file",
                       str(param_file)]
                recorder = _start("recorder", cmd, wd, cfg)
            for name in params:
                nodes.append(_start(name, [py, "-m", _MODULES[name], "--ros-args",
                                           "--params-file", str(param_file)], wd, cfg,
                                    cfg.rt_priority))
            sim = nodes[0]
            others = nodes[1:] + ([recorder] if recorder is not None else [])
            end = time.monotonic() + cfg.wall_limit()
            everyone = nodes + ([recorder] if recorder is not None else [])
            cpu0: dict[str, float | None] = {}
            cpu1: dict[str, float | None] = {}
            while True:
                if not cpu0 and "starting:" in sim.log.read_text(errors="replace"):
                    cpu0 = {c.name: _cpu_seconds(c.proc.pid) for c in everyone}
                if stop["signal"]:
                    interrupted = True
                    break
                code = sim.proc.poll()
                if code is not None:
                    if code != 0:
                        failure = f"blade_sim exited with code {code}:\n{sim.tail()}"
                    break
                if (wd / "blade_sim.json").is_file():  # finished (lingering)
                    cpu1 = {c.name: _cpu_seconds(c.proc.pid) for c in everyone}
                    break
                dead = [c for c in others if c.proc.poll() is not None]
                if dead:
                    c = dead[0]
                    failure = f"{c.name} exited with code {c.proc.returncode}:\n{c.tail()}"
                    break
                if time.monotonic() > end:
                    failure = f"the loop did not finish within {cfg.wall_limit():g} s"
                    break
                time.sleep(0.05)
        finally:
            # After a complete run the recorder stops first: it stores the (still running)
            # nodes' parameters, and the nodes publish nothing once the plant has finished.
            # Otherwise the nodes stop first, so the recorder drains their last messages.
            complete = not failure and not interrupted
            if recorder is not None and complete:
                _stop([recorder], grace=60.0)
            _stop(nodes, grace=15.0)
            if recorder is not None and not complete:
                _stop([recorder], grace=60.0)
    if recorder is not None and recorder.proc.returncode != 0 and not failure:
        failure = f"recorder exited with code {recorder.proc.returncode}:\n{recorder.tail()}"
    summaries: dict[str, dict[str, Any]] = {}
    for c in nodes:
        path = wd / f"{c.name}.json"
        if path.is_file():
            summaries[c.name] = json.loads(path.read_text())
        elif not failure and not interrupted:
            failure = f"{c.name} wrote no summary (exit code {c.proc.returncode}):\n{c.tail()}"
    if not failure and summaries.get("blade_sim", {}).get("error"):
        failure = f"blade_sim: {summaries['blade_sim']['error']}"
    if failure:
        raise LoopError(failure)
    if "blade_sim" not in summaries:
        msg = "interrupted before the plant node started"
        raise LoopError(msg)
    steps = max(int(summaries["blade_sim"]["steps"]), 1)
    cpu = {name: 1e3 * (b - a) / steps for name, a in cpu0.items()
           if a is not None and (b := cpu1.get(name)) is not None}
    return LoopSummary(summaries["blade_sim"], summaries.get("estimator"),
                       summaries.get("lqr"), time.monotonic() - t0, cfg.record, interrupted,
                       cpu)


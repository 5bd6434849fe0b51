"""The loop nodes (and the recorder) as separate processes, without ``launch``:
`run_processes`.

Every process spins the lean `blade_ros.executor.LoopExecutor` unless ``LoopConfig.executor``
is ``rclpy`` (rclpy's SingleThreadedExecutor, kept for comparisons and tests).

Every node is ``python -m <pkg>.main --ros-args --params-file RUN.yaml`` in its own process
group, with ``PR_SET_PDEATHSIG`` so it gets SIGTERM if this process dies (no orphans even on
SIGKILL). The plant node creates a ready file when it starts stepping (its peers are
matched): the CPU time of the run is counted from there. The run ends when the plant node
finishes its ``duration``; then the estimator and LQR get SIGINT, and the recorder last (so
it drains everything). SIGINT/SIGTERM
to this process, or any node exiting on its own, stops all of them the same way (SIGKILL after
a grace period). Each node writes its counters to a summary file at exit; `LoopSummary`
gathers them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from blade_node_base.auth import RUN_BYTES, write_key
from blade_ros.session import stop_on_signals

from .config import LoopConfig
from .errors import LoopConfigError, LoopError
from .summary import LoopSummary, rejections_text

__all__ = ["check_record_output", "child_environment", "run_processes"]


_MODULES = {"blade_sim": "blade_sim_node.main", "estimator": "estimator_node.main",
            "lqr": "lqr_node.main"}
_PR_SET_PDEATHSIG = 1
_WORKDIR_PREFIX = "blade-loop-"
_OWNER_FILE = "owner.pid"  # the pid of the run that owns a private directory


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
    """The node processes' environment: this one with single-threaded BLAS (unless set),
    ``$BLADE_EXECUTOR`` = ``executor`` and the Fast DDS profiles that free every reader's
    payloads once taken (`blade_ros.dds_memory`, unless the user configured Fast DDS).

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
    from blade_ros.dds_memory import dds_memory_environment
    from blade_ros.executor import EXECUTOR_ENV

    env = dict(os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        env.setdefault(var, "1")
    env[EXECUTOR_ENV] = executor
    dds_memory_environment(env)  # readers free what a peer's oversized messages took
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
    env.update(cfg.node_env.get(name, {}))
    env[RT_PRIORITY_ENV] = str(rt_priority)
    cmd = [*cfg.launch_prefix.get(name, []), *cmd]
    if cfg.profile_dir is not None:
        from blade_ros.executor import PROFILE_ENV

        env[PROFILE_ENV] = cfg.profile_dir
    with log.open("wb") as fh:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=fh,
                                env=env,
                                stderr=subprocess.STDOUT, preexec_fn=_die_with_parent,  # noqa: PLW1509
                                process_group=0)
    return _Child(name, proc, log)


def _remove_stale_workdirs() -> None:
    """Remove the private directories of earlier runs whose process is gone (a SIGKILLed
    ``blade loop`` cannot remove its own; its nodes die with it, PR_SET_PDEATHSIG)."""
    for d in Path(tempfile.gettempdir()).glob(_WORKDIR_PREFIX + "*"):
        try:
            pid = int((d / _OWNER_FILE).read_text())
        except (OSError, ValueError):
            continue  # not ours, or being created
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except PermissionError:
            continue  # alive, another user's


def _report_progress(progress: Callable[[int, int], None], path: Path) -> None:
    """Hand the plant's ``progress_file`` ("k n_steps") to ``progress`` (nothing yet: no
    call; the file is replaced atomically, so a read sees a whole line)."""
    try:
        k, n = (int(x) for x in path.read_text().split())
    except (OSError, ValueError):
        return
    progress(k, n)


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


def check_record_output(record: str | Path | None, overwrite: bool) -> None:
    """Refuse a recording the recorder could not create, before any node starts.

    `run_processes` and `run_in_process` both call it first (and `blade loop` before it
    computes a design): the recorder opens ``record`` only once its node is up (composed
    into the plant node, as a process of its own, or on the in-process executor), so a bad
    path would otherwise surface only after the nodes started, as a node's failure. The rules
    are `blade_ros.bag_writer.BagWriter`'s, which still reports what only writing shows (e.g. a full
    disk).

    Raises:
        LoopConfigError: the directory it goes in does not exist or cannot be written, it exists
            and ``overwrite`` is off, or it is a ``.mcap`` path that is a directory; one
            line naming it.
    """
    if not record:
        return
    path = Path(record)
    parent = path.parent
    where = path if path.exists() else parent
    if not parent.is_dir():
        msg = f"cannot record to {path}: directory {parent} does not exist"
    elif path.exists() and not overwrite:
        msg = f"cannot record to {path}: it already exists (overwrite it, e.g. --force)"
    elif path.suffix == ".mcap" and path.is_dir():
        msg = f"cannot record to {path}: it is a directory"
    elif not os.access(where, os.W_OK | (os.X_OK if where.is_dir() else 0)):
        msg = f"cannot record to {path}: {where} is not writable"
    else:
        return
    raise LoopConfigError(msg)


def run_processes(cfg: LoopConfig, workdir: str | None = None) -> LoopSummary:
    """The nodes (+ the recorder) as separate processes; see the module docstring.

    Args:
        cfg: the run.
        workdir: where the parameter file, the node logs and summaries go (default: a
            temporary directory, removed afterwards).

    Raises:
        LoopError: a node failed (its exit code and the end of its log), or the timeout; an
            unusable ``cfg.record`` before any node starts (`check_record_output`).
        blade_ros.errors.RclCompatError: `blade_ros.rcl_compat` refuses the installed rclpy
            / rmw (checked here once, not by each node).
    """
    check_record_output(cfg.record, cfg.overwrite)
    from blade_ros import rcl_compat  # noqa: F401 - its version gate
    if workdir is None:
        _remove_stale_workdirs()
        with tempfile.TemporaryDirectory(prefix=_WORKDIR_PREFIX) as tmp:
            (Path(tmp) / _OWNER_FILE).write_text(f"{os.getpid()}\n")
            return run_processes(cfg, tmp)
    wd = Path(workdir)
    if cfg.key_file is None:  # the run's own key, in the run's private directory
        cfg = dataclasses.replace(cfg, key_file=str(write_key(wd / "loop.key")))
    if cfg.run_nonce is None:  # and its own identity, whatever the key
        cfg = dataclasses.replace(cfg, run_nonce=secrets.token_hex(RUN_BYTES))
    params = cfg.node_parameters()
    for name, values in params.items():
        values["summary_file"] = str(wd / f"{name}.json")
    ready = wd / "blade_sim.ready"  # the plant creates it when it starts stepping
    params["blade_sim"]["ready_file"] = str(ready)
    progress_file = wd / "progress"
    if cfg.progress is not None:
        params["blade_sim"]["progress_file"] = str(progress_file)
    param_file = wd / "run_params.yaml"
    sections = {name: {"ros__parameters": values} for name, values in params.items()}
    if cfg.record:  # the recorder (process or composed) reads its own section of the file
        from blade_ros.recorder import NODE_NAME

        sections[NODE_NAME] = {"ros__parameters": {**cfg.recorder_parameters(),
                                                   "summary_file": str(wd / "recorder.json")}}
    param_file.write_text(yaml.safe_dump(sections))
    py = sys.executable
    nodes: list[_Child] = []
    recorder: _Child | None = None
    t0 = time.monotonic()
    failure = ""
    interrupted = False
    with stop_on_signals() as stop:
        try:
            if cfg.recorder_process():
                cmd = [py, "-m", "blade_node_base.recording", "--ros-args", "--params-file",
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
                if not cpu0 and ready.exists():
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
                if recorder in dead and cpu0:  # a recording fault never stops the loop
                    others.remove(recorder)
                    dead.remove(recorder)
                if dead:
                    c = dead[0]
                    failure = f"{c.name} exited with code {c.proc.returncode}:\n{c.tail()}"
                    break
                if time.monotonic() > end:
                    failure = f"the loop did not finish within {cfg.wall_limit():g} s"
                    break
                if cfg.progress is not None:
                    _report_progress(cfg.progress, progress_file)
                time.sleep(0.05)
        finally:
            # After a complete run the recorder stops first: it stores the (still running)
            # nodes' parameters, and the nodes publish nothing once the plant has finished.
            # Otherwise the nodes stop first, so the recorder drains their last messages.
            # A recorder composed into the plant's process stops with the plant, first.
            complete = not failure and not interrupted
            if recorder is not None and complete:
                _stop([recorder], grace=60.0)
            if cfg.record and recorder is None and complete:
                _stop(nodes[:1], grace=60.0)
            _stop(nodes, grace=15.0)
            if recorder is not None and not complete:
                _stop([recorder], grace=60.0)
    recorded = _recorder_summary(wd, recorder)
    summaries: dict[str, dict[str, Any]] = {}
    for c in nodes:
        path = wd / f"{c.name}.json"
        if path.is_file():
            summaries[c.name] = json.loads(path.read_text())
        elif not failure and not interrupted:
            failure = f"{c.name} wrote no summary (exit code {c.proc.returncode}):\n{c.tail()}"
    if not failure and summaries.get("blade_sim", {}).get("error"):
        rejected = rejections_text({n: c for n, c in summaries.items() if n != "blade_sim"})
        failure = (f"blade_sim: {summaries['blade_sim']['error']}"
                   + (f"; {rejected}" if rejected else ""))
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
                       cpu, recorder=recorded)


def _recorder_summary(wd: Path, recorder: _Child | None) -> dict[str, Any] | None:
    """The recorder's summary (its ``summary_file``, composed or a process); a recorder
    process that ended without one failed: that is a recording fault of the run."""
    path = wd / "recorder.json"
    if path.is_file():
        with contextlib.suppress(OSError, ValueError):
            out: dict[str, Any] = json.loads(path.read_text())
            return out
    if recorder is None or recorder.proc.returncode == 0:
        return None
    last = (recorder.tail(1).strip() or "no output")
    return {"node": "blade_recorder", "stopped": True, "stopped_at_step": None,
            "error": f"the recorder process exited with code {recorder.proc.returncode} "
                     f"({last})"}

"""Memory of a long realtime loop: the resident set size (RSS) of every node process over time.

Runs ``blade loop --mode realtime --duration S`` (default 600 s; extra ``blade loop`` options
after ``--``, e.g. ``-- --topology three-node --record run.mcap``) and samples ``VmRSS`` from
``/proc/PID/status`` of each node process (``python -m blade_sim_node.main``,
``estimator_node.main``, ``lqr_node.main``, ``blade_ros.recorder``: the children of the
``blade loop`` process) every ``--interval`` seconds.

Time is counted from the loop's start: the plant's ready file (``blade_sim.ready`` in the
run's directory, found through the nodes' ``--params-file``), created when step 0 is
published. Only samples within the loop count (to its wall length ``wall_time_s`` in the
plant's summary file, S when unseen); what the plant does after its last step (the end-of-run
RMS prediction, the summary) is printed apart as ``after``. Per process: RSS at 60 s, at the
end of the loop, the growth between the two, the slope (MB/h, least squares over the samples
from 60 s on), the peak (``VmHWM``) and the largest RSS after the loop; then the verdict
against the project's bar: growth <= 5 MB over a 10-minute run for every node (MB = 10^6
bytes; the kernel's kB are KiB).

The loop gets ``ROS_DOMAIN_ID`` = 190 + (pid mod 10) and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` =
LOCALHOST; ``blade loop``'s own summary is printed after the figures.

    python bench/bench_memory.py [--duration 600] [--interval 5] [--csv FILE] [-- LOOP_ARGS]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

#: The project's bar: RSS growth of every node process over a 10-minute run (MB).
GROWTH_BAR_MB = 5.0
#: Samples before this age (s) are start-up (imports, design, DDS discovery), not growth.
SETTLE_S = 60.0
#: Module of each node process -> the name printed.
NODE_MODULES = {
    "blade_sim_node.main": "blade_sim",
    "estimator_node.main": "estimator",
    "lqr_node.main": "lqr",
    "blade_ros.recorder": "blade_recorder",
}
_MB = 1e6


@dataclass
class Track:
    """The RSS samples of one node process.

    Attributes:
        name: Node name (`NODE_MODULES`).
        pid: Process id.
        samples: (wall time ``time.time()``, RSS in bytes) pairs.
        peak: The last ``VmHWM`` read (bytes).
    """

    name: str
    pid: int
    samples: list[tuple[float, int]] = field(default_factory=list)
    peak: int = 0


def _children(ppid: int) -> list[int]:
    """Pids of the live children of ``ppid`` (from /proc/*/stat)."""
    out = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == ppid:  # fields[0] is the state, [1] the parent pid
            out.append(int(entry.name))
    return out


def _cmdline(pid: int) -> list[str]:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return []
    return [a.decode(errors="replace") for a in argv]


def _node_name(args: list[str]) -> str | None:
    """The node a command line runs (`NODE_MODULES`), or None for another process."""
    for i, arg in enumerate(args[:-1]):
        if arg == "-m" and args[i + 1] in NODE_MODULES:
            return NODE_MODULES[args[i + 1]]
    return None


def _params_dir(args: list[str]) -> Path | None:
    """The run's directory: where the ``--params-file`` of a node's command line is."""
    for i, arg in enumerate(args[:-1]):
        if arg == "--params-file":
            return Path(args[i + 1]).parent
    return None


def _status_bytes(pid: int, keys: tuple[str, ...]) -> dict[str, int]:
    """Fields of /proc/PID/status given in kB (KiB), in bytes; empty when the process is gone."""
    out: dict[str, int] = {}
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in keys:
            out[key] = int(value.split()[0]) * 1024
    return out


def slope_mb_per_h(samples: list[tuple[float, int]]) -> float | None:
    """Least-squares slope of RSS over time, MB/h; None with fewer than two distinct times.

    Args:
        samples: (time in s, RSS in bytes) pairs.
    """
    n = len(samples)
    if n < 2:
        return None
    mt = sum(t for t, _ in samples) / n
    mr = sum(r for _, r in samples) / n
    stt = sum((t - mt) ** 2 for t, _ in samples)
    if stt == 0:
        return None
    s_tr = sum((t - mt) * (r - mr) for t, r in samples)
    return s_tr / stt * 3600.0 / _MB


def _loop_wall(run_dir: Path) -> float | None:
    """The loop's wall time (s) from the plant's summary file, None until it is there."""
    try:
        return float(json.loads((run_dir / "blade_sim.json").read_text())["wall_time_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


@dataclass
class Run:
    """What `sample_loop` saw.

    Attributes:
        code: Exit code of ``blade loop``.
        output: Its output.
        tracks: The node processes by pid.
        loop_start: Wall time the loop started (the ready file's mtime), None if unseen.
        loop_wall: The loop's wall time (s) from the plant's summary (``wall_time_s``: first
            step to last), None if unseen.
    """

    code: int
    output: str
    tracks: dict[int, Track]
    loop_start: float | None
    loop_wall: float | None


def sample_loop(cmd: list[str], env: dict[str, str], interval: float) -> Run:
    """Run ``cmd`` (a ``blade loop``) and sample its node children until it exits.

    Args:
        cmd: The command.
        env: Its environment.
        interval: Seconds between samples.
    """
    tracks: dict[int, Track] = {}
    run_dir: Path | None = None
    loop_start: float | None = None
    loop_wall: float | None = None
    with subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          stdin=subprocess.DEVNULL) as proc:
        out_chunks: list[bytes] = []
        assert proc.stdout is not None
        stdout = proc.stdout
        reader = threading.Thread(target=lambda: out_chunks.append(stdout.read()), daemon=True)
        reader.start()
        next_t = time.monotonic()
        try:
            while proc.poll() is None:
                for pid in _children(proc.pid):
                    if pid not in tracks:
                        args = _cmdline(pid)
                        name = _node_name(args)
                        if name is None:
                            continue
                        tracks[pid] = Track(name, pid)
                        run_dir = run_dir or _params_dir(args)
                if loop_start is None and run_dir is not None:
                    with contextlib.suppress(OSError):
                        loop_start = (run_dir / "blade_sim.ready").stat().st_mtime
                now = time.time()
                for tr in tracks.values():
                    st = _status_bytes(tr.pid, ("VmRSS", "VmHWM"))
                    if "VmRSS" in st:
                        tr.samples.append((now, st["VmRSS"]))
                        tr.peak = st.get("VmHWM", tr.peak)
                next_t += interval
                # Until the next sample, look for the plant's summary often: `blade loop`
                # removes the run's directory soon after the plant writes it.
                while (left := next_t - time.monotonic()) > 0 and proc.poll() is None:
                    if loop_wall is None and run_dir is not None:
                        loop_wall = _loop_wall(run_dir)
                    time.sleep(min(left, 0.1))
        except KeyboardInterrupt:
            proc.send_signal(signal.SIGINT)
            proc.wait()
        reader.join(timeout=10)
    output = b"".join(out_chunks).decode(errors="replace")
    if loop_wall is None:  # the summary's line "loop 606.56 s wall (989 steps/s)"
        m = re.search(r"\bloop ([0-9.]+) s wall", output)
        loop_wall = float(m.group(1)) if m else None
    return Run(proc.returncode, output, tracks, loop_start, loop_wall)


def report(run: Run, duration: float) -> tuple[list[str], bool]:
    """The figures per process (text lines) and whether every node meets `GROWTH_BAR_MB`.

    Args:
        run: The samples.
        duration: The loop's simulated length (s): its wall length when the plant's summary
            was not seen; samples after the loop's end are ``after``.
    """
    lines = [f"{'process':<15} {'pid':>7} {'samples':>7} {'RSS@60s':>9} {'RSS end':>9} "
             f"{'t end':>7} {'growth':>8} {'slope':>9} {'peak':>9} {'after':>9}  verdict",
             f"{'':<15} {'':>7} {'':>7} {'MB':>9} {'MB':>9} {'s':>7} {'MB':>8} "
             f"{'MB/h':>9} {'MB':>9} {'MB':>9}"]
    if run.loop_start is None:
        return [*lines, "the loop never started (no ready file seen): no figures"], False
    t0 = run.loop_start
    end = run.loop_wall if run.loop_wall is not None else duration
    ok = bool(run.tracks)
    for tr in sorted(run.tracks.values(), key=lambda t: (t.name, t.pid)):
        inside = [(t - t0, r) for t, r in tr.samples if 0.0 <= t - t0 <= end]
        after = [r for t, r in tr.samples if t - t0 > end]
        first = next(((t, r) for t, r in inside if t >= SETTLE_S), None)
        if first is None:
            lines.append(f"{tr.name:<15} {tr.pid:>7} {len(tr.samples):>7}  (no sample after "
                         f"{SETTLE_S:g} s of loop: no figures)")
            ok = False
            continue
        last = inside[-1]
        growth = (last[1] - first[1]) / _MB
        slope = slope_mb_per_h([s for s in inside if s[0] >= SETTLE_S])
        verdict = "OK" if growth <= GROWTH_BAR_MB else f"GROWS (> {GROWTH_BAR_MB:g} MB)"
        ok = ok and growth <= GROWTH_BAR_MB
        slope_text = "-" if slope is None else f"{slope:+.2f}"
        after_text = f"{max(after) / _MB:.1f}" if after else "-"
        lines.append(f"{tr.name:<15} {tr.pid:>7} {len(inside):>7} {first[1] / _MB:>9.1f} "
                     f"{last[1] / _MB:>9.1f} {last[0]:>7.0f} {growth:>+8.2f} {slope_text:>9} "
                     f"{tr.peak / _MB:>9.1f} {after_text:>9}  {verdict}")
    return lines, ok


def main() -> int:
    """Run the benchmark; the exit code is 0 when every node meets the bar, 1 otherwise."""
    argv = sys.argv[1:]
    loop_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, loop_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=600.0,
                    help="seconds of the realtime run (default 600)")
    ap.add_argument("--interval", type=float, default=5.0,
                    help="seconds between RSS samples (default 5)")
    ap.add_argument("--csv", type=Path, help="also write every sample (name, pid, age_s, "
                    "rss_bytes) to this file")
    args = ap.parse_args(argv)
    blade = Path(sys.prefix) / "bin" / "blade"
    cmd = [str(blade), "loop", "--mode", "realtime", "--duration", f"{args.duration:g}",
           *loop_args]
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(190 + os.getpid() % 10)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    print(f"$ ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} {' '.join(cmd)}  (RSS every "
          f"{args.interval:g} s)", flush=True)
    t0 = time.monotonic()
    run = sample_loop(cmd, env, args.interval)
    wall = time.monotonic() - t0
    if args.csv is not None:
        t_ref = run.loop_start or 0.0
        with args.csv.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["name", "pid", "t_loop_s", "rss_bytes"])
            for tr in run.tracks.values():
                w.writerows([tr.name, tr.pid, f"{t - t_ref:.2f}", r] for t, r in tr.samples)
    lines, ok = report(run, args.duration)
    load = os.getloadavg()[0]
    loop = "unknown" if run.loop_wall is None else f"{run.loop_wall:.1f} s"
    print(f"blade loop exited with code {run.code} after {wall:.0f} s wall (the loop: {loop}); "
          f"load average {load:.2f}; t from the loop's start; growth = RSS at the loop's end - "
          f"RSS at {SETTLE_S:g} s, bar <= {GROWTH_BAR_MB:g} MB per node; after = largest RSS after "
          "the loop")
    print("\n".join(lines))
    print(f"verdict: {'OK' if ok else 'FAIL'}")
    print("--- blade loop output ---")
    print(run.output.rstrip())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

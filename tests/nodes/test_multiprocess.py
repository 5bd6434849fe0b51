"""The node set as separate processes: `blade loop`, recording, the watchdog when the estimator
is killed, clean shutdown without orphans, and the `ros2 run` executables."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_ros.bag_reader import Recording

from ..commands import BLADE
from ..ros.helpers import wait_until
from ..rosenv import fifo_allowed
from .helpers import SpinThread, reference_in_child

LOOP_TOPICS = ("/sensor_voltages", "/disturbance", "/modal_estimate", "/actuator_command",
               "/plant_state")
FIELDS = {"/sensor_voltages": ("us",), "/disturbance": ("w",), "/modal_estimate": ("x_hat",),
          "/actuator_command": ("ua_dot", "ua"), "/plant_state": ("f", "m", "v", "omega")}


@pytest.fixture
def probe() -> Iterator[SpinThread]:
    spin = SpinThread()
    try:
        yield spin
    finally:
        spin.close()


@pytest.fixture
def realtime_probe() -> Iterator[SpinThread]:
    spin = SpinThread(mode="realtime")
    try:
        yield spin
    finally:
        spin.close()


def _read(path: Path) -> dict[str, list[Any]]:
    """Per topic the decoded (k, stamp, arrays...) rows in file order; /clock: times. A
    message repeating the previous one of its topic byte for byte is a lockstep re-send (the
    plant asked again for a step under load; the estimator answered again): left out."""
    out: dict[str, list[Any]] = {}
    last: dict[str, bytes] = {}
    for m, msg in Recording(path).decoded():
        if last.get(m.topic) == m.data:
            continue
        last[m.topic] = m.data
        if m.topic in FIELDS:
            row = (int(msg.k), msg.header.stamp.sec, msg.header.stamp.nanosec,
                   *(np.asarray(getattr(msg, f), dtype=float) for f in FIELDS[m.topic]))
            out.setdefault(m.topic, []).append(row)
        elif m.topic == "/clock":
            out.setdefault(m.topic, []).append((msg.clock.sec, msg.clock.nanosec))
    return out


# slow since the default run's 6 min budget; covered there by three processes equal run_direct:
# tests/nodes/test_multihost.py::test_lockstep_across_hosts_is_run_direct; recorded:
# tests/ros/test_recording_full_disk.py [process]
@pytest.mark.slow
@pytest.mark.multiprocess
def test_recorded_runs_have_every_step_and_are_bit_identical(
        tmp_path: Path, atr_design_file_default: Path) -> None:
    """`blade loop`, closed loop, 2 s, recorded (the recorder in the plant's process): the
    three-node set, then the fused controller — both recordings complete from k = 0 and
    identical, and equal to run_direct."""
    steps, seed = 2000, 5
    runs = []
    for i, topology in ((1, "three-node"), (2, "fused")):
        out = tmp_path / f"run{i}.mcap"
        t0 = time.monotonic()
        res = subprocess.run([BLADE, "loop", "--duration", "2", "--record", str(out), "--seed",
                              str(seed), "--design", str(atr_design_file_default), "--json",
                              "--topology", topology, "--record-estimates"],
                             capture_output=True, text=True, timeout=600, check=False)
        assert res.returncode == 0, res.stderr
        summary = json.loads(res.stdout)
        print(f"\nrun {i} ({topology}): {time.monotonic() - t0:.1f} s wall, summary {summary}")
        assert set(summary) == {"steps", "requested_steps", "deadline_misses",
                                "on_time_fraction", "realtime_factor", "loop_wall_s",
                                "bringup_wall_s", "command_wall_s", "latency_us",
                                "rms_node6", "predicted_rms_node6",
                                "predicted_rms_node6_dither", "counters", "verdict",
                                "reasons", "dither", "recorder"}
        assert summary["dither"] is None  # off by default
        assert summary["predicted_rms_node6_dither"] is None
        assert summary["requested_steps"] == steps
        assert set(summary["latency_us"]) == {"p50", "p99", "p99.9", "max"}
        for key in ("rms_node6", "predicted_rms_node6"):
            assert {k: len(v) for k, v in summary[key].items()} == {
                "F": 3, "M": 3, "V": 3, "Omega": 3}
        assert summary["verdict"] == "OK"
        assert summary["steps"] == steps
        rec = _read(out)
        for topic in LOOP_TOPICS:
            assert [r[0] for r in rec[topic]] == list(range(steps)), topic  # no gaps
        assert len(rec["/clock"]) == steps
        counters = Recording(out).counters()
        assert all(c["gaps"] == 0 and c["out_of_order"] == 0 for c in counters.values())
        runs.append((summary, rec))
    (s1, r1), (s2, r2) = runs
    assert s1["rms_node6"] == s2["rms_node6"]
    for topic in LOOP_TOPICS:  # lockstep stamps are sim time: everything is identical
        for a, b in zip(r1[topic], r2[topic], strict=True):
            assert a[:3] == b[:3]
            for x, y in zip(a[3:], b[3:], strict=True):
                assert x.tobytes() == y.tobytes(), topic
    ref = reference_in_child(atr_design_file_default, steps, seed, tmp_path / "ref.npz")
    us = np.array([r[3] for r in r1["/sensor_voltages"]])
    np.testing.assert_array_equal(us, ref["us"])  # the recording is run_direct, bit for bit
    ua_dot = np.array([r[3] for r in r1["/actuator_command"]])
    np.testing.assert_array_equal(ua_dot, ref["ua_dot"])
    for key in ("F", "M", "V", "Omega"):
        np.testing.assert_allclose(s1["rms_node6"][key], ref[key], rtol=1e-12)
    meta = Recording(tmp_path / "run1.mcap").metadata()
    assert {"node_parameters:/blade_sim", "node_parameters:/estimator",
            "node_parameters:/lqr"} <= set(meta)
    meta2 = Recording(tmp_path / "run2.mcap").metadata()
    assert "node_parameters:/estimator" not in meta2
    # (the node-parameter snapshot is best effort; the run's own record is not)
    assert meta2["blade_run"]["user.loop.topology"] == "fused"
    assert meta["blade_run"]["user.loop.topology"] == "three-node"
    assert meta["blade_run"]["user.loop.seed"] == str(seed)


# slow since the default run's 6 min budget; covered there by a recorder process from step 0:
# tests/ros/test_recording_full_disk.py [process]
@pytest.mark.slow
@pytest.mark.multiprocess
def test_recorder_process_has_every_topic_from_step_0(atr_design_file_default: Path,
                                                      tmp_path: Path) -> None:
    """The recorder as a process of its own (`--recorder process`, estimates too): no
    start-up race — every loop topic is complete from k = 0, with no gap or repeat."""
    steps = 1000
    out = tmp_path / "proc.mcap"
    res = subprocess.run([BLADE, "loop", "--duration", str(steps / 1000), "--record", str(out),
                          "--recorder", "process", "--record-estimates", "--design",
                          str(atr_design_file_default), "--json"],
                         capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    rec = _read(out)
    for topic in LOOP_TOPICS:
        assert [r[0] for r in rec[topic]] == list(range(steps)), topic
    counters = Recording(out).counters()
    assert all(c["gaps"] == 0 and c["out_of_order"] == 0 for c in counters.values()), counters


def _node(module: str, workdir: Path, name: str, **params: Any) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", module, "--ros-args"]
    for k, v in params.items():
        value = str(v).lower() if isinstance(v, bool) else str(v)
        args += ["-p", f"{k}:={value}"]
    args += ["-p", f"summary_file:={workdir / (name + '.json')}"]
    log = (workdir / f"{name}.log").open("wb")
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen[bytes], timeout: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


# slow since the default run's 6 min budget; covered there by the watchdog's trip and recovery:
# tests/loop (ControllerStep), test_stalled_controller_makes_the_plant_safe_and_the_run_degraded
# (across processes)
@pytest.mark.slow
@pytest.mark.multiprocess
def test_killed_estimator_trips_the_watchdog_and_restart_resumes(
        tmp_path: Path, atr_design_file_default: Path, probe: SpinThread) -> None:
    """Lockstep: SIGKILL the estimator mid-run; the LQR commands zero
    rate within watchdog_periods, the plant keeps stepping, diagnostics report it; a new
    estimator process brings closed-loop control back."""
    periods = 5
    common = {"design_file": atr_design_file_default}
    p = probe.probe
    sim = _node("blade_sim_node.main", tmp_path, "blade_sim", duration=600.0, **common,
                expected_subscribers=2)  # estimator, probe
    # estimate_timeout 0.2 s: a spurious trip needs a 1 s stall of the estimator (five
    # consecutive stale steps); with 0.05 s this VM's 0.1-0.3 s scheduling stalls under a
    # full test run tripped it about once in a few runs (watchdog_trips == 2)
    lqr = _node("lqr_node.main", tmp_path, "lqr", watchdog_periods=periods,
                estimate_timeout=0.2, **common)
    est = _node("estimator_node.main", tmp_path, "estimator", **common)
    procs = [sim, lqr, est]
    try:
        # Also wait for the probe to have estimates: the estimator waits only for the lqr,
        # so the probe's subscription can match it late (once it had none by step 300)
        wait_until(lambda: p.newest(p.ua_dot) > 300 and bool(p.estimate_steps), 120,
                   "300 closed-loop steps")
        est.kill()
        est.wait()
        wait_until(lambda: any(n.startswith("lqr") and "WATCHDOG" in msg
                               for n, _, msg, _ in p.diag), 60, "the watchdog on diagnostics")
        trip = [(lvl, msg) for n, lvl, msg, _ in p.diag if n.startswith("lqr")
                and "WATCHDOG" in msg]
        # The last estimate the LQR received, from its trip report: the probe's own copy can
        # lag (a CI run had the probe 132 steps behind when the SIGKILL took the estimator's
        # undelivered estimates with it), and it can never be ahead.
        found = re.search(r"no fresh estimate since step (\d+)", trip[0][1])
        assert found is not None, trip[0][1]
        last_estimate = int(found.group(1))
        assert max(p.estimate_steps) <= last_estimate
        wait_until(lambda: p.newest(p.ua_dot) > last_estimate + periods + 60, 60,
                   "the plant to keep stepping")
        assert trip[0][0] == 1  # WARN
        first_zero = min(k for k, v in p.ua_dot.items() if k > last_estimate
                         and not np.any(v))
        print(f"\nlast estimate step {last_estimate}, first zero-rate command {first_zero}; "
              f"diagnostics: {trip[0][1]}")
        assert first_zero - last_estimate <= periods + 1
        hold = [p.ua_dot[k] for k in range(first_zero, first_zero + 40)]
        assert not np.any(hold)  # zero rate: ua held
        est2 = _node("estimator_node.main", tmp_path, "estimator2", **common)
        procs.append(est2)
        restart = p.newest(p.ua_dot)
        wait_until(lambda: max(p.estimate_steps) > restart + 50, 120,
                   "estimates from the restarted estimator")
        wait_until(lambda: any(n.startswith("lqr") and lvl == 0 and "closed loop" in msg
                               for n, lvl, msg, _ in p.diag[-50:]), 30, "recovery")
        newest = p.newest(p.ua_dot)
        assert np.any(p.ua_dot[newest])  # closed-loop commands again
    finally:
        codes = {i: _stop(proc) for i, proc in enumerate(procs) if proc is not est}
    assert all(c == 0 for c in codes.values()), codes
    lqr_summary = json.loads((tmp_path / "lqr.json").read_text())
    sim_summary = json.loads((tmp_path / "blade_sim.json").read_text())
    print(f"lqr: trips at {lqr_summary['trip_steps']}, recoveries at "
          f"{lqr_summary['recover_steps']}, fallback commands "
          f"{lqr_summary['fallback_commands']}, stale {lqr_summary['stale_commands']}")
    assert lqr_summary["watchdog_trips"] == 1
    assert lqr_summary["trip_steps"][0] - last_estimate <= periods + 1
    assert lqr_summary["recover_steps"][0] > lqr_summary["trip_steps"][0]
    assert not lqr_summary["watchdog_tripped"]
    assert sim_summary["steps"] > newest - 10
    assert sim_summary["error"] == ""


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True, check=False)
    return [int(x) for x in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def _start_long_loop(design: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([BLADE, "loop", "--duration", "600", "--design", str(design),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))


def _threads_sched(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of every thread of a process (rclpy's and Fast DDS's included)."""
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(ProcessLookupError):
            tid = int(task.name)
            out.add((os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority))
    return out


@pytest.mark.multiprocess
def test_blade_loop_sigint_stops_every_process(atr_design_file_d1_zs008: Path,
                                               realtime_probe: SpinThread) -> None:
    """A realtime loop (default topology: plant + fused controller), its nodes under
    SCHED_FIFO (every thread of theirs) where this machine allows it; SIGINT stops them all."""
    prio = 13 if fifo_allowed() else 0
    loop = _start_long_loop(atr_design_file_d1_zs008, "--mode", "realtime", "--rt-priority",
                            str(prio))
    try:
        probe = realtime_probe.probe
        wait_until(lambda: probe.newest(probe.us) > 100, 120, "the loop to run")
        kids = _children(loop.pid)
        commands = sorted(Path(f"/proc/{k}/cmdline").read_text().split("\0")[2] for k in kids)
        assert commands == ["blade_sim_node.main", "lqr_node.main"], commands
        policy = os.SCHED_FIFO if prio else os.SCHED_OTHER
        assert [_threads_sched(k) for k in kids] == [{(policy, prio)}] * 2
        loop.send_signal(signal.SIGINT)
        out, err = loop.communicate(timeout=60)
    finally:
        if loop.poll() is None:
            loop.kill()
    assert loop.returncode == 130, err
    assert "interrupted" in out
    assert not [k for k in kids if _alive(k)]


@pytest.mark.multiprocess
def test_node_crash_stops_the_loop_and_sigkill_leaves_no_orphans(
        atr_design_file_default: Path, probe: SpinThread) -> None:
    loop = _start_long_loop(atr_design_file_default)
    try:
        wait_until(lambda: probe.probe.newest(probe.probe.us) > 100, 120, "the loop to run")
        kids = _children(loop.pid)
        names = {k: Path(f"/proc/{k}/cmdline").read_text().split("\0") for k in kids}
        lqr = next(k for k, c in names.items() if "lqr_node.main" in c)
        os.kill(lqr, signal.SIGKILL)
        _, err = loop.communicate(timeout=60)
    finally:
        if loop.poll() is None:
            loop.kill()
    assert loop.returncode == 1
    assert "lqr exited with code -9" in err
    assert not [k for k in kids if _alive(k)]
    # SIGKILL of `blade loop` itself: the children get SIGTERM (PR_SET_PDEATHSIG)
    loop = _start_long_loop(atr_design_file_default)
    n0 = probe.probe.newest(probe.probe.us)
    try:
        wait_until(lambda: len(_children(loop.pid)) == 3, 60, "the node processes")
        kids = _children(loop.pid)
        time.sleep(1.0)
        workdirs = [d for d in Path(tempfile.gettempdir()).glob("blade-loop-*")
                    if (d / "owner.pid").is_file()
                    and (d / "owner.pid").read_text().strip() == str(loop.pid)]
        loop.kill()
        loop.wait()
        wait_until(lambda: not [k for k in kids if _alive(k)], 30, "the orphans to exit")
    finally:
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)
    assert n0 >= 100
    # its private directory (key, logs) is left behind by the SIGKILL; the next run's
    # start removes it (its owner is dead)
    assert len(workdirs) == 1
    assert workdirs[0].is_dir()
    res = subprocess.run([BLADE, "loop", "--duration", "0.05", "--design",
                          str(atr_design_file_default), "--open-loop"], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert not workdirs[0].exists()


def _executable(package: str, name: str) -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / "lib" / package / name


@pytest.mark.multiprocess
def test_ros2_run_executables_take_ros_args_and_report_bad_parameters(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    mode: fast\n")
    runs = {
        "blade_sim": subprocess.Popen(
            [str(_executable("blade_sim_node", "blade_sim")), "--ros-args", "-p",
             f"design_file:={tmp_path / 'missing.npz'}"], stderr=subprocess.PIPE, text=True),
        "estimator": subprocess.Popen(
            [str(_executable("estimator_node", "estimator")), "--ros-args", "--params-file",
             str(params), "-r", "__node:=est2"], stderr=subprocess.PIPE, text=True),
        "lqr": subprocess.Popen(
            [str(_executable("lqr_node", "lqr")), "--ros-args", "-p", "omega:=[1.0, 2.0]"],
            stderr=subprocess.PIPE, text=True),
    }
    errs = {}
    for name, proc in runs.items():
        _, errs[name] = proc.communicate(timeout=120)
        assert proc.returncode == 2, (name, errs[name])
    assert "missing.npz: no such design file" in errs["blade_sim"]
    assert "parameter mode='fast'" in errs["estimator"]
    assert "parameter omega=[1.0, 2.0]" in errs["lqr"]


@pytest.mark.multiprocess
def test_stalled_controller_makes_the_plant_safe_and_the_run_degraded(
        atr_design_file_d1_zs008: Path) -> None:
    """Realtime three-node run; the LQR process is stopped (SIGSTOP) for 0.5 s mid-run: the
    plant applies its own safe state after command_timeout_periods, the deadline misses and
    the LQR's watchdog are counted, `blade loop` exits 5 with a DEGRADED verdict naming
    them, and the counters are in --json."""
    loop = subprocess.Popen([BLADE, "loop", "--mode", "realtime", "--duration", "4",
                             "--topology", "three-node", "--design", str(atr_design_file_d1_zs008),
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_until(lambda: len(_children(loop.pid)) == 3, 60, "the node processes")
        names = {k: Path(f"/proc/{k}/cmdline").read_text() for k in _children(loop.pid)}
        lqr = next(k for k, c in names.items() if "lqr_node.main" in c)
        time.sleep(3.0)  # start-up, then about a second of the run
        os.kill(lqr, signal.SIGSTOP)
        time.sleep(0.5)
        os.kill(lqr, signal.SIGCONT)
        out, err = loop.communicate(timeout=120)
    finally:
        if loop.poll() is None:
            loop.kill()
    assert loop.returncode == 5, err
    summary = json.loads(out)
    c = summary["counters"]
    print(f"\nstalled lqr: on time {summary['on_time_fraction']}, counters {c}, reasons "
          f"{summary['reasons']}")
    assert summary["verdict"] == "DEGRADED"
    assert summary["steps"] == summary["requested_steps"] == 4000
    assert c["safe_trips"] >= 1
    assert summary["deadline_misses"] >= 300  # about 0.5 s of 1 kHz steps
    assert summary["on_time_fraction"] < 0.99
    text = " ".join(summary["reasons"])
    assert "safe state" in text
    assert "on time" in text


# slow since the default run's 6 min budget; covered there by the monitor's trip:
# tests/nodes/test_inprocess.py::test_stability_monitor_trips_in_process
@pytest.mark.slow
@pytest.mark.multiprocess
def test_stability_monitor_trips_across_processes(tmp_path: Path,
                                                  atr_design_file_paper: Path) -> None:
    """`blade loop --allow-unstable` with an unstable design (3 processes + recorder): the
    monitor trips, the recording holds the LQR's ERROR on /diagnostics, the command exits 5
    with a DEGRADED verdict and no clamp."""
    out = tmp_path / "unstable.mcap"
    res = subprocess.run([BLADE, "loop", "--duration", "3", "--seed", "1", "--design",
                          str(atr_design_file_paper), "--allow-unstable", "--record", str(out),
                          "--json"], capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 5, res.stderr
    summary = json.loads(res.stdout)
    assert summary["verdict"] == "DEGRADED"
    assert any("stability monitor tripped" in r for r in summary["reasons"])
    assert "--allow-unstable" in res.stderr  # the warning
    from blade_ros.bag_reader import Recording

    rec = Recording(out)
    levels = [(st.name, st.level[0] if isinstance(st.level, bytes) else st.level)
              for _, msg in rec.decoded(["/diagnostics"]) for st in msg.status]
    assert any(name.startswith("lqr") and level == 2 for name, level in levels)

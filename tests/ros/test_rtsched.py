"""SCHED_FIFO for the loop processes (blade_ros.rtsched): set, inherited by threads started
inside, restored after, refused with a clear error (checked against the kernel's own answer,
os.sched_getscheduler, and against a process stripped of CAP_SYS_NICE by setpriv)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading

import pytest

from blade_ros.rtsched import (
    RT_PRIORITY_ENV,
    SchedulingError,
    current_priority,
    priority_from_env,
    realtime_priority,
)

from ..rosenv import fifo_allowed


def test_priority_is_set_inherited_by_new_threads_and_restored() -> None:
    if not fifo_allowed():
        pytest.skip("this process may not use SCHED_FIFO (no CAP_SYS_NICE, ulimit -r 0)")
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    seen: dict[str, int] = {}

    def child() -> None:
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority

    with realtime_priority(17) as prio:
        assert prio == 17
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 17
        assert current_priority() == 17
        t = threading.Thread(target=child)
        t.start()
        t.join()
    assert seen == {"policy": os.SCHED_FIFO, "priority": 17}
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert current_priority() == 0


def test_zero_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    before = os.sched_getscheduler(0)
    monkeypatch.delenv(RT_PRIORITY_ENV, raising=False)
    with realtime_priority() as prio:
        assert prio == 0
        assert os.sched_getscheduler(0) == before


def test_bad_values_are_specific(monkeypatch: pytest.MonkeyPatch) -> None:
    hi = os.sched_get_priority_max(os.SCHED_FIFO)
    with pytest.raises(SchedulingError, match=rf"priority {hi + 1}: expected 1\.\.{hi}"), \
            realtime_priority(hi + 1):
        pass
    monkeypatch.setenv(RT_PRIORITY_ENV, "high")
    with pytest.raises(SchedulingError, match=r"\$BLADE_RT_PRIORITY='high': expected an int"):
        priority_from_env()
    monkeypatch.setenv(RT_PRIORITY_ENV, " 12 ")
    assert priority_from_env() == 12


@pytest.mark.multiprocess
@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs util-linux setpriv")
def test_refusal_names_the_remedies() -> None:
    # Without CAP_SYS_NICE and with RLIMIT_RTPRIO 0 the kernel refuses (EPERM).
    code = ("import resource; resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
            "from blade_ros.rtsched import realtime_priority\n"
            "with realtime_priority(5): pass\n")
    r = subprocess.run(["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice",
                        sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode != 0
    assert "SCHED_FIFO priority 5 refused by the kernel" in r.stderr
    assert "CAP_SYS_NICE" in r.stderr
    assert "ulimit -r" in r.stderr


@pytest.mark.multiprocess
def test_node_process_with_a_bad_priority_exits_2_with_the_reason() -> None:
    env = {**os.environ, RT_PRIORITY_ENV: "500"}
    r = subprocess.run([sys.executable, "-m", "blade_sim_node.main"], env=env,
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2, r.stderr
    assert "blade_sim: real-time priority 500: expected 1..99" in r.stderr


def test_lockstep_refuses_a_realtime_priority() -> None:
    from blade_bringup import LoopConfig

    with pytest.raises(ValueError, match="rt_priority 5 applies to the realtime mode only"):
        LoopConfig("design.npz", mode="lockstep", rt_priority=5)
    assert LoopConfig("design.npz", mode="realtime", rt_priority=5).rt_priority == 5

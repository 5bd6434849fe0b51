"""Lockstep's promise is determinism: an estimator that stalls for 0.8 s (SIGSTOP, then
SIGCONT) only delays the loop — the run is the undisturbed one bit for bit and says OK — and
a stall longer than the LQR's ``estimate_timeout`` is counted: the run is DEGRADED, naming
the steps decided without their estimate."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from blade_bringup import LoopConfig, run_processes


def _estimator_pid(timeout: float = 60.0) -> int:
    """The estimator process this test's runner started (a child of this process)."""
    me = str(os.getpid())
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                cmd = (entry / "cmdline").read_bytes().split(b"\0")
                ppid = (entry / "stat").read_text().rsplit(")", 1)[1].split()[1]
            except OSError:
                continue
            if b"estimator_node.main" in cmd and ppid == me:
                return int(entry.name)
        time.sleep(0.05)
    msg = "no estimator process"
    raise AssertionError(msg)


def _stalled_run(cfg: LoopConfig, at_step: int, stall: float) -> object:
    """``cfg`` run with its estimator stopped for ``stall`` s once the plant reached
    ``at_step`` (its progress, as the runner reports it)."""
    started = threading.Event()

    def progress(k: int, _n: int) -> None:
        if k >= at_step and not started.is_set():
            started.set()
            threading.Thread(target=stall_it).start()

    def stall_it() -> None:
        pid = _estimator_pid()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(stall)
        os.kill(pid, signal.SIGCONT)

    summary = run_processes(dataclasses.replace(cfg, progress=progress))
    assert started.is_set(), "the run ended before the stall"
    return summary


@pytest.mark.slow
@pytest.mark.multiprocess
@pytest.mark.parametrize(("stall", "timeout"), [(0.8, 2.0), (0.8, 0.3)])
def test_an_estimator_stall_waits_or_is_named(atr_design_file_default: Path, stall: float,
                                              timeout: float) -> None:
    cfg = LoopConfig(str(atr_design_file_default), duration=3.0, seed=9, log_level="warn",
                     lqr={"estimate_timeout": timeout})
    clean = run_processes(cfg)
    stalled: object = _stalled_run(cfg, at_step=1000, stall=stall)
    s, lqr = stalled.sim, stalled.lqr  # type: ignore[attr-defined]
    verdict, reasons = stalled.verdict()  # type: ignore[attr-defined]
    without = lqr["stale_commands"] + lqr["fallback_commands"]
    print(f"\nstall {stall} s, estimate_timeout {timeout} s: {without} commands without their "
          f"estimate (steps {lqr['without_estimate_steps']}); verdict {verdict} {reasons}")
    assert s["steps"] == 3000
    if timeout > stall:  # the loop waited: the deterministic run
        assert without == 0
        assert s["rms"] == clean.sim["rms"]
        assert verdict == "OK", reasons
    else:  # it did not wait: said, with the steps
        assert without > 0
        assert verdict == "DEGRADED"
        steps = ", ".join(map(str, lqr["without_estimate_steps"]))
        assert any("without their estimate" in r and steps in r for r in reasons), reasons

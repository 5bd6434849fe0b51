"""A study on a real Dask cluster (a `dask scheduler` and two `dask worker` processes on
localhost) survives a worker killed mid-study, and an interrupted study resumes: both give
the table of the same study run serially (`-m slow`)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from .conftest import TINY_CASES, blade, same_table, start_blade

#: A minute or two each (a cluster's start, 12 cases of 2 s, a serial reference): slow.
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]


def _dask(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[str]:
    """A ``dask`` command in a session of its own (so its whole group can be killed)."""
    fh = log.open("w")
    return subprocess.Popen([str(Path(sys.executable).parent / "dask"), *args], env=env,
                            stdout=fh, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _wait(what: str, test: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not test():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.2)


def _rows_written(folder: Path) -> int:
    return len(list((folder / "parts").glob("part-*.parquet")))


def test_a_killed_worker_costs_no_case(tmp_path: Path, tiny_spec: Path,
                                       study_env: dict[str, str],
                                       serial_rows: list[dict[str, Any]],
                                       reaper: list[subprocess.Popen[str]]) -> None:
    from blade_study.store import read_rows

    sched_file = tmp_path / "scheduler.json"
    reaper.append(_dask(["scheduler", "--host", "127.0.0.1", "--port", "0",
                         "--no-dashboard", "--scheduler-file", str(sched_file)],
                        study_env, tmp_path / "scheduler.log"))
    _wait("the scheduler file", sched_file.is_file, 60)
    address = json.loads(sched_file.read_text())["address"]
    workers = [_dask(["worker", address, "--nworkers", "1", "--nthreads", "1",
                      "--no-dashboard", "--name", f"w{i}"], study_env,
                     tmp_path / f"worker{i}.log") for i in range(2)]
    reaper.extend(workers)
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(2, timeout=60)
    out = tmp_path / "study"
    run = start_blade("study", str(tiny_spec), "-o", str(out), "--scheduler", address,
                      env=study_env)
    reaper.append(run)
    _wait("the first finished case", lambda: run.poll() is not None or _rows_written(out) >= 1,
          120)
    assert run.poll() is None, run.communicate()
    os.killpg(workers[0].pid, signal.SIGKILL)  # the worker and its nanny, mid-study
    workers[0].wait(timeout=30)
    stdout, stderr = run.communicate(timeout=240)
    assert run.returncode == 0, stderr
    assert re.search(rf"computed {TINY_CASES} now", stdout), stdout
    rows = read_rows(out / "results.parquet")
    assert [r["status"] for r in rows] == ["ok"] * TINY_CASES
    assert same_table(rows, serial_rows) == []


def test_an_interrupted_study_resumes_with_only_the_missing_cases(
        tmp_path: Path, tiny_spec: Path, study_env: dict[str, str],
        serial_rows: list[dict[str, Any]], reaper: list[subprocess.Popen[str]]) -> None:
    from blade_study.store import read_rows

    out = tmp_path / "study"
    run = start_blade("study", str(tiny_spec), "-o", str(out), "--workers", "1",
                      env=study_env)
    reaper.append(run)
    _wait("two finished cases", lambda: run.poll() is not None or _rows_written(out) >= 2, 180)
    assert run.poll() is None, run.communicate()
    run.send_signal(signal.SIGINT)
    _, stderr = run.communicate(timeout=120)
    assert run.returncode == 130, stderr
    done = read_rows(out / "results.parquet")
    assert 2 <= len(done) < TINY_CASES
    assert all(r["status"] == "ok" for r in done)
    again = blade("study", str(tiny_spec), "-o", str(out), "--workers", "1", env=study_env)
    assert again.returncode == 0, again.stderr
    missing = TINY_CASES - len(done)
    assert f"{len(done)} were done, computed {missing} now" in again.stdout
    assert same_table(read_rows(out / "results.parquet"), serial_rows) == []
    # a third run finds nothing to do
    third = blade("study", str(tiny_spec), "-o", str(out), "--serial", env=study_env)
    assert "computed 0 now" in third.stdout

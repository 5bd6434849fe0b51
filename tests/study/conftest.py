"""Fixtures of the study tests: a tiny study (2 s loops of the ATR's ζs = 0.008 design at two
rotor speeds and six seeds), the environment of the processes (the session's design cache,
holding that design), and runs of `blade study` as processes."""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

TINY = """\
study: tiny
blade: atr
compute: [stability, poles, run]
axes:
  speed_ratio: [0.9, 1.0]
  seed: [1, 2, 3, 4, 5, 6]
fixed: {duration: 2.0, zeta_s: 0.008}
noise: {disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, sensor_std: 0.001}
"""
TINY_CASES = 12
#: Columns that are not results: how long a case took.
TIMING = ("elapsed_s",)


@pytest.fixture(scope="session")
def study_env(design_cache: Path, atr_design_file_zs008: Path) -> dict[str, str]:
    """The environment of the processes a test starts: the session's design cache, which
    holds the ζs = 0.008 design every study test uses (no process computes it), one BLAS
    thread (as Dask's workers have)."""
    assert atr_design_file_zs008.parent == design_cache
    return {**os.environ, "BLADE_DESIGN_CACHE": str(design_cache),
            "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@pytest.fixture(scope="session")
def tiny_spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "tiny.yaml"
    path.write_text(TINY)
    return path


def blade(*args: str, env: dict[str, str], timeout: float = 300,
          **kwargs: Any) -> subprocess.CompletedProcess[str]:
    """Run ``blade ARGS`` (the venv's entry point) to completion."""
    return subprocess.run([sys.executable, "-m", "blade_cli.main", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, check=False,
                          **kwargs)


def start_blade(*args: str, env: dict[str, str]) -> subprocess.Popen[str]:
    """Start ``blade ARGS`` in the background (stdout and stderr piped)."""
    return subprocess.Popen([sys.executable, "-m", "blade_cli.main", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@pytest.fixture(scope="session")
def serial_rows(tiny_spec: Path, study_env: dict[str, str],
                tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """The tiny study run serially (in one process, no Dask): the reference table."""
    from blade_study.store import read_rows

    out = tmp_path_factory.mktemp("serial")
    done = blade("study", str(tiny_spec), "-o", str(out), "--serial", env=study_env)
    assert done.returncode == 0, done.stderr
    return read_rows(out / "results.parquet")


def same_table(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> list[str]:
    """The differences between two tables (rows in order, every column but the timing;
    NaN equals NaN), as lines."""
    out = []
    if len(a) != len(b):
        return [f"{len(a)} rows against {len(b)}"]
    for ra, rb in zip(a, b, strict=True):
        if set(ra) != set(rb):
            out.append(f"case {ra.get('case')}: columns {sorted(set(ra) ^ set(rb))}")
            continue
        for k, va in ra.items():
            vb = rb[k]
            if k in TIMING:
                continue
            both_nan = isinstance(va, float) and isinstance(vb, float) and math.isnan(va) \
                and math.isnan(vb)
            if va != vb and not both_nan:
                out.append(f"case {ra.get('case')}: {k} {va!r} != {vb!r}")
    return out


@pytest.fixture
def reaper() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes a test starts; each one still running at its end is killed (its group)."""
    import signal

    procs: list[subprocess.Popen[str]] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                p.kill()
        with contextlib.suppress(subprocess.TimeoutExpired, ValueError):
            p.communicate(timeout=10)

"""tools/setup_ros.sh: quick when nothing changed, and names exactly what is missing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "setup_ros.sh"
# What the script needs besides the build tools it checks for.
BASE_TOOLS = ("bash", "cat", "find", "sort", "xargs", "sha256sum", "cut", "dirname", "awk",
              "head", "tail", "nproc", "rm", "mkdir")


@pytest.mark.multiprocess
def test_second_run_is_quick_when_nothing_changed() -> None:
    res = subprocess.run(["bash", str(SCRIPT), sys.prefix], capture_output=True, text=True,
                         timeout=900, check=False)
    assert res.returncode == 0, res.stderr
    t0 = time.monotonic()
    res = subprocess.run(["bash", str(SCRIPT), sys.prefix], capture_output=True, text=True,
                         timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    assert time.monotonic() - t0 < 5.0
    assert res.stderr == ""


@pytest.mark.multiprocess
def test_missing_build_tools_are_named(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in BASE_TOOLS:
        found = shutil.which(tool)
        assert found, tool
        (bin_dir / tool).symlink_to(found)
    env = dict(os.environ, PATH=str(bin_dir), BLADE_ROS_FORCE="1")
    res = subprocess.run([str(bin_dir / "bash"), str(SCRIPT), sys.prefix], capture_output=True,
                         text=True, timeout=60, check=False, env=env)
    assert res.returncode == 1
    assert "cannot build the msgs_schema ROS 2 interfaces; missing:" in res.stderr
    assert "cmake (Debian: apt-get install cmake)" in res.stderr
    assert "a C compiler" in res.stderr
    assert "a C++ compiler" in res.stderr


@pytest.mark.multiprocess
def test_bad_venv_argument_is_a_clear_error(tmp_path: Path) -> None:
    res = subprocess.run(["bash", str(SCRIPT), str(tmp_path / "nope")], capture_output=True,
                         text=True, timeout=60, check=False)
    assert res.returncode == 1
    assert "does not exist" in res.stderr

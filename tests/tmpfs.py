"""A small tmpfs (a disk that fills up) for the recording-fault tests: `small_disk`.

Mounting needs root (or CAP_SYS_ADMIN); where it cannot mount, the test is skipped with the
reason. The mount is removed afterwards whatever happens.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_disk(where: Path, size: str = "2m") -> Iterator[Path]:
    """A tmpfs of ``size`` mounted at a new directory under ``where`` (skips the test when
    it cannot be mounted); unmounted at the end."""
    mount = where / f"tmpfs-{size}"
    mount.mkdir()
    tool = shutil.which("mount")
    if tool is None:
        pytest.skip("no mount command: cannot make a small tmpfs")
    res = subprocess.run([tool, "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                         capture_output=True, text=True, check=False)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a {size} tmpfs (needs root): {res.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True, check=False)

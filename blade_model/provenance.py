"""Where this software comes from: its version (one source: the installed distribution's
metadata, i.e. ``pyproject.toml``) and the git commit of the checkout it runs from."""

from __future__ import annotations

import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["DISTRIBUTION", "git_commit", "version"]

#: The distribution name in ``pyproject.toml``.
DISTRIBUTION = "active-blade-loop"

_REPO = Path(__file__).resolve().parents[1]


def version() -> str:
    """The installed version of the project (``pyproject.toml``'s ``version``)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "0+unknown"


def git_commit(short: bool = False) -> tuple[str, bool] | None:
    """(commit, dirty) of the checkout this code runs from; None outside a git checkout or
    when git cannot answer within a few seconds.

    ``dirty``: tracked files differ from the commit.
    """
    if not (_REPO / ".git").exists():
        return None
    rev = ["git", "-C", str(_REPO), "rev-parse", *(["--short"] if short else []), "HEAD"]
    status = ["git", "-C", str(_REPO), "status", "--porcelain", "--untracked-files=no"]
    try:
        out = subprocess.run(rev, capture_output=True, text=True, timeout=5, check=False)
        dirty = subprocess.run(status, capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    commit = out.stdout.strip()
    if out.returncode != 0 or not commit:
        return None
    return commit, bool(dirty.stdout.strip())

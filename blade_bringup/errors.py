"""Errors and exit codes of starting and running the loop (one root, `LoopError`)."""

from __future__ import annotations

__all__ = ["EXIT_INTERRUPTED", "LoopConfigError", "LoopError"]

#: Exit code of a run stopped by SIGINT / SIGTERM (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


class LoopError(RuntimeError):
    """A node failed or the run timed out (the message says which and why)."""


class LoopConfigError(LoopError):
    """The run cannot start as configured (e.g. a recording that cannot be created): found
    before any node starts; a usage error (exit 2 in `blade loop`)."""

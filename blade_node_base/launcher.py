"""What a node tells whoever launched it, through files: that it started (the ready file) and
how far it got (the progress file) — for a runner that cannot read the node's topics."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .node import write_atomic

__all__ = ["ProgressFile"]


class ProgressFile:
    """Write ``"k n"`` (``progress()``: the step reached, the steps requested, 0: unlimited)
    to ``path`` every ``period`` s on ``node``'s steady clock, atomically; a write that fails
    is said once and stops it."""

    def __init__(self, node: Any, path: str, progress: Callable[[], tuple[int, int]],
                 period: float = 0.5) -> None:
        self.node, self.path, self.progress = node, Path(path), progress
        self._timer = node.create_timer(period, self._write, clock=node.steady)

    def _write(self) -> None:
        k, n = self.progress()
        try:
            write_atomic(self.path, f"{k} {n}\n")
        except OSError as exc:
            self.node.log.warning(f"progress_file {self.path}: {exc.strerror or exc}; no more "
                                  "progress")
            self._timer.cancel()

"""Progress output for the long steps (stderr; a bar when stderr is a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "StderrProgress", "quiet"]


class Progress:
    """Callback ``progress(stage, fraction)``: fraction 0…1 of the named stage."""

    def __call__(self, stage: str, fraction: float) -> None:
        """Report progress (default: nothing)."""


class StderrProgress(Progress):
    """A one-line bar per stage on stderr (plain lines when not a terminal)."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self._stage: str | None = None
        self._t0 = time.monotonic()
        self._last = -1.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, stage: str, fraction: float) -> None:
        """Write ``stage`` at ``fraction`` (0…1): a bar redrawn in place on a terminal, else a
        plain line per 25 %."""
        frac = min(max(fraction, 0.0), 1.0)
        if stage != self._stage:
            if self._stage is not None and self._tty:
                self.stream.write("\n")
            self._stage, self._t0, self._last = stage, time.monotonic(), -1.0
        if not self._tty and frac < 1.0 and frac - self._last < 0.25:
            return
        self._last = frac
        filled = round(self.width * frac)
        bar = "#" * filled + "." * (self.width - filled)
        line = f"[{bar}] {100 * frac:3.0f}% {stage} ({time.monotonic() - self._t0:.1f} s)"
        if self._tty:
            self.stream.write("\r" + line + ("\n" if frac >= 1.0 else ""))
        else:
            self.stream.write(line + "\n")
        if frac >= 1.0:
            self._stage = None
        self.stream.flush()


quiet = Progress()

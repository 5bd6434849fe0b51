"""Input checks of the loop nodes: vectors from the wire, rejections counted per reason and
logged once per burst, latency percentiles."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BurstLog", "check_vector", "percentiles_us"]

FloatArray = NDArray[np.float64]


class BurstLog:
    """Counts rejected messages per reason and logs each burst once.

    A burst ends after ``quiet`` seconds without a rejection of that reason; the first
    rejection of a burst is logged (with the number suppressed in the previous one).
    """

    def __init__(self, warn: Callable[[str], None], quiet: float) -> None:
        self.warn = warn
        self.quiet = float(quiet)
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def reject(self, reason: str, detail: str) -> None:
        """Count one rejected message; log it if it starts a burst."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = time.monotonic()
        last = self._last.get(reason)
        self._last[reason] = now
        if last is not None and now - last < self.quiet:
            self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
            return
        before = self._suppressed.pop(reason, 0)
        more = f" ({before} more in the previous burst)" if before else ""
        self.warn(f"rejected: {detail}{more}; further '{reason}' rejections are counted, "
                  f"not logged, until {self.quiet:g} s pass without one")

    @property
    def total(self) -> int:
        """Rejections of every reason so far."""
        return sum(self.counts.values())


def check_vector(values: Any, length: int, what: str) -> tuple[FloatArray | None, str, str]:
    """(array, "", "") for a finite vector of ``length``; else (None, reason, detail)."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (length,):
        return None, "wrong_length", f"{what} has {arr.size} entries, expected {length}"
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        return None, "non_finite", f"{what} has {bad} NaN/Inf entries"
    return arr, "", ""


def percentiles_us(samples_ns: Sequence[int] | FloatArray) -> dict[str, float]:
    """p50 / p99 / max of latencies given in ns, in µs (NaN when there are none)."""
    if len(samples_ns) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}

"""Input checks of the loop: vectors from the wire, rejections counted per reason and logged
once per burst, durations in bounded histograms (latency, lateness percentiles)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FloatArray", "Histogram", "Rejections", "check_vector"]

FloatArray = NDArray[np.float64]


class Rejections:
    """Rejected inputs, counted per reason; each burst of one reason is logged once.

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
    if math.isfinite(float(arr.sum())):  # a finite sum has only finite terms (fast path)
        return arr, "", ""
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        return None, "non_finite", f"{what} has {bad} NaN/Inf entries"
    return arr, "", ""


class Histogram:
    """Durations (ns) counted in fixed log-spaced bins: bounded memory however long the run
    (a list of every sample grew ~65 B per step, ~236 MB per hour at 1 kHz). Percentiles
    are read to the bin's resolution (2 % relative, :attr:`RESOLUTION`), the maximum exactly.
    """

    #: Relative width of a bin.
    RESOLUTION = 0.02
    _LO_NS = 1_000.0  # first bin edge: 1 µs (shorter durations go to bin 0)
    _BINS = 1000  # 1 µs x 1.02^1000 ~ 400 s: the last bin takes everything longer

    def __init__(self) -> None:
        self.counts = np.zeros(self._BINS + 1, dtype=np.int64)
        self.n = 0
        self.max_ns = 0
        self._log_step = math.log1p(self.RESOLUTION)

    def add(self, ns: int) -> None:
        """Count one duration."""
        x = max(float(ns), 0.0)
        i = 0 if x < self._LO_NS else min(int(math.log(x / self._LO_NS) / self._log_step) + 1,
                                          self._BINS)
        self.counts[i] += 1
        self.n += 1
        self.max_ns = max(self.max_ns, int(ns))

    def quantile_us(self, q: float) -> float:
        """The ``q`` quantile in µs (the upper edge of its bin; NaN when empty)."""
        if not self.n:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), q * self.n, side="left"))
        edge = self._LO_NS * (1.0 + self.RESOLUTION) ** i
        return min(edge, float(self.max_ns)) / 1e3

    def fraction_below(self, ns: float) -> float:
        """Fraction of the samples shorter than ``ns`` (to the bin's resolution)."""
        if not self.n:
            return float("nan")
        i = 0 if ns < self._LO_NS else int(math.log(ns / self._LO_NS) / self._log_step) + 1
        return float(self.counts[:max(i, 0)].sum()) / self.n

    def summary_us(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max in µs (NaN when empty)."""
        if not self.n:
            nan = float("nan")
            return {"p50": nan, "p99": nan, "p99.9": nan, "max": nan}
        return {"p50": self.quantile_us(0.5), "p99": self.quantile_us(0.99),
                "p99.9": self.quantile_us(0.999), "max": self.max_ns / 1e3}

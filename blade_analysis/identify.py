"""Identification of a record: input–output (PO-MOESP/CVA) and output-only (SSI-COV).

Each method builds a stabilization diagram over model orders, selects the physical modes
(:mod:`.stabilization`) and estimates standard errors of f and ζ from independent segments
of the record (the full-record estimate uses the sum of the segments' data, so the segments
cost only their realization step).

Time series: y (n_samples, n_out) sensor voltages, u (n_samples, n_in) measured inputs (the
applied disturbance w, constant channels dropped), sample k at t = k·dt.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from .errors import AnalysisError
from .progress import Progress, quiet
from .stabilization import (
    Diagram,
    IdentifiedMode,
    StabilityCriteria,
    segment_spread,
    select_modes,
    stabilization,
)
from .subspace import FloatArray, ModalSet, MoespGram, correlations, era, moesp, window_gram
from .subspace import channel_scales as _scales

__all__ = ["IO", "OUTPUT_ONLY", "Identification", "Settings", "identify_io",
           "identify_output_only"]

IO = "io"
OUTPUT_ONLY = "output-only"


@dataclasses.dataclass(frozen=True)
class Settings:
    """Identification settings (defaults fit the ATR loop at 1 kHz with 24 sensors).

    Attributes:
        horizon: past and future block rows of the subspace method (IO).
        max_order, order_step, min_order: orders of the stabilization diagram.
        weighting: "cva" (canonical variate) or "moesp" (PO-MOESP) for the IO method.
        ssi_rows: block rows (= columns) of the SSI-COV Hankel matrix.
        ssi_max_order: largest SSI-COV order.
        segments: independent segments for the standard errors (≥ 2).
        fmax_fraction: physical modes only below this fraction of the sampling rate.
        criteria: stable-pole criteria.
    """

    horizon: int = 20
    max_order: int = 160
    order_step: int = 4
    min_order: int = 8
    weighting: str = "cva"
    ssi_rows: int = 40
    ssi_max_order: int = 120
    segments: int = 4
    fmax_fraction: float = 0.45
    criteria: StabilityCriteria = dataclasses.field(default_factory=StabilityCriteria)

    def orders(self, n_max: int) -> list[int]:
        """Model orders of the stabilization diagram: ``min_order`` to ``min(n_max, max_order)``."""
        top = min(n_max, self.max_order)
        return list(range(self.min_order, top + 1, self.order_step))


@dataclasses.dataclass(frozen=True)
class Identification:
    """Result of one method on one record.

    Attributes:
        method: "io" or "output-only".
        modes: the physical modes (frequency order), with standard errors.
        diagram: the stabilization diagram of the whole record.
        dt: sampling period; n_samples: record length; segments: segments used.
        settings: the settings.
    """

    method: str
    modes: list[IdentifiedMode]
    diagram: Diagram
    dt: float
    n_samples: int
    segments: int
    settings: Settings

    @property
    def duration_s(self) -> float:
        """Length of the record (s)."""
        return self.n_samples * self.dt


def _segment_bounds(n: int, count: int, min_len: int) -> list[tuple[int, int]]:
    count = max(1, min(count, n // min_len))
    edges = np.linspace(0, n, count + 1).astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def active_inputs(u: FloatArray) -> FloatArray:
    """The non-constant input channels (the disturbance acts on a subset of w)."""
    keep = np.std(u, axis=0) > 0
    if not np.any(keep):
        msg = "the disturbance w is zero on every channel: no input for the IO method"
        raise AnalysisError(msg)
    out: FloatArray = u[:, keep]
    return out


def identify_io(y: FloatArray, u: FloatArray, dt: float, settings: Settings | None = None,
                progress: Progress = quiet) -> Identification:
    """Input–output identification (w → us) with PO-MOESP/CVA (see :func:`.ident.moesp`)."""
    st = Settings() if settings is None else settings
    u = active_inputs(u)
    if y.shape[0] != u.shape[0]:
        msg = f"{y.shape[0]} output samples but {u.shape[0]} input samples"
        raise AnalysisError(msg)
    su, sy = _scales(u, "input"), _scales(y, "output")
    v = np.hstack([u / su, (y - y.mean(axis=0)) / sy])
    i = st.horizon
    bounds = _segment_bounds(v.shape[0], st.segments, 50 * i)
    parts = []
    for j, (a, b) in enumerate(bounds):
        progress("io: lagged products", j / len(bounds))
        parts.append(MoespGram(i, window_gram(v[a:b], 2 * i), b - a, su, sy))
    progress("io: lagged products", 1.0)
    total = parts[0]
    for p in parts[1:]:
        total = total + p
    orders = st.orders((i - 1) * y.shape[1])
    progress("io: realizations", 0.0)
    full = moesp(total, orders, dt, weighting=st.weighting)
    seg_sets: list[list[ModalSet]] = []
    if len(parts) > 1:
        for j, p in enumerate(parts):
            progress("io: realizations", (j + 1) / (len(parts) + 1))
            seg_sets.append(moesp(p, _segment_orders(orders), dt, weighting=st.weighting))
    progress("io: realizations", 1.0)
    return _finish(IO, full, seg_sets, dt, y.shape[0], len(parts), st)


def identify_output_only(y: FloatArray, dt: float, settings: Settings | None = None,
                         progress: Progress = quiet) -> Identification:
    """Output-only identification with SSI-COV (ERA on output correlations)."""
    st = Settings() if settings is None else settings
    r = st.ssi_rows
    sy = _scales(y, "output")
    ys = (y - y.mean(axis=0)) / sy
    bounds = _segment_bounds(ys.shape[0], st.segments, 20 * (2 * r + 1))
    corr = []
    for j, (a, b) in enumerate(bounds):
        progress("output-only: correlations", j / len(bounds))
        corr.append(correlations(ys[a:b], 2 * r + 1))
    progress("output-only: correlations", 1.0)
    weights = np.array([b - a for a, b in bounds], dtype=float)
    mean = np.tensordot(weights / weights.sum(), np.stack(corr), axes=1)
    orders = st.orders(min(st.ssi_max_order, r * y.shape[1]))
    progress("output-only: realizations", 0.0)
    full = era(mean, orders, dt, r, r, sy)
    seg_sets: list[list[ModalSet]] = []
    if len(corr) > 1:
        for j, c in enumerate(corr):
            progress("output-only: realizations", (j + 1) / (len(corr) + 1))
            seg_sets.append(era(c, _segment_orders(orders), dt, r, r, sy))
    progress("output-only: realizations", 1.0)
    return _finish(OUTPUT_ONLY, full, seg_sets, dt, y.shape[0], len(corr), st)


def _segment_orders(orders: list[int]) -> list[int]:
    """Orders realized per segment: every other order of the upper half (where
    :func:`.stabilization.segment_spread` reads the segments' poles)."""
    return orders[len(orders) // 2::2]


def _finish(method: str, full: list[ModalSet], seg_sets: list[list[ModalSet]], dt: float,
            n: int, n_seg: int, st: Settings) -> Identification:
    diagram = stabilization(full, st.criteria)
    modes = select_modes(diagram, method, st.fmax_fraction / dt)
    if seg_sets:
        modes = segment_spread(modes, [stabilization(s, st.criteria) for s in seg_sets],
                               upper_half=False)
    return Identification(method, modes, diagram, dt, n, n_seg, st)

"""Identification of a record: from the recorded dither (IO per band, the closed loop's
method when a dither ran), output-only (SSI-COV per band on the spatially whitened sensor
voltages alone) and input–output from the disturbance (PO-MOESP/CVA, the labelled
simulation check).

- **dither** (:func:`identify_dither`, when the controller added a known excitation,
  :mod:`blade_model.dither`): IO from the recorded dither to the sensors, per band, with the
  jackknife standard errors of the output-only method; consistent in closed loop (the
  dither is independent of the noise that the feedback correlates with the commands).
- **output-only** (:func:`identify_output_only`, the method for real rigs): the sensor
  voltages only; frequency bands (:data:`DEFAULT_BANDS`) each anti-alias filtered and
  decimated, the channels spatially whitened, SSI-COV (Peeters & De Roeck 1999) with every
  channel a reference, block rows from 1.5 periods of the band's lowest frequency, stabilization
  diagram (:attr:`Settings.ssi_criteria`), and standard errors of f and ζ by the
  delete-one-segment jackknife over ``ssi_segments`` segments (a sampled form of the
  covariance propagation of Reynders, Pintelon & De Roeck 2008; calibration checked by
  ``bench/bench_identification_mc.py``). Consistent in closed loop: the sensor noise the
  feedback correlates with the commands is white at the sensors, and the correlations at
  lags ≥ 1 of the closed loop's outputs are those of its (closed-loop) poles.
- **input–output** (:func:`identify_io`): w → us with PO-MOESP/CVA; it needs the simulated
  disturbance w, which no rig measures: a *simulation check* only. Standard errors from the
  spread of ``segments`` independent segments (std / √segments; the full-record estimate
  uses the sum of the segments' data, so the segments cost only their realization step).

Time series: y (n_samples, n_out) sensor voltages, u (n_samples, n_in) measured inputs (IO:
the applied disturbance w, constant channels dropped), sample k at t = k·dt.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np

from .errors import AnalysisError
from .progress import Progress, quiet
from .stabilization import (
    Diagram,
    IdentifiedMode,
    StabilityCriteria,
    match_pole,
    segment_spread,
    select_modes,
    stabilization,
)
from .subspace import (
    FloatArray,
    ModalSet,
    MoespGram,
    correlations,
    era,
    lowpass_decimate,
    moesp,
    select_references,
    window_gram,
)
from .subspace import channel_scales as _scales

__all__ = ["DEFAULT_BANDS", "DITHER", "IO", "OUTPUT_ONLY", "BandPlan", "Identification",
           "Settings", "band_plan", "identify_dither", "identify_io", "identify_output_only"]

IO = "io"
OUTPUT_ONLY = "output-only"
DITHER = "dither"

#: Default bands of the output-only method (Hz): bf1–bf2, tors1–bf4, tors2 and up (ATR).
DEFAULT_BANDS: tuple[tuple[float, float], ...] = ((10.0, 45.0), (45.0, 130.0), (130.0, 1e9))


@dataclasses.dataclass(frozen=True)
class Settings:
    """Identification settings (defaults fit the ATR loop at 1 kHz with 24 sensors).

    Attributes:
        horizon: past and future block rows of the subspace method (IO).
        max_order, order_step, min_order: orders of the stabilization diagram.
        weighting: "cva" (canonical variate) or "moesp" (PO-MOESP) for the IO method.
        ssi_rows: block rows (= columns) of every band's SSI-COV Hankel matrix (None: from
            ``ssi_periods``; 40 with no bands).
        ssi_max_order: largest SSI-COV order.
        segments: independent segments for the IO standard errors (≥ 2).
        ssi_bands: output-only frequency bands (Hz, [f_lo, f_hi)), each decimated and
            identified on its own (:func:`band_plan`); () for one full-rate band.
        ssi_periods: block rows span this many periods of a band's lowest frequency.
        ssi_refs: reference channels of SSI-COV (0: all; else chosen by pivoted QR).
        ssi_segments: segments of the output-only jackknife.
        ssi_estimate_orders: orders averaged for an output-only estimate.
        ssi_highpass: high-pass corner of a band as a fraction of its f_lo (0: none).
        ssi_whiten: whiten each band's channels spatially before SSI-COV (see
            :func:`identify_output_only`, step 2).
        dither_horizons: MOESP/CVA horizon (block rows, at the band's decimated rate) per
            band of the dither method (:func:`identify_dither`): ~1 period of the ATR's
            bf1 in the low band, 2.5 of tors1 in the middle one, 2.6 of tors2 at full rate.
        fmax_fraction: physical modes only below this fraction of the sampling rate.
        criteria: stable-pole criteria (IO).
        dither_criteria: stable-pole criteria of the dither method (ζ within 10 %, MAC > 0.95,
            physical mode in ≥ 30 % of the orders: the closed loop's modes at ζ ≈ 0.05 in the
            full-rate band need high orders, where ζ moves more from order to order).
        ssi_criteria: stable-pole criteria of the output-only method (ζ within 15 %, MAC >
            0.9, physical mode in ≥ 30 % of the orders: the correlations of a 60 s record
            move the poles and shapes of well-damped, weakly excited modes more from order to
            order than the IO Gram).
    """

    horizon: int = 20
    max_order: int = 160
    order_step: int = 4
    min_order: int = 8
    weighting: str = "cva"
    ssi_rows: int | None = None
    ssi_max_order: int = 120
    segments: int = 4
    ssi_bands: tuple[tuple[float, float], ...] = DEFAULT_BANDS
    ssi_periods: float = 1.5
    ssi_refs: int = 0
    ssi_segments: int = 12
    ssi_estimate_orders: int = 6
    ssi_highpass: float = 0.0
    ssi_whiten: bool = True
    dither_horizons: tuple[int, ...] = (14, 14, 20)
    fmax_fraction: float = 0.45
    criteria: StabilityCriteria = dataclasses.field(default_factory=StabilityCriteria)
    ssi_criteria: StabilityCriteria = dataclasses.field(default_factory=lambda: StabilityCriteria(
        damping_tol=0.15, mac_min=0.9, min_share=0.3))
    dither_criteria: StabilityCriteria = dataclasses.field(
        default_factory=lambda: StabilityCriteria(damping_tol=0.10, mac_min=0.95, min_share=0.3))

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
    total = _sum_grams(parts)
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


@dataclasses.dataclass(frozen=True)
class BandPlan:
    """How one frequency band is identified (see :func:`band_plan`).

    Attributes:
        f_lo, f_hi: modes are selected with f_lo ≤ f < f_hi (Hz).
        decimation: keep every ``decimation``-th sample after the low-pass.
        cutoff_hz: Butterworth corner of the anti-alias low-pass (0: no filter).
        rows: block rows (= block columns) of the Hankel matrix at the decimated rate.
        dt: decimated sampling period (s).
    """

    f_lo: float
    f_hi: float
    decimation: int
    cutoff_hz: float
    rows: int
    dt: float


def band_plan(f_lo: float, f_hi: float, dt: float, st: Settings) -> BandPlan:
    """Decimation, anti-alias corner and block rows of one band.

    The corner is 1.25 f_hi and the decimated Nyquist frequency at least 1.4× the corner
    (a band reaching above 0.3/dt is kept at full rate, unfiltered); the block rows span
    ``ssi_periods`` periods of the band's lowest frequency f_lo (``ssi_rows`` overrides).
    """
    nyq = 0.5 / dt
    if f_hi >= 0.6 * nyq:
        q, cut = 1, 0.0
    else:
        cut = 1.25 * f_hi
        q = max(1, int(nyq // (1.4 * cut)))
    dtb = q * dt
    rows = st.ssi_rows if st.ssi_rows is not None else int(
        np.ceil(st.ssi_periods / (max(f_lo, 1e-3) * dtb)))
    rows = max(rows, 4)
    return BandPlan(f_lo, f_hi, q, cut, rows, dtb)


def _jackknife(corr: list[FloatArray], weights: FloatArray) -> list[FloatArray]:
    """Delete-one means of the segment correlations."""
    tot = np.tensordot(weights, np.stack(corr), axes=1)
    return [(tot - w * c) / (weights.sum() - w) for c, w in zip(corr, weights, strict=True)]


def _estimate(sets: list[ModalSet], mode: IdentifiedMode) -> tuple[float, float]:
    """Mean f and ζ of the pole matched to ``mode`` over the given orders (NaN: none)."""
    fs, zs = [], []
    for s in sets:
        j = match_pole(s, mode.frequency_hz, mode.shape)
        if j is not None:
            fs.append(float(s.frequency_hz[j]))
            zs.append(float(s.damping_ratio[j]))
    if not fs:
        return float("nan"), float("nan")
    return float(np.mean(fs)), float(np.mean(zs))


def _estimator_orders(mode: IdentifiedMode, count: int) -> list[int]:
    """The orders of a mode's estimate: up to ``count`` of the upper half of its cluster."""
    o = np.unique(np.asarray(mode.orders))
    o = o[o >= np.median(o)]
    if o.size > count:
        o = o[np.round(np.linspace(0, o.size - 1, count)).astype(int)]
    return [int(v) for v in o]


def identify_output_only(y: FloatArray, dt: float, settings: Settings | None = None,
                         progress: Progress = quiet) -> Identification:
    """Output-only identification from the sensor signals alone: SSI-COV per frequency band
    on spatially whitened channels, with a jackknife over segments for the uncertainty.

    Method, per band of :attr:`Settings.ssi_bands` (:func:`band_plan`):

    1. anti-alias low-pass (causal Butterworth) and decimation (:func:`.lowpass_decimate`);
       the poles of the system are unchanged, the filter's own poles lie above the band;
    2. spatial whitening (``ssi_whiten``): the band's channels are multiplied by ``R₀^{-½}``,
       R₀ their zero-lag covariance (:func:`_whiten`), so that every direction of the
       sensor space has unit power — the zero-lag, spatial part of the canonical-variate
       weighting of subspace identification (Van Overschee & De Moor, *Subspace
       Identification for Linear Systems*, 1996). The poles are unchanged; the shapes are
       mapped back by ``R₀^{½}``. Why: in the closed loop the tails of the strongly excited
       modes (bc1, tors1) dominate every single channel at a weak mode's frequency (bf2:
       its own peak stands little above the rest along its shape, far above it in the best
       direction, ``bench/bench_output_only_floor.py``); whitened, the weak mode has a
       direction of its own in the Hankel matrix. ``bench/bench_identification_mc.py
       --legacy-output-only`` measures this method against the unwhitened one with 8
       pivoted-QR references and MAC 0.95 (the previous default) on the same records;
    3. output correlations ``R_j`` of every channel, j = 1 … 2 rows + 1, for each of
       ``ssi_segments`` consecutive segments; the record's are their length-weighted mean;
       references: all channels (``ssi_refs`` 0), or ``ssi_refs`` chosen by pivoted QR of
       the correlations' dominant subspace (:func:`.select_references`);
    4. SSI-COV (Peeters & De Roeck, "Reference-based stochastic subspace
       identification for output-only modal analysis", MSSP 13 (1999)): block Hankel of
       ``R_j`` (rows × rows blocks, all outputs × references), one SVD, realizations of every
       order (ERA, :func:`.era`); block rows span ``ssi_periods`` periods of the band's
       lowest frequency f_lo, so that the Hankel matrix (lags 1 … 2 rows + 1) spans twice
       that: for the ATR's low band (f_lo = 10 Hz, decimated 6× to 167 Hz) 25 block rows,
       lags up to 0.3 s = 3.6 periods of bf1 (longer rows only add lags where the
       correlations of the well-damped closed-loop modes are noise: worse on the dev seeds);
    5. stabilization diagram and physical modes (:mod:`.stabilization`, criteria
       :attr:`Settings.ssi_criteria`: stable pole = f within 1 %, ζ within 15 %, MAC > 0.9
       of the previous order, 0 < ζ < 0.3; physical mode = cluster of stable poles in
       ≥ 30 % of the orders), modes kept in f_lo ≤ f < f_hi;
    6. estimate and uncertainty: f and ζ of a mode are the means of its matched pole over up
       to ``ssi_estimate_orders`` orders of the upper half of its cluster; their variance is
       the delete-one-segment jackknife ``(g − 1)/g Σ (θ₍ⱼ₎ − θ̄)²`` over the g segments
       (each replicate realized from the mean correlations of the other g − 1 segments at the
       same orders; Quenouille–Tukey jackknife, Efron & Stein, Ann. Stat. 9 (1981)). It is
       a sampled version of the first-order covariance propagation of Reynders, Pintelon &
       De Roeck, "Uncertainty bounds on modal parameters obtained from stochastic subspace
       identification", MSSP 22 (2008): both push the segment-to-segment covariance of the
       correlations through the same realization; the calibration (coverage of ±2σ) is
       checked by ``bench/bench_identification_mc.py`` and the tests.

    The combined diagram holds, per order, each band's poles inside its band.
    """
    st = Settings() if settings is None else settings
    sy = _scales(y, "output")
    ys = (y - y.mean(axis=0)) / sy
    plans = _plans(dt, st)
    n_out = y.shape[1]
    n_ref = min(st.ssi_refs, n_out) if st.ssi_refs > 0 else n_out
    cap = min(p.rows for p in plans) * n_ref
    orders = st.orders(min(st.ssi_max_order, cap))
    modes: list[IdentifiedMode] = []
    band_diagrams: list[tuple[BandPlan, Diagram]] = []
    n_seg = 1
    for p in plans:
        step = f"output-only: band {p.f_lo:g}–{p.f_hi:g} Hz"
        progress(step, 0.0)
        yb = lowpass_decimate(ys, p.decimation, p.cutoff_hz, dt,
                              highpass_hz=st.ssi_highpass * p.f_lo)
        sb = _scales(yb, "output")
        yb = yb / sb
        scale: FloatArray = sy * sb  # the band's channels → the sensor voltages
        if st.ssi_whiten:
            yb, unwhiten = _whiten(yb)
            scale = scale[:, None] * unwhiten
        n_lag = 2 * p.rows + 1
        bounds = _segment_bounds(yb.shape[0], st.ssi_segments, 10 * n_lag)
        corr = [correlations(yb[a:b], n_lag) for a, b in bounds]
        weights = np.array([b - a for a, b in bounds], dtype=float)
        mean = np.tensordot(weights / weights.sum(), np.stack(corr), axes=1)
        refs = select_references(mean, n_ref)
        full = era(mean[:, :, refs], orders, p.dt, p.rows, p.rows, scale)
        jack = _jackknife(corr, weights) if len(corr) > 1 else []
        progress(step, 0.3)
        dg, found = _band_modes(full, orders, p, st.ssi_criteria, OUTPUT_ONLY,
                                _era_replicas(jack, refs, p, scale), len(corr), st,
                                _sub_progress(progress, step, 0.3))
        band_diagrams.append((p, dg))
        if found is None:
            continue
        modes += found
        n_seg = max(n_seg, len(corr))
        progress(step, 1.0)
    modes.sort(key=lambda m: m.frequency_hz)
    return Identification(OUTPUT_ONLY, modes, _combine(band_diagrams, st.ssi_criteria), dt,
                          y.shape[0], n_seg, st)


def _whiten(y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(y R₀^{-½}, R₀^{½})``: the channels of ``y`` spatially whitened by its zero-lag
    covariance ``R₀ = yᵀy / N`` (symmetric square roots; eigenvalues floored at 1e-12 of the
    largest), and the matrix that maps a whitened shape back."""
    ev, vec = np.linalg.eigh(y.T @ y / y.shape[0])
    ev = np.maximum(ev, ev.max() * 1e-12)
    white: FloatArray = y @ ((vec / np.sqrt(ev)) @ vec.T)
    back: FloatArray = (vec * np.sqrt(ev)) @ vec.T
    return white, back


def _plans(dt: float, st: Settings) -> list[BandPlan]:
    """The bands' plans (:func:`band_plan`) below ``fmax_fraction`` of the sampling rate;
    no bands: one full-rate band of ``ssi_rows`` (40 when not set) block rows."""
    top = st.fmax_fraction / dt
    if not st.ssi_bands:
        return [BandPlan(0.0, top, 1, 0.0, st.ssi_rows or 40, dt)]
    return [band_plan(lo, min(hi, top), dt, st) for lo, hi in st.ssi_bands if lo < top]


def identify_dither(y: FloatArray, d: FloatArray, dt: float, settings: Settings | None = None,
                    progress: Progress = quiet) -> Identification:
    """Input–output identification with the recorded dither as the input: d → us.

    ``d`` (n_samples, n_act) is the dither voltage the controller added at each step
    (:mod:`blade_model.dither`; topic ``dither``, field ``ua``). The dither is independent of
    the disturbance and of every noise of the loop, so the closed loop from d to the sensors
    is identified consistently (its poles are the closed loop's: the feedback's commands,
    correlated with the noise, are not used as inputs, and the disturbance's response is
    unmeasured process noise to this method). In open loop d → us is the plant.

    Method, per band of :attr:`Settings.ssi_bands` (:func:`band_plan`, horizon
    :attr:`Settings.dither_horizons`):

    1. the same causal anti-alias low-pass on d and on us, then decimation (filtering both
       sides of a linear system by one filter leaves their relation unchanged; the filter's
       poles do not enter);
    2. PO-MOESP/CVA (Verhaegen, "Identification of the deterministic part of MIMO state
       space models given in innovations form from input-output data", Automatica 30 (1994);
       Larimore's CVA weighting, :func:`.subspace.moesp`) on the Gram matrices of
       ``ssi_segments`` consecutive segments, added: the past inputs and outputs are the
       instrument, so the method is consistent with the unmeasured disturbance's response
       and white sensor noise;
    3. stabilization diagram (:attr:`Settings.dither_criteria`) and physical modes of the
       band;
    4. estimates and delete-one-segment jackknife standard errors as in
       :func:`identify_output_only` (each replicate realized from the Gram matrix of the
       record without one segment).

    Raises:
        AnalysisError: no dither (zero on every channel), or lengths that differ.
    """
    st = Settings() if settings is None else settings
    keep = np.std(d, axis=0) > 0
    if d.ndim != 2 or not np.any(keep):
        msg = "the dither is zero on every channel: no input for the dither method"
        raise AnalysisError(msg)
    if y.shape[0] != d.shape[0]:
        msg = f"{y.shape[0]} sensor samples but {d.shape[0]} dither samples"
        raise AnalysisError(msg)
    d = d[:, keep]
    sy, sd = _scales(y, "output"), _scales(d, "dither")
    ys, ds = (y - y.mean(axis=0)) / sy, d / sd
    plans = _plans(dt, st)
    horizons = st.dither_horizons if st.ssi_bands else (st.horizon,)
    if len(horizons) < len(plans):
        msg = f"{len(plans)} bands but {len(horizons)} dither horizons"
        raise AnalysisError(msg)
    n_out = y.shape[1]
    orders = st.orders(min((h - 1) * n_out for h in horizons[:len(plans)]))
    modes: list[IdentifiedMode] = []
    band_diagrams: list[tuple[BandPlan, Diagram]] = []
    n_seg = 1
    for p, h in zip(plans, horizons, strict=False):
        step = f"dither: band {p.f_lo:g}–{p.f_hi:g} Hz"
        progress(step, 0.0)
        yb = lowpass_decimate(ys, p.decimation, p.cutoff_hz, dt)
        db = lowpass_decimate(ds, p.decimation, p.cutoff_hz, dt)
        syb, sdb = _scales(yb, "output"), _scales(db, "dither")
        v = np.hstack([db / sdb, yb / syb])
        bounds = _segment_bounds(v.shape[0], st.ssi_segments, 50 * h)
        scale = sy * syb
        parts = [MoespGram(h, window_gram(v[a:b], 2 * h), b - a, sdb, scale)
                 for a, b in bounds]
        total = _sum_grams(parts)
        progress(step, 0.2)
        full = moesp(total, orders, p.dt, weighting=st.weighting, ridge=_DITHER_RIDGE)
        dg, found = _band_modes(full, orders, p, st.dither_criteria, DITHER,
                                _moesp_replicas(total, parts, p.dt, st.weighting), len(parts),
                                st, _sub_progress(progress, step, 0.3))
        band_diagrams.append((p, dg))
        if found is None:
            continue
        modes += found
        n_seg = max(n_seg, len(parts))
        progress(step, 1.0)
    modes.sort(key=lambda m: m.frequency_hz)
    return Identification(DITHER, modes, _combine(band_diagrams, st.dither_criteria), dt,
                          y.shape[0], n_seg, st)


Realize = Callable[[int, list[int]], list[ModalSet]]


def _sum_grams(parts: list[MoespGram]) -> MoespGram:
    """The Gram matrix of the whole record: its segments' added."""
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    return total


def _band_modes(full: list[ModalSet], orders: list[int], p: BandPlan,
                crit: StabilityCriteria, method: str, realize: Realize, g: int,
                st: Settings, report: Callable[[float], None]
                ) -> tuple[Diagram, list[IdentifiedMode] | None]:
    """A band's stabilization diagram and its physical modes in f_lo ≤ f < f_hi, with the
    jackknife's estimates and standard errors (:func:`_jackknifed`; none selected: None)."""
    dg = stabilization(full, crit)
    found = [m for m in select_modes(dg, method, p.f_hi) if m.frequency_hz >= p.f_lo]
    if not found:
        return dg, None
    return dg, _jackknifed(found, dict(zip(orders, full, strict=True)), realize, g, st,
                           report)

#: Ridge of the dither method's Gram matrices (a band-limited dither is singular outside
#: its band).
_DITHER_RIDGE = 1e-6


def _moesp_replicas(total: MoespGram, parts: list[MoespGram], dt: float, weighting: str
                    ) -> Realize:
    """Replicate j of a band's dither MOESP: the record's Gram without segment j."""
    def realize(j: int, orders: list[int]) -> list[ModalSet]:
        rest = MoespGram(total.horizon, total.gram - parts[j].gram, total.n - parts[j].n,
                         total.su, total.sy)
        return moesp(rest, orders, dt, weighting=weighting, ridge=_DITHER_RIDGE)
    return realize


def _era_replicas(jack: list[FloatArray], refs: list[int], p: BandPlan, scale: FloatArray
                  ) -> Realize:
    """Replicate j of a band's SSI-COV: ERA of the j-th delete-one correlations."""
    def realize(j: int, orders: list[int]) -> list[ModalSet]:
        return era(jack[j][:, :, refs], orders, p.dt, p.rows, p.rows, scale)
    return realize


def _sub_progress(progress: Progress, step: str, start: float) -> Callable[[float], None]:
    """Progress of a step's jackknife: fractions ``start`` … 1 of the step."""
    return lambda f: progress(step, start + (1.0 - start) * f)


def _jackknifed(found: list[IdentifiedMode], by_order: dict[int, ModalSet], realize: Realize,
                g: int, st: Settings, report: Callable[[float], None]) -> list[IdentifiedMode]:
    """Point estimates and delete-one jackknife standard errors of a band's modes.

    f and ζ of a mode: the means of its matched pole (:func:`.match_pole`) over up to
    ``ssi_estimate_orders`` orders of the upper half of its cluster; replicate j realizes
    the same orders from the data without segment j (``realize(j, orders)``); the variance
    is ``(g − 1)/g Σ (θ₍ⱼ₎ − θ̄)²`` over the g replicates (scaled up when a replicate lost the
    mode; at most one may). Modes whose point estimate is lost are dropped.
    """
    est_orders = {id(m): _estimator_orders(m, st.ssi_estimate_orders) for m in found}
    all_orders = sorted({o for v in est_orders.values() for o in v})
    point = []
    for m in found:
        f, z = _estimate([by_order[o] for o in est_orders[id(m)]], m)
        point.append(m.replace(frequency_hz=f, damping_ratio=z))
    reps: list[list[tuple[float, float]]] = [[] for _ in found]
    if g > 1:
        for j in range(g):
            report(j / g)
            sets = dict(zip(all_orders, realize(j, all_orders), strict=True))
            for k, m in enumerate(found):
                fz = _estimate([sets[o] for o in est_orders[id(m)]], point[k])
                if np.isfinite(fz[0]):
                    reps[k].append(fz)
    out = []
    for k, mk in enumerate(point):
        m = mk
        if len(reps[k]) >= max(2, g - 1):
            arr = np.asarray(reps[k])
            var = (g - 1) / g * np.sum((arr - arr.mean(axis=0)) ** 2, axis=0) \
                * g / arr.shape[0]
            m = m.replace(frequency_std_hz=float(np.sqrt(var[0])),
                          damping_ratio_std=float(np.sqrt(var[1])))
        if np.isfinite(m.frequency_hz):
            out.append(m)
    report(1.0)
    return out


def _combine(parts: list[tuple[BandPlan, Diagram]], crit: StabilityCriteria) -> Diagram:
    """One diagram of the bands: per order, each band's poles inside its band."""
    if len(parts) == 1:
        return parts[0][1]
    sets, status = [], []
    for q in range(len(parts[0][1].sets)):
        fs, zs, sh, po, sts = [], [], [], [], []
        for p, dg in parts:
            s, stt = dg.sets[q], dg.status[q]
            keep = (s.frequency_hz >= p.f_lo) & (s.frequency_hz < p.f_hi)
            fs.append(s.frequency_hz[keep])
            zs.append(s.damping_ratio[keep])
            sh.append(s.shapes[:, keep])
            po.append(s.poles[keep])
            sts.append(stt[keep])
        order = parts[0][1].sets[q].order
        sets.append(ModalSet(order, np.concatenate(fs), np.concatenate(zs),
                             np.concatenate(sh, axis=1), np.concatenate(po)))
        status.append(np.concatenate(sts).astype(np.int8))
    return Diagram(sets, status, crit)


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

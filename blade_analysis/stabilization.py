"""Stabilization diagram, stable-pole criteria, automatic selection of physical modes, MAC,
and the matching of a mode's pole across models (:func:`match_pole`, for the jackknife).

A pole of the model of order n is **stable** when the model of the previous order in the
diagram has a pole with (criteria of :class:`StabilityCriteria`, defaults; the output-only
method uses ζ within 15 %, MAC > 0.95, 30 % of the orders, see
:attr:`blade_analysis.identify.Settings.ssi_criteria`)

- frequency within 1 % (``|f_n − f_{n−1}| / f_n < frequency_tol``),
- damping ratio within 5 % (``|ζ_n − ζ_{n−1}| / ζ_n < damping_tol``),
- mode shape MAC above 0.98 (``mac_min``),

and its damping ratio is physical (``0 < ζ < damping_max``, default 0.3). A **physical mode**
is a cluster of stable poles (frequency within 2 · frequency_tol of the cluster's latest
pole, MAC above ``cluster_mac``) found in at least ``min_share`` of the orders (default 40 %).
Its frequency and damping ratio are the medians over the cluster members of the upper half
of its orders (low orders are biased by unmodelled dynamics), its shape that of the member
nearest the median frequency.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from .subspace import ComplexArray, FloatArray, ModalSet

__all__ = [
    "NEW",
    "STABLE",
    "STABLE_FREQUENCY",
    "STABLE_FREQUENCY_DAMPING",
    "Diagram",
    "IdentifiedMode",
    "StabilityCriteria",
    "label_modes",
    "mac",
    "match_pole",
    "segment_spread",
    "select_modes",
    "stabilization",
]

#: Pole status in the diagram (per pole, relative to the previous order).
NEW, STABLE_FREQUENCY, STABLE_FREQUENCY_DAMPING, STABLE = 0, 1, 2, 3


def mac(a: ComplexArray, b: ComplexArray) -> FloatArray:
    """Modal assurance criterion ``|aᵢᴴ bⱼ|² / (‖aᵢ‖² ‖bⱼ‖²)`` of the columns, (ka, kb)."""
    a2 = np.atleast_2d(a.T).T if a.ndim == 1 else a
    b2 = np.atleast_2d(b.T).T if b.ndim == 1 else b
    num = np.abs(np.conj(a2).T @ b2) ** 2
    den = np.outer(np.sum(np.abs(a2) ** 2, axis=0), np.sum(np.abs(b2) ** 2, axis=0))
    out: FloatArray = num / np.where(den > 0, den, 1.0)
    return out


@dataclasses.dataclass(frozen=True)
class StabilityCriteria:
    """Stable-pole and physical-mode criteria (see the module docstring)."""

    frequency_tol: float = 0.01
    damping_tol: float = 0.05
    mac_min: float = 0.98
    damping_max: float = 0.3
    cluster_mac: float = 0.9
    min_share: float = 0.4

    def describe(self) -> str:
        """The criteria as one sentence (for reports)."""
        return (f"stable pole: frequency within {100 * self.frequency_tol:g} %, damping ratio "
                f"within {100 * self.damping_tol:g} %, MAC > {self.mac_min:g} of a pole of the "
                f"previous order, 0 < ζ < {self.damping_max:g}; physical mode: stable poles "
                f"within {200 * self.frequency_tol:g} % and MAC > {self.cluster_mac:g} in at "
                f"least {100 * self.min_share:g} % of the orders")


@dataclasses.dataclass(frozen=True)
class Diagram:
    """A stabilization diagram: the modes of every order and each pole's status.

    Attributes:
        sets: one :class:`ModalSet` per model order, increasing order.
        status: per set, (k,) int8 status (NEW … STABLE).
        criteria: the criteria used.
    """

    sets: list[ModalSet]
    status: list[NDArray[np.int8]]
    criteria: StabilityCriteria

    @property
    def orders(self) -> list[int]:
        """The model order of each set, increasing."""
        return [s.order for s in self.sets]


def stabilization(sets: Sequence[ModalSet], criteria: StabilityCriteria | None = None
                  ) -> Diagram:
    """Status of every pole relative to the poles of the previous order."""
    crit = StabilityCriteria() if criteria is None else criteria
    status: list[NDArray[np.int8]] = []
    prev: ModalSet | None = None
    for cur in sets:
        st = np.zeros(len(cur), dtype=np.int8)
        if prev is not None and len(prev) and len(cur):
            df = np.abs(cur.frequency_hz[:, None] - prev.frequency_hz[None, :]) \
                / cur.frequency_hz[:, None]
            near = np.argmin(df, axis=1)
            macs = mac(cur.shapes, prev.shapes)
            for q, j in enumerate(near):
                if df[q, j] >= crit.frequency_tol:
                    continue
                st[q] = STABLE_FREQUENCY
                z, zp = cur.damping_ratio[q], prev.damping_ratio[j]
                if abs(z - zp) < crit.damping_tol * abs(z):
                    st[q] = STABLE_FREQUENCY_DAMPING
                    if macs[q, j] > crit.mac_min and 0 < z < crit.damping_max:
                        st[q] = STABLE
        status.append(st)
        prev = cur
    return Diagram(list(sets), status, crit)


@dataclasses.dataclass(frozen=True)
class IdentifiedMode:
    """A physical mode selected from a stabilization diagram.

    Attributes:
        frequency_hz, damping_ratio: medians over the cluster of stable poles.
        damping_ratio_std: standard error of ζ (segments; NaN until estimated).
        frequency_std_hz: standard error of the frequency (segments; NaN until estimated).
        shape: (n_out,) complex mode shape at the sensors (unit norm).
        n_stable: stable poles in the cluster; orders: the model orders they come from.
        method: "io", "output-only" or "dither".
        label: mode class from MAC labelling (bf1, …) or None; label_mac: its MAC.
    """

    frequency_hz: float
    damping_ratio: float
    shape: ComplexArray
    n_stable: int
    orders: tuple[int, ...]
    method: str
    damping_ratio_std: float = float("nan")
    frequency_std_hz: float = float("nan")
    label: str | None = None
    label_mac: float = float("nan")

    def replace(self, **changes: object) -> IdentifiedMode:
        """A copy with the given fields changed (e.g. standard errors, label)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


@dataclasses.dataclass
class _Cluster:
    f: list[float]
    z: list[float]
    shapes: list[ComplexArray]
    orders: list[int]


def select_modes(diagram: Diagram, method: str, fmax_hz: float | None = None
                 ) -> list[IdentifiedMode]:
    """Physical modes of a diagram (clusters of stable poles), sorted by frequency."""
    crit = diagram.criteria
    clusters: list[_Cluster] = []
    for cur, st in zip(diagram.sets, diagram.status, strict=True):
        for q in np.flatnonzero(st == STABLE):
            f, z = float(cur.frequency_hz[q]), float(cur.damping_ratio[q])
            if fmax_hz is not None and f > fmax_hz:
                continue
            phi = cur.shapes[:, q]
            best, best_mac = None, crit.cluster_mac
            for c in clusters:
                if c.orders[-1] == cur.order:
                    continue
                if abs(f - c.f[-1]) >= 2 * crit.frequency_tol * f:
                    continue
                m = float(mac(phi[:, None], c.shapes[-1][:, None])[0, 0])
                if m > best_mac:
                    best, best_mac = c, m
            if best is None:
                clusters.append(_Cluster([f], [z], [phi], [cur.order]))
            else:
                best.f.append(f)
                best.z.append(z)
                best.shapes.append(phi)
                best.orders.append(cur.order)
    need = max(2, int(np.ceil(crit.min_share * len(diagram.sets))))
    modes = []
    for c in clusters:
        if len(c.f) < need:
            continue
        upper = np.asarray(c.orders) >= np.median(c.orders)  # higher orders: less bias
        f_up, z_up = np.asarray(c.f)[upper], np.asarray(c.z)[upper]
        fm = float(np.median(f_up))
        rep = int(np.flatnonzero(upper)[np.argmin(np.abs(f_up - fm))])
        modes.append(IdentifiedMode(fm, float(np.median(z_up)), c.shapes[rep], len(c.f),
                                    tuple(c.orders), method))
    modes.sort(key=lambda m: m.frequency_hz)
    return _merge_duplicates(modes, crit)


def _merge_duplicates(modes: list[IdentifiedMode], crit: StabilityCriteria
                      ) -> list[IdentifiedMode]:
    """Two clusters of one mode (a gap in its stable run): keep the larger. Clusters that
    share orders are two poles of the same models — two close modes, whose identified
    shapes may be alike (see :func:`blade_analysis.predict.pair_modes`) — and both stay."""
    out: list[IdentifiedMode] = []
    for m in modes:
        dup = next((o for o in out
                    if abs(o.frequency_hz - m.frequency_hz) < 2 * crit.frequency_tol
                    * m.frequency_hz
                    and not set(o.orders) & set(m.orders)
                    and mac(o.shape[:, None], m.shape[:, None])[0, 0] > crit.cluster_mac), None)
        if dup is None:
            out.append(m)
        elif m.n_stable > dup.n_stable:
            out[out.index(dup)] = m
    return out


def segment_spread(modes: Sequence[IdentifiedMode], segments: Sequence[Diagram],
                   frequency_tol: float = 0.02, mac_min: float = 0.8, *,
                   upper_half: bool = True) -> list[IdentifiedMode]:
    """Standard errors of f and ζ from diagrams of independent data segments.

    For each mode and segment: the median f and ζ of the poles (of the upper half of the
    orders, or of every order when ``upper_half`` is False: the segments were realized at
    high orders only) within ``frequency_tol`` and MAC > ``mac_min`` of the mode; the
    standard error is the
    standard deviation over the segments divided by √(number of segments) (the variance of
    an estimate from the whole record, n segments long, is 1/n of a segment's).
    """
    out = []
    for mode in modes:
        fz: list[tuple[float, float]] = []
        for dg in segments:
            top = dg.sets[len(dg.sets) // 2:] if upper_half else dg.sets
            fs: list[float] = []
            zs: list[float] = []
            for s in top:
                if not len(s):
                    continue
                df = np.abs(s.frequency_hz - mode.frequency_hz) / mode.frequency_hz
                macs = mac(s.shapes, mode.shape[:, None])[:, 0]
                ok = np.flatnonzero((df < frequency_tol) & (macs > mac_min)
                                    & (s.damping_ratio > 0))
                if ok.size:
                    j = ok[np.argmax(macs[ok])]
                    fs.append(float(s.frequency_hz[j]))
                    zs.append(float(s.damping_ratio[j]))
            if fs:
                fz.append((float(np.median(fs)), float(np.median(zs))))
        if len(fz) >= 2:
            arr = np.asarray(fz)
            se = arr.std(axis=0, ddof=1) / np.sqrt(len(segments))
            out.append(mode.replace(frequency_std_hz=float(se[0]),
                                    damping_ratio_std=float(se[1])))
        else:
            out.append(mode)
    return out


def label_modes(modes: Sequence[IdentifiedMode], frequency_hz: FloatArray,
                shapes: ComplexArray, classes: Sequence[str], *, mac_min: float = 0.5,
                frequency_tol: float = 0.1, exclude: Sequence[bool] | None = None
                ) -> list[IdentifiedMode]:
    """Label identified modes with the predicted mode classes by MAC (one to one).

    Candidates must lie within ``frequency_tol`` (relative) of the predicted frequency; the
    pairing maximizes the total of ``MAC − 2 |Δf/f|`` (assignment problem, so that of two
    similar shapes the one at the predicted frequency wins); a pair is accepted when its MAC
    exceeds ``mac_min``. ``exclude`` marks identified modes already explained otherwise
    (e.g. aliases of modes above Nyquist): they stay unlabelled.

    Args:
        modes: identified modes (shapes at the sensors).
        frequency_hz: (k,) predicted frequencies; shapes: (n_out, k) predicted shapes at the
            sensors; classes: their labels.
    """
    if not modes:
        return []
    ident = np.stack([m.shape for m in modes], axis=1)
    macs = mac(ident, shapes)
    f_id = np.array([m.frequency_hz for m in modes])
    rel = np.abs(f_id[:, None] / frequency_hz[None, :] - 1.0)
    near = rel < frequency_tol
    if exclude is not None:
        near &= ~np.asarray(exclude, dtype=bool)[:, None]
    score = np.where(near, np.maximum(macs - 2.0 * rel, 0.0), 0.0)
    rows, cols = linear_sum_assignment(-score)
    out = [m.replace(label=None, label_mac=float(np.max(macs[i]) if macs.shape[1] else 0.0))
           for i, m in enumerate(modes)]
    for r, c in zip(rows, cols, strict=True):
        if score[r, c] > 0 and macs[r, c] > mac_min:
            out[r] = out[r].replace(label=classes[c], label_mac=float(macs[r, c]))
    return out


def match_pole(s: ModalSet, frequency_hz: float, shape: ComplexArray,
               frequency_tol: float = 0.02, mac_min: float = 0.8) -> int | None:
    """Index of the pole of ``s`` that is ``frequency_hz``/``shape``'s mode: within
    ``frequency_tol`` (relative), MAC > ``mac_min``, ζ > 0, maximizing MAC − 5 |Δf/f|
    (two close modes are told apart by their shapes); None when there is none."""
    if not len(s) or not np.isfinite(frequency_hz):
        return None
    rel = np.abs(s.frequency_hz / frequency_hz - 1.0)
    macs = mac(s.shapes, shape[:, None])[:, 0]
    ok = np.flatnonzero((rel < frequency_tol) & (macs > mac_min) & (s.damping_ratio > 0))
    if not ok.size:
        return None
    return int(ok[np.argmax(macs[ok] - 5.0 * rel[ok])])

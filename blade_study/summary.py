"""What a study's table says, in numbers: the stability range along an axis, the
identification's bias, σ and coverage per mode over seeds, a sweep's curves (median over
seeds). Pure functions of the rows (dicts, as :func:`.store.read_rows` gives them); the
report draws them and ``bench/bench_identification_mc.py`` prints them.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["FaultEffect", "IdentificationStats", "StableRange", "Sweep", "design_modes",
           "fault_effects", "identification_stats", "methods_in", "ok_rows", "stable_ranges",
           "sweep"]

Row = dict[str, Any]


def ok_rows(rows: Sequence[Row]) -> list[Row]:
    """The rows whose case ran without error."""
    return [r for r in rows if r.get("status") == "ok"]


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def design_modes(rows: Sequence[Row]) -> list[str]:
    """The design modes that have loop-pole columns (``cl.MODE.zeta``), in column order."""
    out: dict[str, None] = {}
    for r in rows:
        for k in r:
            m = re.fullmatch(r"cl\.(.+)\.zeta", k)
            if m:
                out[m.group(1)] = None
    return list(out)


def methods_in(rows: Sequence[Row]) -> list[str]:
    """The identification methods that have columns (``id.METHOD.found``)."""
    out: dict[str, None] = {}
    for r in rows:
        for k in r:
            m = re.fullmatch(r"id\.(.+)\.found", k)
            if m and r[k] is not None:
                out[m.group(1)] = None
    return list(out)


@dataclasses.dataclass(frozen=True)
class IdentificationStats:
    """One method's identification of one design mode over the records it applied to.

    Attributes:
        mode, method: which.
        found, records: records in which the mode was identified, records in all.
        bias_f, rms_f: mean and RMS of Δf/f (fractions); bias_zeta, rms_zeta: of Δζ/ζ.
        sigma_zeta: median σ_ζ/ζ; coverage_f, coverage_zeta: the share of the found
            records whose ±2σ interval holds the true f (ζ): the loop's own pole.
    """

    mode: str
    method: str
    found: int
    records: int
    bias_f: float
    rms_f: float
    bias_zeta: float
    rms_zeta: float
    sigma_zeta: float
    coverage_f: float
    coverage_zeta: float


def identification_stats(rows: Sequence[Row], method: str) -> list[IdentificationStats]:
    """Per design mode, the statistics of ``method`` over the ok rows it ran on (the truth
    of each record is its loop's pole, ``cl.MODE.f_hz`` and ``cl.MODE.zeta``)."""
    good = [r for r in ok_rows(rows) if r.get(f"id.{method}.found") is not None]
    out = []
    for c in design_modes(good):
        errs = []
        for r in good:
            f, z = _num(r.get(f"cl.{c}.f_hz")), _num(r.get(f"cl.{c}.zeta"))
            fi, zi = _num(r.get(f"id.{method}.{c}.f_hz")), _num(r.get(f"id.{method}.{c}.zeta"))
            sf = _num(r.get(f"id.{method}.{c}.f_std_hz"))
            sz = _num(r.get(f"id.{method}.{c}.zeta_std"))
            if not (math.isfinite(fi) and math.isfinite(f) and f > 0 and z > 0):
                continue
            errs.append((fi / f - 1, zi / z - 1, sz / z, float(abs(fi - f) <= 2 * sf),
                         float(abs(zi - z) <= 2 * sz)))
        a = np.asarray(errs, dtype=float).reshape(-1, 5)
        n = a.shape[0]

        def stat(col: int, kind: str, arr: np.ndarray = a, count: int = n) -> float:
            if not count:
                return math.nan
            v = arr[:, col]
            if kind == "mean":
                return float(v.mean())
            if kind == "rms":
                return float(np.sqrt((v**2).mean()))
            return float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan

        out.append(IdentificationStats(c, method, n, len(good), stat(0, "mean"), stat(0, "rms"),
                                       stat(1, "mean"), stat(1, "rms"), stat(2, "median"),
                                       stat(3, "mean"), stat(4, "mean")))
    return out


@dataclasses.dataclass(frozen=True)
class StableRange:
    """Where along ``axis`` the loop is stable, for one value of the other axes.

    Attributes:
        group: the other axes' values (name → value); axis: the swept axis.
        lo, hi: the ends of the stable run of grid points that holds the nominal value (NaN:
            unstable at the nominal value); below, above: the nearest unstable grid points
            outside it (NaN: none on the grid).
        points: the grid points and whether each is stable.
    """

    group: dict[str, Any]
    axis: str
    lo: float
    hi: float
    below: float
    above: float
    points: tuple[tuple[float, bool], ...]

    def describe(self) -> str:
        """One line, e.g. ``zeta_s = 0.008: stable for speed_ratio 0.9 … 1.05 (unstable at
        0.8875 and 1.0625)``."""
        what = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in self.group.items()) or "all cases"
        if not math.isfinite(self.lo):
            return f"{what}: unstable at the nominal {self.axis}"
        ends = [f"{x:g}" for x in (self.below, self.above) if math.isfinite(x)]
        beyond = f" (unstable at {' and '.join(ends)})" if ends else \
            " (stable on the whole grid)"
        return f"{what}: stable for {self.axis} {self.lo:g} … {self.hi:g}{beyond}"


def _groups(rows: Sequence[Row], axes: Sequence[str]) -> dict[tuple[Any, ...], list[Row]]:
    out: dict[tuple[Any, ...], list[Row]] = {}
    for r in rows:
        out.setdefault(tuple(_key(r.get(a)) for a in axes), []).append(r)
    return out


def _key(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def stable_ranges(rows: Sequence[Row], axis: str, group_axes: Sequence[str],
                  nominal: float = 1.0) -> list[StableRange]:
    """Per combination of ``group_axes``: the run of stable grid points along ``axis``
    around ``nominal`` (rows with a ``stable`` column; a grid point is stable when every
    case at it is)."""
    good = [r for r in ok_rows(rows) if r.get("stable") is not None]
    out = []
    for key, members in _groups(good, group_axes).items():
        at: dict[float, bool] = {}
        for r in members:
            x = _num(r.get(axis))
            at[x] = at.get(x, True) and bool(r["stable"])
        xs = sorted(at)
        pts = tuple((x, at[x]) for x in xs)
        i0 = int(np.argmin([abs(x - nominal) for x in xs]))
        nan = math.nan
        if not at[xs[i0]]:
            out.append(StableRange(dict(zip(group_axes, key, strict=True)), axis, nan, nan,
                                   nan, nan, pts))
            continue
        lo = hi = i0
        while lo > 0 and at[xs[lo - 1]]:
            lo -= 1
        while hi < len(xs) - 1 and at[xs[hi + 1]]:
            hi += 1
        out.append(StableRange(dict(zip(group_axes, key, strict=True)), axis, xs[lo], xs[hi],
                               xs[lo - 1] if lo > 0 else nan,
                               xs[hi + 1] if hi < len(xs) - 1 else nan, pts))
    return out


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Columns of a table along one axis, one curve per combination of the other axes
    (median over the rest: seeds).

    Attributes:
        axis: the swept axis; x: its values (sorted).
        curves: per group label, per column, the (len(x),) medians (NaN where no row).
    """

    axis: str
    x: tuple[float, ...]
    curves: dict[str, dict[str, tuple[float, ...]]]


def sweep(rows: Sequence[Row], axis: str, group_axes: Sequence[str],
          columns: Sequence[str]) -> Sweep:
    """The medians of ``columns`` at each value of ``axis``, per group (ok rows only)."""
    good = ok_rows(rows)
    xs = sorted({_num(r.get(axis)) for r in good})
    curves: dict[str, dict[str, tuple[float, ...]]] = {}
    for key, members in _groups(good, group_axes).items():
        label = ", ".join(f"{a} = {_fmt(v)}" for a, v in zip(group_axes, key, strict=True))
        cols = {}
        for c in columns:
            vals = []
            for x in xs:
                v = [_num(r.get(c)) for r in members if _num(r.get(axis)) == x]
                fin = [u for u in v if math.isfinite(u)]
                vals.append(float(np.median(fin)) if fin else math.nan)
            cols[c] = tuple(vals)
        curves[label or "all cases"] = cols
    return Sweep(axis, tuple(xs), curves)


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


@dataclasses.dataclass(frozen=True)
class FaultEffect:
    """What one ``faults`` value did, over the seeds that ran it (medians).

    Attributes:
        faults: the case parameter (``none``: the unfaulted loop); onset_s: its first onset.
        seeds: cases with this value (``ok``).
        rms, after, predicted: node RMS of ``quantity`` over the run, from the onset on, and
            the unfaulted loop's prediction over the run.
        ratio: ``after`` over the RMS of the unfaulted case of the same seed over its run
            (a stationary loop: any stretch of it; NaN without ``none`` cases).
        trips: cases whose stability monitor tripped; clamps: median clamp count.
    """

    faults: str
    onset_s: float
    seeds: int
    rms: float
    after: float
    predicted: float
    ratio: float
    trips: int
    clamps: float


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else math.nan


def fault_effects(rows: Sequence[Row], quantity: str = "F3") -> list[FaultEffect]:
    """Per ``faults`` value (in the table's order) the medians of :class:`FaultEffect` over
    its seeds."""
    good = [r for r in ok_rows(rows) if "faults" in r and f"rms.{quantity}" in r]
    values = list(dict.fromkeys(str(r["faults"]) for r in good))
    clean = {r.get("seed"): r for r in good if r["faults"] == "none"}
    out = []
    for v in values:
        sel = [r for r in good if r["faults"] == v]
        onset = _median([_num(r.get("fault_onset_s")) for r in sel])
        after = [_num(r.get(f"fault_rms.{quantity}")) for r in sel]
        ref = [_num((clean.get(r.get("seed")) or {}).get(f"rms.{quantity}")) for r in sel]
        ratios = [a / b for a, b in zip(after, ref, strict=True) if b > 0]
        out.append(FaultEffect(
            v, onset, len(sel), _median([_num(r[f"rms.{quantity}"]) for r in sel]),
            _median(after), _median([_num(r.get(f"pred_rms.{quantity}")) for r in sel]),
            _median(ratios), sum(r.get("monitor_trip_step") is not None for r in sel),
            _median([_num(r.get("clamp_count")) for r in sel])))
    return out


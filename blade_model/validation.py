"""Reproduction of the paper's validation tables (Table 2 now; Tables 3-4 with the ATR).

The paper's numbers ship with the package (``data/paper_tables.json``, a verbatim copy of the
tables extracted from the paper) so that ``blade validate`` runs anywhere.
"""

from __future__ import annotations

import dataclasses
import json
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

from .blade import Blade, load_blade
from .fe import discretize
from .linear import linearize
from .modal import Modes, compute_modes
from .steady import solve_steady

# Table 2 cases: (key in the paper's table, label, ω3 (rad/s), v2 (m/s))
TABLE2_CASES = (
    ("cantilever_omega0_v0", "cantilever, omega = 0, v = 0", 0.0, 0.0),
    ("rotating_omega3.189_v0", "rotating, omega = 3.189 rad/s, v = 0", 3.189, 0.0),
    ("rotating_omega3.189_v51.03", "rotating with offset, omega = 3.189, v = 51.03 m/s",
     3.189, 51.03),
)
_MODE_CLASS = {"bending": "bf", "torsion": "tors"}


@cache
def paper_tables() -> dict[str, Any]:
    """The paper's tables (Tables 1-4 and related figures) as a dictionary."""
    text = (resources.files("blade_model") / "data" / "paper_tables.json").read_text()
    data: dict[str, Any] = json.loads(text)
    return data


def mode_label(table_name: str) -> str:
    """Map a Table 2 row name ('bending2', 'torsion1') to our class label ('bf2', 'tors1')."""
    for word, cls in _MODE_CLASS.items():
        if table_name.startswith(word):
            return cls + table_name.removeprefix(word)
    msg = f"unknown Table 2 mode name {table_name!r}"
    raise ValueError(msg)


@dataclasses.dataclass(frozen=True)
class Table2Row:
    """One Table 2 frequency: the paper's values next to ours (rad/s)."""

    case: str
    mode: str
    paper_present: float
    paper_exact: float
    ours: float
    ours_converged: float
    converged_elements: int

    @property
    def diff_present_pct(self) -> float:
        """Difference of ours from the paper's 'present' value (%)."""
        return 100.0 * (self.ours - self.paper_present) / self.paper_present

    @property
    def diff_exact_pct(self) -> float:
        """Difference of our converged value from the paper's exact one (%)."""
        return 100.0 * (self.ours_converged - self.paper_exact) / self.paper_exact


def blade_modes(blade: Blade, elements: int, omega3: float, v2: float,
                count: int = 12) -> Modes:
    """Modes of ``blade`` at rotor speed ω3 about b3 and root velocity v2 along b2."""
    disc = discretize(blade, elements)
    motion = blade.motion.replace(np.array([0.0, 0.0, omega3]), np.array([0.0, v2, 0.0]))
    return compute_modes(linearize(solve_steady(disc, motion)), count)


def table2(elements: int = 10, converged_elements: int = 160) -> list[Table2Row]:
    """Table 2 reproduced with the packaged ``table1`` blade."""
    blade = load_blade("table1")
    t2 = paper_tables()["table2_frequencies_rad_s"]
    rows = []
    for key, label, om, v in TABLE2_CASES:
        coarse = blade_modes(blade, elements, om, v)
        fine = blade_modes(blade, converged_elements, om, v)
        for name, (present, exact, _pct) in t2[key].items():
            cls = mode_label(name)
            rows.append(Table2Row(
                label, name, present, exact,
                float(coarse.frequency_rad_s[coarse.index_of(cls)]),
                float(fine.frequency_rad_s[fine.index_of(cls)]), converged_elements,
            ))
    return rows


@dataclasses.dataclass(frozen=True)
class Table3Row:
    """One Table 3 frequency (rad/s) at 0 or 72 rad/s: the paper's and ours."""

    omega: float
    index: int
    paper_class: str
    paper: float
    ours_same_class: float
    ours_class_at_index: str
    ours_at_index: float

    @property
    def diff_pct(self) -> float:
        """Difference for the same mode class."""
        return 100.0 * (self.ours_same_class - self.paper) / self.paper


def table3(blade: Blade | None = None) -> list[Table3Row]:
    """Table 3 with the ATR-equivalent blade (12 elements), at 0 and 72 rad/s."""
    atr = load_blade("atr") if blade is None else blade
    t3 = paper_tables()["table3_atr_frequencies"]
    rows = []
    for omega, col in ((0.0, "omega0"), (72.0, "omega72")):
        modes = blade_modes(atr, 12, omega, 0.0, count=16)
        f = dict(zip(modes.classes, modes.frequency_rad_s, strict=True))
        for i, (cls, _hz, w) in enumerate(t3[col]):
            rows.append(Table3Row(omega, i + 1, cls, w, float(f.get(cls, np.nan)),
                                  modes.classes[i], float(modes.frequency_rad_s[i])))
    return rows


def table4_paper() -> dict[str, float]:
    """The paper's Table 4: closed-loop damping ratio per mode class."""
    rows = paper_tables()["table4_closed_loop_damping_ratio"]["modes"]
    return {str(cls): float(z) for cls, z in rows}

"""Argument helpers shared by the `blade` subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

#: Exit code of a command that refuses an unstable closed loop (`blade design`, `blade loop`).
EXIT_UNSTABLE = 3
#: Exit code of `blade loop` when the run lost control (its verdict is DEGRADED).
EXIT_DEGRADED = 5


class Subcommands(Protocol):
    """What a subcommand module's ``register`` gets: ``add_parser`` of the `blade` parser's
    subcommands (argparse's own type for it is private)."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """Add subcommand ``name``; returns its parser."""
        ...


def vector3(text: str) -> NDArray[np.float64]:
    """Parse 'X,Y,Z' into a 3-vector (argparse type)."""
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        msg = f"expected three comma-separated numbers like 0,0,72, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if len(values) != 3 or not all(np.isfinite(values)):
        msg = f"expected three finite comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return np.array(values)


def bounded_float(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                  hi_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number within [lo, hi] (open ends where asked)."""
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    low = "-inf" if lo is None else f"{lo:g}"
    high = "inf" if hi is None else f"{hi:g}"
    span = f"{left}{low}, {high}{right}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        ok = np.isfinite(value)
        if lo is not None:
            ok = ok and (value > lo if lo_open else value >= lo)
        if hi is not None:
            ok = ok and (value < hi if hi_open else value <= hi)
        if not ok:
            msg = f"expected a number in {span}, got {text!r}"
            raise argparse.ArgumentTypeError(msg)
        return value

    return parse


POSITIVE = bounded_float(0.0, lo_open=True)  # e.g. durations, rates, standard deviations
NONNEGATIVE = bounded_float(0.0)  # e.g. a noise std that may be 0 (none)
UNIT = bounded_float(0.0, 1.0)  # e.g. the spectral radius rho_inf
DAMPING_RATIO = bounded_float(0.0, 1.0, hi_open=True)  # structural damping ratio in [0, 1)


def integer_at_least(lo: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``lo``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = lo - 1
        if value < lo:
            msg = f"expected an integer >= {lo}, got {text!r}"
            raise argparse.ArgumentTypeError(msg)
        return value

    return parse


nonneg_int = integer_at_least(0)
positive_int = integer_at_least(1)


def print_json(data: Any) -> None:
    """Write ``data`` as strict JSON to stdout: numpy arrays and scalars converted, and
    non-finite numbers (NaN, ±inf, e.g. a latency that was not measured) written as null
    (`blade_model.jsonsafe.strict`)."""
    from blade_model.jsonsafe import strict

    json.dump(strict(data), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def error(message: str, code: int = 2) -> int:
    """Print ``blade: error: message`` to stderr and return the exit code."""
    print(f"blade: error: {message}", file=sys.stderr)
    return code

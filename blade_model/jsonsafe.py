"""Strict JSON values: what every JSON file and output of the project is written from.

``json`` writes NaN and ±inf as the bare words ``NaN`` / ``Infinity``, which are not JSON
(strict readers, jq and browsers reject the file). `strict` turns numpy arrays and scalars
into plain Python and every non-finite float into ``None``; write with ``allow_nan=False``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["strict"]


def strict(obj: Any) -> Any:
    """``obj`` with numpy values converted and non-finite floats as ``None`` (recursively
    through dicts, lists and tuples; other values unchanged)."""
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        return strict(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj

"""Exceptions of blade_analysis (one root; subclasses the built-in ValueError)."""

from __future__ import annotations

__all__ = ["AnalysisError"]


class AnalysisError(ValueError):
    """A recording or data set cannot be analysed (names the file/topic and the cause)."""

"""Offline analysis of recorded runs: modal identification, predictions, figures, report.

Reads recordings (MCAP) or direct-call loop results, identifies modal frequencies and damping
ratios input–output (PO-MOESP/CVA, with the recorded disturbance w as the input) and
output-only (SSI-COV), labels the identified modes by MAC against the design's mode shapes at
the sensors, compares them with the predictions of the design and writes a report directory.

Time series everywhere in this package: arrays of shape (n_samples, n_channels), sample k at
t = k·dt (the project-wide convention, see the README).
"""

from __future__ import annotations

from .errors import AnalysisError

__all__ = ["AnalysisError"]

"""Studies: grids of designs, seeds, rotor speeds, damping and delays run as Dask tasks.

``blade study SPEC.yaml|PRESET -o DIR`` (:mod:`blade_cli.study_commands`): a spec
(:mod:`.spec`) expands into cases; each distinct design is computed once and shared
(:func:`.task.compute_design`), each case is a task (:func:`.task.run_case`) on a
``distributed`` cluster (:mod:`.runner`); the rows go to ``DIR/results.parquet``
(:mod:`.store`, resumable) and ``blade study report DIR`` draws the figures (:mod:`.report`).
"""

from __future__ import annotations

from .errors import SpecError, StudyError

__all__ = ["SpecError", "StudyError"]

"""Errors of the study engine."""

from __future__ import annotations

from blade_model.errors import BladeError

__all__ = ["SpecError", "StudyError"]


class StudyError(BladeError, ValueError):
    """A study cannot run (its output folder holds another study, the scheduler is
    unreachable, ...): one line saying what and where."""


class SpecError(StudyError):
    """A bad study spec: the message names the file and the key (``spec.yaml: key
    'axes.seed[2]': expected an integer, got 'a'``)."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: key '{key}': {problem}" if key else f"{source}: {problem}")

"""Exceptions of the physics core. Each subclasses a built-in so callers can catch either."""

from __future__ import annotations


class BladeError(Exception):
    """Root of every error the core raises."""


class BladeFileError(BladeError, ValueError):
    """A blade file (or blade dictionary) is missing a key or holds an invalid value.

    The message names the file, the key path (e.g. ``section.stiffness.EI2``) and what was
    expected.
    """

    def __init__(self, source: str, key: str, expected: str) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        super().__init__(f"{source}: key '{key}': {expected}")


class ConvergenceError(BladeError, RuntimeError):
    """Newton-Raphson did not converge (reported with iterations and the residual reached)."""

    def __init__(self, message: str, iterations: int, residual: float) -> None:
        self.iterations = iterations
        self.residual = residual
        super().__init__(f"{message} (after {iterations} iterations, residual {residual:.3e})")

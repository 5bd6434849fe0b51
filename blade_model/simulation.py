"""Offline time simulation of the nonlinear blade (Eq. 15): step a
:class:`blade_model.nonlinear.NonlinearStepper` and record a :class:`Trajectory`.

Time series convention (README): arrays of shape (n_samples, n_channels), sample k at
t = k·dt.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from .nonlinear import NonlinearStepper

FloatArray = NDArray[np.float64]

__all__ = ["InputFn", "Trajectory", "simulate"]


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated run, samples k = 0..n at t = t0 + k·dt.

    Attributes:
        t: (n+1,) times (s).
        x: (n+1, 12N) unknowns (nonlinear) or states (linear plant).
        energy: (n+1,) kinetic + strain energy (J) (of the deviation from the steady state
            for the linear plant).
        iterations: (n,) Newton iterations per step (zeros for the linear plant).
        factorizations: total Newton-matrix factorizations.
        wall_time_s: wall-clock time of the stepping loop.
    """

    t: FloatArray
    x: FloatArray
    energy: FloatArray
    iterations: NDArray[np.int64]
    factorizations: int
    wall_time_s: float


InputFn = Callable[[int, float], tuple[FloatArray | None, FloatArray | None]]


def simulate(stepper: NonlinearStepper, steps: int, inputs: InputFn | None = None, *,
             record_every: int = 1, progress: Callable[[int, int, float], None] | None = None,
             energy_reference: FloatArray | None = None) -> Trajectory:
    """Step ``stepper`` ``steps`` times; ``inputs(k, t) -> (ua_dot, w)`` for step k.

    Args:
        stepper: the nonlinear blade's stepper.
        steps: number of steps.
        inputs: per-step ZOH inputs (default none).
        record_every: keep every k-th sample (the last one always).
        progress: called as ``progress(k, steps, wall_seconds)`` after each step.
        energy_reference: nodal values the energy is measured from (default absolute).
    """
    ts = [stepper.t]
    xs = [stepper.x.copy()]
    es = [stepper.energy(energy_reference)]
    iters = np.zeros(steps, dtype=np.int64)
    facts = 0
    start = time.perf_counter()
    for k in range(steps):
        ua_dot, w = (None, None) if inputs is None else inputs(k, stepper.t)
        rep = stepper.step(ua_dot, w)
        iters[k] = rep.iterations
        facts += rep.factorizations
        if (k + 1) % record_every == 0 or k + 1 == steps:
            ts.append(stepper.t)
            xs.append(stepper.x.copy())
            es.append(stepper.energy(energy_reference))
        if progress is not None:
            progress(k + 1, steps, time.perf_counter() - start)
    wall = time.perf_counter() - start
    return Trajectory(np.asarray(ts), np.asarray(xs), np.asarray(es), iters, facts, wall)


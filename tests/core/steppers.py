"""Test helpers shared by the nonlinear-stepper tests."""

from __future__ import annotations

from blade_model.damping import StructuralDamping, tune
from blade_model.discrete import LinearStepper, linear_stepper
from blade_model.fe import Discretization
from blade_model.linear import LinearModel
from blade_model.nonlinear import LinearCorrection, NonlinearStepper
from blade_model.steady import SteadyState


def twin_steppers(disc: Discretization, ss: SteadyState, lin: LinearModel, model: str,
                  dt: float) -> tuple[LinearStepper, NonlinearStepper]:
    """The exact ZOH linear stepper and the nonlinear one with the same damping: ``modal``
    (the pole correction with ζs = 0.008 on every mode) or Kelvin-Voigt tuned to 0.008 on
    modes 1 and 4."""
    if model == "modal":
        damping, corr = StructuralDamping(), LinearCorrection.pole_correction(lin, 0.008)
    else:
        damping, corr = tune(lin, 0.008, (0, 3)), None
    lp, _ = linear_stepper(lin, dt, damping=damping, correction=corr)
    return lp, NonlinearStepper(disc, ss.motion, dt, initial=ss, damping=damping,
                                correction=corr)

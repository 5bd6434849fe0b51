"""The discrete linear plant: exact zero-order-hold discretization of Eq. (19) or Eq. (20).

:func:`zoh` gives ``Ad = exp(A Δt)`` and ``Bd = ∫₀^Δt exp(A τ) dτ B`` of ``ẋ = A x + B u``;
:class:`DiscreteStateSpace` holds them with the output matrix C, and
:class:`LinearStepper` steps them with inputs held over each Δt, like
:class:`blade_model.nonlinear.NonlinearStepper` steps the nonlinear Eq. (15).

Use from the sim loop (one control period Δt): ``stepper, system = linear_stepper(lin, dt,
damping=...)`` (Eq. 19, exact ZOH), or ``LinearStepper(DiscreteStateSpace.of(modal.system,
dt))`` for the modal form (Eq. 20); per period
``stepper.step(np.concatenate([ua_dot, w.ravel()]))``.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .damping import NONE, StructuralDamping, damped_linear_model
from .linear import LinearModel, StateSpace

FloatArray = NDArray[np.float64]

__all__ = [
    "DiscreteStateSpace",
    "LinearStepper",
    "ResidualCorrection",
    "foh",
    "linear_stepper",
    "zoh",
]


def zoh(a: FloatArray, b: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretization: ``exp(A dt)`` and ``∫₀^dt exp(A t) dt B``.

    ``expm([[A, B], [0, 0]] Δt) = [[Ad, Bd], [0, I]]`` (scipy.linalg.expm, scaling and
    squaring). For the modal form (Eq. 20) the 2×2 blocks make this cheap; for the full
    Eq. (19) the stiff extension/shear modes make ‖A Δt‖ large, which expm handles by more
    squarings (accuracy checked against the eigen-decomposition in the tests).
    """
    # scipy.signal.cont2discrete(method="zoh") is this same expm, bit-identical, not faster
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    e = sla.expm(aug)
    return e[:n, :n], e[:n, n:]


def foh(a: FloatArray, b: FloatArray, dt: float
        ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact first-order-hold discretization: for ``ẋ = a x + b u`` with u linear over the
    step from u₀ to u₁, ``x₁ = Φ x₀ + Γ₀ u₀ + Γ₁ (u₁ − u₀)``; returns (Φ, Γ₀, Γ₁).

    ``expm([[a, b, 0], [0, 0, I/Δt], [0, 0, 0]] Δt) = [[Φ, Γ₀, Γ₁], [0, I, I], [0, 0, I]]``.
    """
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n] = a * dt
    aug[:n, n:n + m] = b * dt
    aug[n:n + m, n + m:] = np.eye(m)
    e = sla.expm(aug)
    return e[:n, :n], e[:n, n:n + m], e[:n, n + m:]


@dataclasses.dataclass(frozen=True)
class DiscreteStateSpace:
    """``s_{k+1} = Ad s_k + Bd u_k``, ``y_k = C s_k``: exact ZOH of a continuous system."""

    Ad: FloatArray
    Bd: FloatArray
    C: FloatArray
    dt: float

    @classmethod
    def of(cls, system: StateSpace, dt: float) -> DiscreteStateSpace:
        """The exact ZOH discretization (:func:`zoh`) of ``ẋ = A x + B u``, ``y = C x``
        (Eq. 19 or Eq. 20) at sample time ``dt`` (s)."""
        ad, bd = zoh(system.A, system.B, dt)
        return cls(ad, bd, system.C, float(dt))


class ResidualCorrection(Protocol):
    """A constant linear term ``−G (x − x_ref)`` of the residual of Eq. (15), such as
    :class:`blade_model.nonlinear.LinearCorrection`; only G enters the linear model."""

    @property
    def gain(self) -> FloatArray:
        """G (12N, 12N)."""
        ...


class LinearStepper:
    """A discrete linear plant stepped like :class:`blade_model.nonlinear.NonlinearStepper`
    (ZOH inputs).

    For the Eq. (19) system of :func:`linear_stepper` the state is ``[X̂; ua]``
    (perturbation about the steady state) and the input ``[u̇a; w (6N, element-major)]``
    (+ 6 dead tip-load perturbation channels when requested).
    """

    def __init__(self, discrete: DiscreteStateSpace, s0: FloatArray | None = None) -> None:
        self.system = discrete
        self.s = np.zeros(discrete.Ad.shape[0]) if s0 is None else np.array(s0, dtype=float)
        self.k = 0

    @property
    def dt(self) -> float:
        """Sample time (s)."""
        return self.system.dt

    @property
    def t(self) -> float:
        """Time of the current state (s)."""
        return self.k * self.system.dt

    def step(self, u: FloatArray) -> FloatArray:
        """Advance one Δt with input u held; returns the new state."""
        self.s = self.system.Ad @ self.s + self.system.Bd @ u
        self.k += 1
        return self.s

    def output(self) -> FloatArray:
        """The output y = C s of the current state."""
        out: FloatArray = self.system.C @ self.s
        return out


def linear_stepper(lin: LinearModel, dt: float, *, damping: StructuralDamping = NONE,
                   tip_load_inputs: bool = False, correction: ResidualCorrection | None = None
                   ) -> tuple[LinearStepper, StateSpace]:
    """The exact ZOH plant of the (damped) Eq. (19) model about ``lin.steady``.

    Args:
        lin: linearization (:func:`blade_model.linear.linearize`).
        dt: sample time (s).
        damping: structural damping (only J_Ẋ changes, :func:`damping.damped_linear_model`).
        tip_load_inputs: append 6 inputs: a dead tip force/moment perturbation (b frame),
            entering as ``δ(F̂ᴺ, M̂ᴺ) = Cᴺ δ(P_b, Q_b)`` through ∂f/∂(tip values).
        correction: the nonlinear stepper's constant linear term
            (:class:`blade_model.nonlinear.LinearCorrection`), linearized the same way
            (``J_X → J_X − G``).

    Returns:
        The stepper and the continuous system it discretizes.
    """
    lin_d = damped_linear_model(lin, damping)
    system = lin_d.state_space()
    if correction is not None:
        a = system.A.copy()
        a[: lin.n_x, : lin.n_x] += sla.solve(lin_d.JXdot.toarray(), correction.gain)
        system = StateSpace(a, system.B, system.C)
    if tip_load_inputs:
        ss = lin.steady
        c_tip = ss.reference_line().rotation[-1]
        rot = np.zeros((6, 6))
        rot[0:3, 0:3] = c_tip
        rot[3:6, 3:6] = c_tip
        jac = ss.jacobians()
        b_tip = -sla.solve(lin_d.JXdot.toarray(), jac.tip @ rot)
        extra = np.zeros((system.n_states, 6))
        extra[: lin.n_x] = b_tip
        system = StateSpace(system.A, np.hstack([system.B, extra]), system.C)
    return LinearStepper(DiscreteStateSpace.of(system, dt)), system

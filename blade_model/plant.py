"""The actuated, sensed linear blade model at an operating point (Eqs. 17-19).

Bundles what control design, controllability analysis and the simulator need: the blade's
discretization with its actuation matrices, the steady state, the Eq. (19) linearization with
the sensor matrices, and the full set of modes (dense, with left eigenvectors).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .actuators import ActuatorLayout, SensorSpec, sensor_matrices
from .blade import Blade
from .errors import BladeFileError
from .fe import Discretization, discretize
from .linear import LinearModel, linearize
from .modal import ModalModel, Modes, compute_modes, modal_reduction
from .steady import SteadyState, solve_steady

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class Plant:
    """An actuated blade linearized about its steady state.

    Attributes:
        blade: the blade (with ``actuators`` and ``sensors``).
        disc: its discretization (actuation matrices included).
        steady: the steady state (ua = 0) at ``omega``.
        linear: the Eq. (19) linearization with sensor matrices SM, SA.
        modes: every mode of the 12 N X̂ states (uncorrected), sorted by frequency.
    """

    blade: Blade
    disc: Discretization
    steady: SteadyState
    linear: LinearModel
    modes: Modes

    @property
    def layout(self) -> ActuatorLayout:
        """The blade's actuator layout."""
        assert self.blade.actuators is not None
        return self.blade.actuators

    @property
    def sensors(self) -> SensorSpec:
        """The blade's sensors."""
        assert self.blade.sensors is not None
        return self.blade.sensors

    @property
    def omega(self) -> FloatArray:
        """Root angular velocity of the steady state, b frame (rad/s)."""
        return self.steady.motion.angular_velocity

    def modal_model(self, n_modes: int | None = None, *,
                    structural_damping: float = 0.0) -> ModalModel:
        """Real modal form (Eq. 20) with pole correction and ζs, first ``n_modes`` modes."""
        kept = self.modes if n_modes is None else self.modes.subset(slice(0, n_modes))
        return modal_reduction(self.linear, kept, structural_damping=structural_damping)


def build_plant(blade: Blade, omega: FloatArray | None = None,
                elements: int | None = None) -> Plant:
    """Linearize an actuated blade about its steady state at rotor speed ``omega``.

    Raises:
        BladeFileError: the blade has no ``actuators``/``sensors`` section.
    """
    if blade.actuators is None or blade.sensors is None:
        raise BladeFileError(blade.source, "actuators", "control design needs 'actuators' "
                             "and 'sensors' in the blade file (see the packaged 'atr')")
    n = blade.elements if elements is None else elements
    disc = discretize(blade, n, blade.actuators.actuation_matrices(n))
    motion = blade.motion.replace(None if omega is None else np.asarray(omega, dtype=float))
    steady = solve_steady(disc, motion)
    sm, sa = sensor_matrices(disc, blade.actuators, blade.sensors)
    lin = linearize(steady, sm, sa)
    return Plant(blade, disc, steady, lin, compute_modes(lin))

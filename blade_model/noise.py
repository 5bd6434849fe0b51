"""The white-noise inputs of a simulated loop run: disturbance, command and sensor noise
(standard deviations per sample), as the simulated plants draw them
(:mod:`blade_model.simplant`) and the sampled-loop analysis assumes them
(:mod:`blade_model.sampled_loop`)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .names import DIRECTIONS

if TYPE_CHECKING:
    from .control import Design

__all__ = ["NoiseSpec"]


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """White-noise inputs of the simulated plant (standard deviations per sample).

    Attributes:
        disturbance_std: w on the selected element components (N or N m per sample).
        disturbance_bandwidth_hz: None: w is white per sample (independent every period);
            a number: w is white noise through a first-order low-pass of that corner
            frequency (a Dryden-like load spectrum), exactly discretized, stationary std
            ``disturbance_std``.
        elements: 1-based element numbers that receive w (None: all).
        directions: indices into (f1, f2, f3, m1, m2, m3) that receive w.
        command_std: noise added to the applied voltage rate (V/s per channel).
        sensor_std: noise added to each sensor voltage (V).
    """

    disturbance_std: float = 1.0
    disturbance_bandwidth_hz: float | None = None
    elements: tuple[int, ...] | None = None
    directions: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    command_std: float = 100.0
    sensor_std: float = 1.0e-3

    def mask(self, n_elements: int) -> NDArray[np.bool_]:
        """(N, 6) where w is applied."""
        mask = np.zeros((n_elements, 6), dtype=bool)
        rows = range(n_elements) if self.elements is None else [e - 1 for e in self.elements]
        for e in rows:
            if not 0 <= e < n_elements:
                msg = f"disturbance element {e + 1} outside 1..{n_elements}"
                raise ValueError(msg)
            for d in self.directions:
                if not 0 <= d < 6:
                    msg = f"disturbance direction {d} outside 0..5 ({', '.join(DIRECTIONS)})"
                    raise ValueError(msg)
                mask[e, d] = True
        return mask

    @classmethod
    def from_design(cls, des: Design, sensor_std: float) -> NoiseSpec:
        """The noise the design assumed (disturbance on every element and direction)."""
        return cls(des.params.disturbance_std, None, None, (0, 1, 2, 3, 4, 5),
                   des.params.command_noise_std, sensor_std)

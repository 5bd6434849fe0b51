"""Embedded strain actuators and strain sensors (paper Section 2.2.1, Eqs. 17-18).

Actuation (Eq. 17): element n's generalized actuation strains are ``(γa, κa)ⁿ = AMⁿ ua``.
The blade carries ``stations`` actuator stations along the span, each spanning
``elements_per_station`` elements and holding 4 AFCs; input channel ``4 s + j`` is AFC j of
station s (j = 0 upper-front, 1 upper-aft, 2 lower-front, 3 lower-aft; alternating ±45°).

Channel-to-strain map (per station, v = ua / V_max ∈ [−1, 1]⁴)::

    γ1 = γ1,max (+v0 + v1 + v2 + v3) / 4      extension: every AFC
    κ1 = κ1,max (+v0 − v1 − v2 + v3) / 4      twist: the ±45° orientations alternate
    κ2 = κ2,max (+v0 + v1 − v2 − v3) / 4      flap bending: upper against lower
    κ3 = κ3,max (+v0 − v1 + v2 − v3) / 4      chord bending: front against aft

i.e. ``ε = D H v / 4`` with the orthogonal 4×4 Hadamard pattern H. Commanding the maximum
voltage in one pattern (v = row k of H) gives exactly that strain's maximum and no other.

Sensing (Eq. 18): one self-sensing channel per AFC reads the station's mean total strain
(mechanical + actuation) projected on its own pattern, ``us = G Hᵀ D⁻¹ ε̄ / 4``, so an AFC
alone at full voltage reads G/4 on its own channel. The mechanical part is ``SM X̂``, the
actuation feed-through ``SA ua``. Sensors are piezoelectric and AC-coupled: ``us`` is the
perturbation about the steady state (the linear model's output), in volts.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .sensorchain import NO_FILTER, AntiAliasFilter, parse_filter

if TYPE_CHECKING:
    from .fe import Discretization

FloatArray = NDArray[np.float64]

# Hadamard pattern: rows (γ1, κ1, κ2, κ3), columns AFC j = upper-front, upper-aft,
# lower-front, lower-aft.
PATTERN = np.array([[1.0, 1.0, 1.0, 1.0],
                    [1.0, -1.0, -1.0, 1.0],
                    [1.0, 1.0, -1.0, -1.0],
                    [1.0, -1.0, 1.0, -1.0]])
STRAIN_ROWS = (0, 3, 4, 5)  # positions of γ1, κ1, κ2, κ3 in the 6-vector (γ, κ)
STRAIN_KEYS = ("gamma1", "kappa1", "kappa2", "kappa3")
#: The keys of a blade file's ``actuators:`` and ``sensors:`` mappings.
ACTUATOR_KEYS = ("stations", "elements_per_station", "afcs_per_station", "max_voltage",
                 "max_strain")
SENSOR_KEYS = ("gain", "noise_std", "anti_alias")
AFC_NAMES = ("upper-front", "upper-aft", "lower-front", "lower-aft")


@dataclasses.dataclass(frozen=True)
class ActuatorLayout:
    """Actuator stations along the span (from a blade file's ``actuators:``)."""

    stations: int
    elements_per_station: int
    max_voltage: float
    max_strain: FloatArray  # (4,) γ1, κ1, κ2, κ3 at full voltage in their pattern
    afcs_per_station: int = 4

    @property
    def n_actuators(self) -> int:
        """Number of actuator channels (stations x AFCs per station)."""
        return self.stations * self.afcs_per_station

    def channel_names(self) -> list[str]:
        """Channel names ``s<station>:<AFC>``, station-major."""
        return [f"s{s + 1}:{AFC_NAMES[j]}" for s in range(self.stations) for j in range(4)]

    def station_of_elements(self, n_elements: int) -> NDArray[np.intp]:
        """(N,) station index of each element (−1: no actuator), for N elements.

        The stations cover the blade file's ``stations x elements_per_station`` elements
        from the root; a finer discretization must refine each element equally.
        """
        base = self.stations * self.elements_per_station
        if n_elements % base and base % n_elements:
            msg = (f"{n_elements} elements do not align with {self.stations} actuator stations "
                   f"of {self.elements_per_station} elements (use a multiple of {base})")
            raise ValueError(msg)
        s = np.arange(n_elements) * self.stations // n_elements
        return s.astype(np.intp)

    def actuation_matrices(self, n_elements: int) -> FloatArray:
        """(N, 6, n_act) AMⁿ of Eq. (17), generalized strain per volt."""
        am = np.zeros((n_elements, 6, self.n_actuators))
        block = np.zeros((6, 4))
        block[list(STRAIN_ROWS), :] = self.max_strain[:, None] * PATTERN / (4 * self.max_voltage)
        for n, s in enumerate(self.station_of_elements(n_elements)):
            am[n, :, 4 * s:4 * s + 4] = block
        return am


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    """Strain sensors co-located with the AFCs (from a blade file's ``sensors:``).

    Attributes:
        gain: V per unit normalized strain.
        noise_std: the ADC's noise (V), after the filter.
        anti_alias: the analog anti-aliasing filter in front of the sampler (None: none;
            :mod:`blade_model.sensorchain`).
    """

    gain: float
    noise_std: float
    anti_alias: AntiAliasFilter | None = None


def sensor_matrices(disc: Discretization, layout: ActuatorLayout,
                    sensors: SensorSpec) -> tuple[FloatArray, FloatArray]:
    """SM (n_s, 12N) on the unknowns X̂ and SA (n_s, n_act) feed-through (Eq. 18)."""
    n = disc.n_elements
    station = layout.station_of_elements(n)
    read = np.zeros((4, 6))  # normalized pattern projection of a 6-strain
    read[:, list(STRAIN_ROWS)] = sensors.gain * PATTERN.T / (4 * layout.max_strain[None, :])
    n_s = layout.n_actuators
    sm_nodal = np.zeros((n_s, n + 1, 12))  # on nodal values (F, M of nodes n, n+1)
    sa = np.zeros((n_s, layout.n_actuators))
    for s in range(layout.stations):
        elems = np.flatnonzero(station == s)
        rows = slice(4 * s, 4 * s + 4)
        for e in elems:
            # ε̄ⁿ = Cfⁿ (σ̂ⁿ + σ̂ⁿ⁺¹)/2 + AMⁿ ua, averaged over the station's elements
            g = read @ disc.flexibility[e] / (2 * len(elems))
            sm_nodal[rows, e, 0:6] += g
            sm_nodal[rows, e + 1, 0:6] += g
            sa[rows] += read @ disc.actuation[e] / len(elems)
    sm = np.zeros((n_s, disc.n_unknowns))
    mask = disc.index >= 0
    sm[:, disc.index[mask]] = sm_nodal[:, mask]
    return sm, sa


def parse_actuators(r: Any, data: Any) -> ActuatorLayout:
    """Validate an ``actuators:`` mapping (``r`` is the blade file reader)."""
    act = r.mapping(data, "actuators")
    r.known_keys(act, ACTUATOR_KEYS, "actuators")

    def count(key: str) -> int:
        v = r.require(act, key, f"actuators.{key}")
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise r.fail(f"actuators.{key}", f"expected a positive integer, got {v!r}")
        return int(v)

    afcs = act.get("afcs_per_station", 4)
    if afcs != 4:
        raise r.fail("actuators.afcs_per_station", f"only 4 AFCs per station are modelled, "
                     f"got {afcs!r}")
    vmax = r.number(r.require(act, "max_voltage", "actuators.max_voltage"),
                    "actuators.max_voltage", positive=True)
    strains = r.mapping(r.require(act, "max_strain", "actuators.max_strain"),
                        "actuators.max_strain")
    r.known_keys(strains, STRAIN_KEYS, "actuators.max_strain")
    eps = np.array([r.number(r.require(strains, k, f"actuators.max_strain.{k}"),
                             f"actuators.max_strain.{k}", positive=True) for k in STRAIN_KEYS])
    return ActuatorLayout(count("stations"), count("elements_per_station"), vmax, eps)


def parse_sensors(r: Any, data: Any) -> SensorSpec:
    """Validate a ``sensors:`` mapping."""
    sen = r.mapping(data, "sensors")
    r.known_keys(sen, SENSOR_KEYS, "sensors")
    gain = r.number(r.require(sen, "gain", "sensors.gain"), "sensors.gain", positive=True)
    noise = r.number(sen.get("noise_std", 0.0), "sensors.noise_std", nonneg=True)
    raw = sen.get("anti_alias", NO_FILTER)
    if not isinstance(raw, str):
        raise r.fail("sensors.anti_alias", f"expected 'none' or 'butterworth:ORDER:CORNER_HZ', "
                     f"got {raw!r}")
    try:
        filt = parse_filter(raw, "sensors.anti_alias")
    except ValueError as exc:
        raise r.fail("sensors.anti_alias", str(exc).split(": ", 1)[1]) from None
    return SensorSpec(gain, noise, filt)

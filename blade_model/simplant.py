"""The simulated plants of the loop: the full-order (or reduced) linear plant, exact ZOH, and
the full nonlinear intrinsic equations integrated by generalized-α — seeded noise, the
disturbance draw, the amplifiers' slew limit and the exact ua clamp.

Signals are perturbations about the steady state (``us`` from AC-coupled piezo sensors,
``F, M, V, Ω`` of the true state as the paper's Fig. 10 shows them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .control import DesignParameters, design_filter
from .discrete import zoh
from .fe import nodal_values
from .names import PLANT_KINDS
from .noise import NoiseSpec
from .plant import Plant
from .sampled_loop import plant_model
from .sensorchain import AntiAliasFilter

__all__ = ["SimulatedLinearPlant", "SimulatedNonlinearPlant", "SimulatedPlant",
           "simulated_plant"]

FloatArray = NDArray[np.float64]


class SimulatedPlant:
    """What both plants share: seeded noise, the disturbance draw and the exact ua clamp.

    Subclasses set ``_ua`` (property ``ua``) and implement ``_step(applied, w)``,
    ``_sensors()`` (noise-free us) and ``node_states()``.
    """

    def __init__(self, plant: Plant, dt: float, noise: NoiseSpec, seed: int,
                 observe_nodes: Sequence[int]) -> None:
        self.plant = plant
        self.dt = float(dt)
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.n_act = plant.layout.n_actuators
        self.n_el = plant.disc.n_elements
        self.k = 0
        self.v_max = plant.layout.max_voltage
        self.clamp_count = 0
        #: Slew limit of the actuators' amplifiers, |u̇a| (V/s), applied to every rate before
        #: the voltage clamp (inf: none); limited channel-steps are counted in ``slew_count``.
        self.rate_max = math.inf
        self.slew_count = 0
        self.mask = noise.mask(self.n_el)
        bw = noise.disturbance_bandwidth_hz
        self._w_pole = 0.0 if bw is None else float(np.exp(-2 * np.pi * bw * self.dt))
        self._w = np.zeros((self.n_el, 6))
        if bw is not None and noise.disturbance_std:  # start in the stationary distribution
            self._w[self.mask] = self.rng.normal(0.0, noise.disturbance_std,
                                                 int(self.mask.sum()))
        self.observe_nodes = tuple(observe_nodes)
        for n in self.observe_nodes:
            if not 1 <= n <= self.n_el + 1:
                msg = f"observed node {n} outside 1..{self.n_el + 1}"
                raise ValueError(msg)

    @property
    def ua(self) -> FloatArray:
        """(n_act,) actuator voltages now (V)."""
        raise NotImplementedError

    def _sensors(self) -> FloatArray:
        raise NotImplementedError

    def _step(self, applied: FloatArray, w: FloatArray) -> None:
        raise NotImplementedError

    def node_states(self) -> FloatArray:
        """(len(observe_nodes), 12) true (F, M, V, Ω) perturbation at the observed nodes."""
        raise NotImplementedError

    def measure(self) -> FloatArray:
        """Sensor voltages ``us_k`` (with sensor noise) of the current state."""
        us = self._sensors()
        if self.noise.sensor_std:
            us = us + self.rng.normal(0.0, self.noise.sensor_std, us.shape)
        return us

    def draw_disturbance(self) -> FloatArray:
        """The disturbance w_k (N, 6) for the coming period (zero outside the mask)."""
        std = self.noise.disturbance_std
        if not std:
            return np.zeros((self.n_el, 6))
        a = self._w_pole
        fresh = self.rng.normal(0.0, std, int(self.mask.sum()))
        self._w[self.mask] = a * self._w[self.mask] + np.sqrt(1.0 - a * a) * fresh
        return self._w.copy()

    def advance(self, ua_dot: FloatArray, w: FloatArray) -> FloatArray:
        """Apply ``ua_dot`` (+ command noise) and ``w`` over one period; returns the rate
        actually applied (after the slew limit and the voltage clamp)."""
        rate = np.asarray(ua_dot, dtype=float)
        if self.noise.command_std:
            rate = rate + self.rng.normal(0.0, self.noise.command_std, rate.shape)
        if self.rate_max < math.inf:  # the amplifier's slew limit, whatever was commanded
            slewed = np.clip(rate, -self.rate_max, self.rate_max)
            self.slew_count += int(np.count_nonzero(slewed != rate))
            rate = slewed
        lo = (-self.v_max - self.ua) / self.dt
        hi = (self.v_max - self.ua) / self.dt
        applied: FloatArray = np.clip(rate, lo, hi)
        self.clamp_count += int(np.count_nonzero(applied != rate))
        self._step(applied, np.asarray(w, dtype=float))
        self.k += 1
        return applied


class SimulatedLinearPlant(SimulatedPlant):
    """The full-order linear plant: all 12 N X̂ states (every mode, pole-corrected, with
    structural damping ζs) plus the ua states and the sensor chain's anti-aliasing filter,
    discretized exactly (ZOH) at dt (:func:`blade_model.sampled_loop.plant_model`).

    With ``modes`` = n only the first n modes are kept: the design model as the plant
    (``plant:=reduced``; on it the paper's controller lowers node 6's |F| and |M| ~5-8x, as
    much as the paper's Fig. 10 shows, while on the full-order plant the modes above the
    design band dominate |F|; ``bench/bench_node6.py``).

    ``ua`` is clamped to ±V_max *exactly*: the applied rate is limited so that ua (linear
    within a period) ends inside the limits; every limited channel-step is counted.
    """

    def __init__(self, plant: Plant, dt: float, structural_damping: float, noise: NoiseSpec,
                 seed: int, observe_nodes: Sequence[int] = (6,), modes: int | None = None,
                 sensor_filter: AntiAliasFilter | None = None) -> None:
        super().__init__(plant, dt, noise, seed, observe_nodes)
        kind = "linear" if modes is None else "reduced"
        pm = plant_model(plant, kind, structural_damping, modes or len(plant.modes),
                         sensor_filter)
        self.Ad, self.Bd = zoh(pm.A, pm.B, self.dt)
        self.C = pm.C
        self.basis = pm.basis
        self.n_modal = pm.n_modal
        self._ua = pm.ua_slice()
        self.s = np.zeros(self.Ad.shape[0])

    @property
    def ua(self) -> FloatArray:
        """(n_act,) actuator voltages now (V): the ua states of the plant."""
        out: FloatArray = self.s[self._ua]
        return out

    def _sensors(self) -> FloatArray:
        us: FloatArray = self.C @ self.s
        return us

    def _step(self, applied: FloatArray, w: FloatArray) -> None:
        u = np.concatenate([applied, w.reshape(-1)])
        self.s = self.Ad @ self.s + self.Bd @ u

    def node_states(self) -> FloatArray:
        """(len(observe_nodes), 12) (F, M, V, Ω) perturbation at the observed nodes, from the
        modal states."""
        x = self.basis @ self.s[: self.n_modal]
        xn = nodal_values(self.plant.disc, x, np.zeros(6), np.zeros(6))
        out: FloatArray = xn[[n - 1 for n in self.observe_nodes]]
        return out


class SimulatedNonlinearPlant(SimulatedPlant):
    """The full nonlinear intrinsic equations (Eq. 15), integrated by generalized-α
    (:class:`blade_model.nonlinear.NonlinearStepper`, ρ∞ = 0.5) from the steady state.

    Damping: the same as the linear plant's — every pole of the linearization moved onto the
    imaginary axis and then to ζs (pole correction carried into the nonlinear equations,
    :class:`blade_model.nonlinear.LinearCorrection`), so the two plants differ only by the
    nonlinear terms. Without it the discretized equations' own damping errors (ζ down to
    −1.4e-3 on the ATR) would make an undamped blade gain energy.
    Sensors: ``SM (X̂ − X̂_ss) + SA ua`` (Eq. 18, AC-coupled like the linear plant's) through
    the anti-aliasing filter, whose input is taken linear in time over each step (exact
    first-order hold of the sensor signal the integrator resolves); ``w`` acts in the B frame
    (follower).
    """

    def __init__(self, plant: Plant, dt: float, structural_damping: float, noise: NoiseSpec,
                 seed: int, observe_nodes: Sequence[int] = (6,), rho_inf: float = 0.5,
                 sensor_filter: AntiAliasFilter | None = None) -> None:
        from .discrete import foh
        from .nonlinear import LinearCorrection, NonlinearStepper

        super().__init__(plant, dt, noise, seed, observe_nodes)
        ss = plant.steady
        correction = LinearCorrection.pole_correction(plant.linear, structural_damping)
        self.sim = NonlinearStepper(plant.disc, ss.motion, self.dt, initial=ss,
                                    correction=correction, rho_inf=rho_inf)
        self._x_ss = ss.x.copy()
        self._nodal_ss = ss.nodal.copy()
        self._filter: tuple[FloatArray, ...] | None = None
        if sensor_filter is not None:
            af, bf, cf = sensor_filter.state_space(plant.linear.SM.shape[0])
            self._filter = (*foh(af, bf, self.dt), cf)
            self._xf = np.zeros(af.shape[0])
            self._raw = self._raw_sensors()

    @property
    def ua(self) -> FloatArray:
        """(n_act,) actuator voltages now (V)."""
        return np.asarray(self.sim.ua, dtype=float)

    def _raw_sensors(self) -> FloatArray:
        lin = self.plant.linear
        us: FloatArray = lin.SM @ (self.sim.x - self._x_ss) + lin.SA @ self.ua
        return us

    def _sensors(self) -> FloatArray:
        if self._filter is None:
            return self._raw_sensors()
        out: FloatArray = self._filter[3] @ self._xf
        return out

    def _step(self, applied: FloatArray, w: FloatArray) -> None:
        self.sim.step(applied, w)
        if self._filter is not None:
            phi, g0, g1, _ = self._filter
            raw = self._raw_sensors()
            self._xf = phi @ self._xf + g0 @ self._raw + g1 @ (raw - self._raw)
            self._raw = raw

    def node_states(self) -> FloatArray:
        """(len(observe_nodes), 12) (F, M, V, Ω) perturbation about the steady state at the
        observed nodes."""
        d = self.sim.nodal - self._nodal_ss
        out: FloatArray = d[[n - 1 for n in self.observe_nodes]]
        return out


def simulated_plant(kind: str, plant: Plant, params: DesignParameters,
                    structural_damping: float, noise: NoiseSpec, seed: int,
                    observe_nodes: Sequence[int] = (6,)
                    ) -> SimulatedLinearPlant | SimulatedNonlinearPlant:
    """The sim loop's plant of a kind (the sim node's ``plant`` parameter) at the design's
    rate, with the design's sensor chain (:func:`blade_model.control.design_filter`):
    ``linear`` the full-order ZOH plant, ``reduced`` the design's modes only (the design
    model as the plant), ``nonlinear`` Eq. (15) integrated."""
    filt = design_filter(plant, params)
    if kind == "linear":
        return SimulatedLinearPlant(plant, params.dt, structural_damping, noise, seed,
                                    observe_nodes, sensor_filter=filt)
    if kind == "reduced":
        return SimulatedLinearPlant(plant, params.dt, structural_damping, noise, seed,
                                    observe_nodes, modes=params.modes, sensor_filter=filt)
    if kind == "nonlinear":
        return SimulatedNonlinearPlant(plant, params.dt, structural_damping, noise, seed,
                                       observe_nodes, sensor_filter=filt)
    msg = f"plant kind {kind!r}: expected one of {', '.join(PLANT_KINDS)}"
    raise ValueError(msg)

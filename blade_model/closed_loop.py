"""The closed loop's numerics, transport-free: plant simulator, Kalman estimator, LQR with
limits and watchdog, and the loop as direct function calls.

The ROS 2 nodes are thin wrappers around these classes (``blade_sim_node`` around
:class:`SimulatedLinearPlant`, ``estimator_node`` around :class:`KalmanEstimator`, ``lqr_node``
around :class:`LqrController`); :func:`run_direct` runs the same loop without DDS (tests and
the overhead benchmark).

One control period k (dt = 1 / rate):
1. the plant publishes ``us_k`` (noisy) and the disturbance ``w_k`` it will apply;
2. the estimator updates with ``us_k`` and the command it knows was applied over the previous
   period → ``x̂_{k|k}``;
3. the controller computes ``u̇a_k = −K x̂_{k|k}``, limited;
4. the plant applies ``u̇a_k`` (plus command noise) and ``w_k`` over [k, k+1) — ZOH, exact.

Signals are perturbations about the steady state (``us`` from AC-coupled piezo sensors,
``F, M, V, Ω`` of the true state as the paper's Fig. 10 shows them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .control import Design, DesignParameters, design_filter
from .discrete import zoh
from .dither import Dither, DitherSpec
from .fe import nodal_values
from .names import DIRECTIONS, PLANT_KINDS
from .plant import Plant
from .sampled_loop import plant_model
from .sensorchain import AntiAliasFilter

FloatArray = NDArray[np.float64]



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


class KalmanEstimator:
    """Steady-state current-estimator Kalman filter of the design (see :mod:`.control`).

    ``step(us, applied)``: predict with the command applied over the last period, then update
    with ``us`` (``None``: a missing measurement → predict only, counted).
    """

    def __init__(self, Ad: FloatArray, Bd: FloatArray, C: FloatArray, M: FloatArray,
                 covariance_trace: float = float("nan")) -> None:
        self.Ad, self.Bd, self.C, self.M = Ad, Bd, C, M
        self.x = np.zeros(Ad.shape[0])
        self.covariance_trace = covariance_trace
        self.innovation_norm = 0.0
        self.predict_only = 0
        self.restarts = 0
        self.started = False

    @classmethod
    def from_design(cls, des: Design) -> KalmanEstimator:
        """The filter of ``des`` (its Ad, Bd, C and gain M), started from x̂ = 0."""
        return cls(des.Ad, des.Bd, des.C, des.M, float(np.trace(des.P_post)))

    def restart(self) -> None:
        """Start again from x̂ = 0 with the next measurement (after a gap too long to bridge:
        the steady-state gain brings the estimate back within a few filter time constants)."""
        self.x = np.zeros_like(self.x)
        self.started = False
        self.restarts += 1

    def step(self, us: FloatArray | None, applied: FloatArray | None) -> FloatArray:
        """``x̂_{k|k}`` from ``x̂_{k-1|k-1}``, the applied rate u̇a_{k-1} and ``us_k``."""
        if self.started:
            u = np.zeros(self.Bd.shape[1]) if applied is None else applied
            prior = self.Ad @ self.x + self.Bd @ u
        else:
            prior = self.x
            self.started = True
        if us is None:
            self.predict_only += 1
            self.x = prior
            return self.x
        innovation = us - self.C @ prior
        self.innovation_norm = float(np.linalg.norm(innovation))
        self.x = prior + self.M @ innovation
        return self.x


@dataclasses.dataclass
class Watchdog:
    """No fresh estimate within ``periods`` control periods → fallback (zero rate, hold ua
    for ``hold_periods``, then ramp ua to 0 V at ``decay_rate`` V/s); recovers when estimates
    return. Pure state machine: the node feeds it step indices."""

    periods: int = 5
    hold_periods: int = 50
    decay_rate: float = 500.0  # V/s
    tripped: bool = False
    trips: int = 0
    since_trip: int = 0

    def check(self, k_now: int, k_last_estimate: int | None) -> bool:
        """True when the controller must use the fallback at step ``k_now``."""
        stale = k_last_estimate is None or k_now - k_last_estimate > self.periods
        if stale and not self.tripped:
            self.tripped, self.trips, self.since_trip = True, self.trips + 1, 0
        elif not stale and self.tripped:
            self.tripped = False
        if self.tripped:
            self.since_trip += 1
        return self.tripped


class LqrController:
    """``u̇a = −K [x̂; u_{k-1}; …; u_{k-d}]`` with rate and voltage limits, tracking ua.

    The voltage limit is enforced on the command: the rate is limited so that
    ``ua + dt u̇a`` stays within ±V_max. Limited channel-steps are counted. With a loop delay
    of d periods the gain also acts on the d commands still in flight (see
    :func:`blade_model.control.delay_augmented`).

    With a ``dither`` (:class:`blade_model.dither.Dither`), ``command(x̂, k)`` adds the rate
    that brings the dither's voltage in the actuators from the previous step's value to
    d_k (``dither_voltage`` is what it added); the safe state (:meth:`fallback`) adds none
    and forgets it, so that a dither never reaches the actuators in the safe state.
    """

    def __init__(self, K: FloatArray, dt: float, v_max: float, rate_max: float,
                 watchdog: Watchdog | None = None, delay_steps: int = 0,
                 dither: Dither | None = None) -> None:
        self.K = K
        self.delay_steps = int(delay_steps)
        self.history = np.zeros((self.delay_steps, K.shape[0]))  # u_{k-1} first
        self.dt = float(dt)
        self.v_max = float(v_max)
        self.rate_max = float(rate_max)
        self.ua = np.zeros(K.shape[0])
        self.rate_limited = 0
        self.voltage_limited = 0
        self.watchdog = Watchdog() if watchdog is None else watchdog
        self.dither = dither
        #: the dither voltage the commands have added (V): d_k after command k, 0 after a
        #: fallback
        self.dither_voltage = np.zeros(K.shape[0])
        #: the dither rate of the newest command (V/s)
        self.dither_rate = np.zeros(K.shape[0])

    def _limit(self, rate: FloatArray) -> FloatArray:
        limited = np.clip(rate, -self.rate_max, self.rate_max)
        self.rate_limited += int(np.count_nonzero(limited != rate))
        lo = (-self.v_max - self.ua) / self.dt
        hi = (self.v_max - self.ua) / self.dt
        out = np.clip(limited, lo, hi)
        self.voltage_limited += int(np.count_nonzero(out != limited))
        self.ua = self.ua + self.dt * out
        if self.delay_steps:  # shift in place (np.roll allocates: ~45 µs of a 1 ms loop)
            self.history[1:] = self.history[:-1]
            self.history[0] = out
        return out

    def command(self, x_hat: FloatArray, k: int | None = None) -> FloatArray:
        """The limited rate u̇a_k for the estimate ``x̂_{k|k}`` (plus the dither of step
        ``k``, when there is a dither and ``k`` is given)."""
        if self.delay_steps:
            rate = -self.K @ np.concatenate([x_hat, self.history.reshape(-1)])
        else:
            rate = -self.K @ x_hat
        if self.dither is not None and k is not None:
            d = self.dither.voltage(k)
            self.dither_rate = (d - self.dither_voltage) / self.dt
            self.dither_voltage = d.copy()
            rate = rate + self.dither_rate
        return self._limit(rate)

    def fallback(self, since: int | None = None) -> FloatArray:
        """The safe command (`safe_rate` of the watchdog's hold and decay); ``since``: periods
        in the safe state (default the watchdog's count since its trip). No dither."""
        n = self.watchdog.since_trip if since is None else since
        self.dither_voltage = np.zeros_like(self.dither_voltage)
        self.dither_rate = np.zeros_like(self.dither_rate)
        return self._limit(safe_rate(self.ua, n, self.watchdog, self.dt))


def safe_rate(ua: FloatArray, since: int, watchdog: Watchdog, dt: float) -> FloatArray:
    """The safe state's voltage rate after ``since`` periods in it: zero (hold ua) for the
    watchdog's ``hold_periods``, then ua ramped to 0 V at its ``decay_rate`` (V/s)."""
    if since <= watchdog.hold_periods:
        return np.zeros_like(ua)
    step = watchdog.decay_rate * dt
    target = ua - np.clip(ua, -step, step)
    out: FloatArray = (target - ua) / dt
    return out


@dataclasses.dataclass
class StabilityMonitor:
    """Detects a closed loop that grows, from the estimator's innovations (cheap per step).

    A stable loop's innovation ``ν_k = us_k − C x⁻_k`` is stationary; an unstable one's
    grows as e^{2σt} in energy, first in the sensors (the growing mode is mis-modelled, so
    it shows in ν long before it dominates the loads). The monitor averages ``|ν|²`` over
    windows of ``window`` steps and keeps a slow reference, the exponential average of the
    window means with time constant ``reference_windows`` windows (started from the first
    ``warmup`` windows). It trips when ``hold`` consecutive windows exceed ``ratio`` × the
    reference; it stays tripped (the controller commands the safe state) until
    :meth:`reset`. Self-referenced, so it needs no knowledge of the run's noise levels.

    Attributes:
        tripped, trips, trip_step: state; max_ratio: the largest window/reference ratio seen.
    """

    window: int = 100
    ratio: float = 6.0
    hold: int = 3
    warmup: int = 5
    reference_windows: float = 300.0
    tripped: bool = False
    trips: int = 0
    trip_step: int | None = None
    since_trip: int = 0
    max_ratio: float = 0.0
    _sum: float = 0.0
    _count: int = 0
    _windows: int = 0
    _reference: float = 0.0
    _over: int = 0

    def update(self, k: int, innovation_norm: float) -> bool:
        """Feed step ``k``'s ``|ν|``; True while tripped."""
        if self.tripped:
            self.since_trip += 1
            return True
        self._sum += innovation_norm * innovation_norm
        self._count += 1
        if self._count < self.window:
            return False
        mean = self._sum / self._count
        self._sum, self._count = 0.0, 0
        self._windows += 1
        if self._windows <= self.warmup:  # the reference starts as the warm-up mean
            self._reference += (mean - self._reference) / self._windows
            return False
        r = mean / self._reference if self._reference > 0 else 0.0
        self.max_ratio = max(self.max_ratio, r)
        self._over = self._over + 1 if r > self.ratio else 0
        if self._over >= self.hold:
            self.tripped, self.trips, self.trip_step, self.since_trip = True, self.trips + 1, k, 0
            return True
        if r <= self.ratio:  # the reference follows only what is not suspect
            self._reference += (mean - self._reference) / self.reference_windows
        return False

    def reset(self) -> None:
        """Re-arm (an explicit operator action): the reference is learnt again."""
        self.tripped, self.since_trip = False, 0
        self._sum, self._count, self._windows, self._reference, self._over = 0.0, 0, 0, 0.0, 0


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """Time series of a direct-call loop run, shape (steps, channels), step k at t = k dt."""

    us: FloatArray
    ua: FloatArray
    ua_dot: FloatArray
    w: FloatArray
    node_states: FloatArray  # (steps, n_nodes, 12)
    clamp_count: int
    monitor_trip_step: int | None = None
    #: (steps, n_act) the dither voltage each command added (V; zeros without a dither)
    dither: FloatArray | None = None
    #: channel-steps the controller's rate or voltage limit cut (a dither is then not
    #: applied exactly)
    command_limited: int = 0

    def rms_node(self, i: int = 0) -> dict[str, FloatArray]:
        """RMS over the run of the observed node's F, M, V, Ω perturbation (3-vectors)."""
        x = self.node_states[:, i, :]
        rms = np.sqrt(np.mean(x**2, axis=0))
        return {"F": rms[0:3], "M": rms[3:6], "V": rms[6:9], "Omega": rms[9:12]}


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


def run_direct(plant: Plant, des: Design, steps: int, seed: int, *, open_loop: bool = False,
               noise: NoiseSpec | None = None, observe_nodes: Sequence[int] = (6,),
               rate_max: float = 1.0e6, plant_kind: str = "linear",
               monitor: StabilityMonitor | None = None,
               dither: DitherSpec | None = None) -> LoopResult:
    """The loop as direct function calls (no DDS): same classes as the nodes, the plant of
    :func:`simulated_plant` (``plant_kind``, as the sim node's ``plant`` parameter), the
    stability monitor on the innovations (default :class:`StabilityMonitor`) commanding the
    safe state when it trips. A ``dither`` is added to the commands as the LQR node adds it
    (open loop: the dither alone is commanded)."""
    nz = NoiseSpec.from_design(des, plant.sensors.noise_std) if noise is None else noise
    sim = simulated_plant(plant_kind, plant, des.params, des.params.structural_damping, nz,
                          seed, observe_nodes)
    est = KalmanEstimator.from_design(des)
    d = des.params.delay_steps
    dth = Dither(dither, plant.layout.n_actuators, des.params.dt) \
        if dither is not None and dither.on else None
    gain = np.zeros_like(des.K) if open_loop else des.K
    ctl = LqrController(gain, des.params.dt, plant.layout.max_voltage, rate_max,
                        delay_steps=d, dither=dth)
    mon = StabilityMonitor() if monitor is None else monitor
    in_flight = [np.zeros(plant.layout.n_actuators) for _ in range(d)]
    n_s, n_a = plant.linear.SM.shape[0], sim.n_act
    us_h = np.zeros((steps, n_s))
    ua_h = np.zeros((steps, n_a))
    rate_h = np.zeros((steps, n_a))
    w_h = np.zeros((steps, sim.n_el * 6))
    nodes_h = np.zeros((steps, len(observe_nodes), 12))
    dither_h = np.zeros((steps, n_a))
    last = np.zeros(n_a)
    for k in range(steps):
        us = sim.measure()
        w = sim.draw_disturbance()
        nodes_h[k] = sim.node_states()
        if open_loop:
            rate = np.zeros(n_a) if dth is None else ctl.command(np.zeros_like(est.x), k)
        else:
            x_hat = est.step(us, last)
            if mon.update(k, est.innovation_norm):
                rate = ctl.fallback(mon.since_trip)
            else:
                rate = ctl.command(x_hat, k)
        dither_h[k] = ctl.dither_voltage
        us_h[k], ua_h[k], rate_h[k], w_h[k] = us, sim.ua, rate, w.reshape(-1)
        if d:  # the command computed now is applied d periods later
            in_flight.append(rate)
            rate = in_flight.pop(0)
        sim.advance(rate, w)
        last = rate  # what the plant applied (the estimator predicts with it)
    return LoopResult(us_h, ua_h, rate_h, w_h, nodes_h, sim.clamp_count, mon.trip_step,
                      dither_h if dth is not None else None,
                      ctl.rate_limited + ctl.voltage_limited)

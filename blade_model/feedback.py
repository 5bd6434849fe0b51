"""The loop's feedback at run time, transport-free: the design's steady-state Kalman filter,
the LQR with its rate and voltage limits and commands in flight, the watchdog's safe state and
the stability monitor. Designed by :mod:`blade_model.control`; run step by step by the loop
layer (:mod:`blade_loop`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .control import Design
from .dither import Dither

__all__ = ["KalmanEstimator", "LqrController", "StabilityMonitor", "Watchdog", "safe_rate"]

FloatArray = NDArray[np.float64]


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

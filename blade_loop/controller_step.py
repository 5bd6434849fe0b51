"""The controller's side of the loop: `ControllerStep` (estimate in, command out) and
`FusedController` (sensor step in, command out: the estimator stream and the controller in
one call chain).

Per step k the controller decides ``u̇a_k = −K [x̂_k; commands in flight]`` with rate and
voltage limits (:class:`blade_model.feedback.LqrController`), unless

- the **stability monitor** (:class:`blade_model.feedback.StabilityMonitor`) has tripped on
  sustained growth of the innovation energy: the safe state (zero rate, hold ua, then decay),
  until an operator re-arms it;
- the step has to be decided **without its estimate** (the estimate is late or the estimator
  is gone): from the newest estimate while it is at most ``watchdog.periods`` steps old
  (``stale_commands``), else the **watchdog**'s safe state (``fallback_commands``).
  Realtime: when no estimate came for more than ``watchdog.periods`` periods, the steps the
  plant has reached since (inferred from the wall clock) are decided at once, at most
  `blade_loop.realtime.CATCH_UP_STEPS` per call. Lockstep: step ``decided + 1`` is decided
  without its estimate once ``estimate_timeout`` s passed after the last command, or the
  estimator left (the caller says so).

The watchdog's trips and recoveries and the monitor's trip are logged and reported at once
(``on_change``); estimates returning reset the watchdog.

A **dither** (:class:`blade_model.dither.Dither`), when the controller has one, is added to
every command decided from an estimate; the safe state adds none.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any

import numpy as np

from blade_model.feedback import LqrController, StabilityMonitor

from .checks import FloatArray, check_vector
from .realtime import CATCH_UP_STEPS
from .sequence import SILENT, Log, StepOrder, StepSequence

__all__ = ["ControllerStep", "FusedController", "Outcome", "Reply"]


_STEPS_KEPT = 20  # steps decided without their estimate listed in the counters


class Reply(enum.Enum):
    """What an accepted input leads to when it is no new command."""

    #: it repeats the step decided last (the plant asked again): send that command again
    REPEAT = "repeat"
    #: taken (the estimate is the newest), but its step was decided already without it
    LATE = "late"


#: What an input leads to: a new command's rate, a `Reply`, or None (rejected and counted;
#: or a repeat of a step that is not the newest decided).
Outcome = FloatArray | Reply | None


class ControllerStep:
    """Decides the commands (see the module docstring).

    Args:
        ctl: the LQR with its limits, watchdog and dither.
        monitor: the stability monitor.
        estimate_timeout: lockstep: seconds after the last command before step
            ``decided + 1`` is decided without its estimate.
        sequence: the order check of the estimate topic, whose rejections count malformed
            estimates too (three-node; None when the estimates come from a
            `FusedController`'s own stream).
        log: where trips and recoveries are reported.
        on_change: called when the watchdog or the monitor trips or recovers (report now).
    """

    def __init__(self, ctl: LqrController, monitor: StabilityMonitor, *,
                 estimate_timeout: float = 0.5, sequence: StepSequence | None = None,
                 log: Log | None = None,
                 on_change: Callable[[], None] | None = None) -> None:
        self.ctl = ctl
        self.watchdog = ctl.watchdog
        self.monitor = monitor
        self.dt = ctl.dt
        self.timeout = float(estimate_timeout)
        self.sequence = sequence
        self.log = SILENT if log is None else log
        self.on_change = on_change or (lambda: None)
        self.n_x = ctl.K.shape[1] - ctl.delay_steps * ctl.K.shape[0]
        self.last_est: int | None = None  # step of the newest estimate
        self.last_est_at = 0.0  # the steady time it arrived (s)
        self.last_x: FloatArray | None = None
        self.decided = -1  # newest step a command was decided for
        self.decided_at = 0.0
        self.commands = 0
        self.stale_commands = 0
        self.fallback_commands = 0
        self.late_estimates = 0
        self.trip_steps: list[int] = []
        self.recover_steps: list[int] = []
        self.rearm_steps: list[int] = []  # steps at which an operator re-armed the monitor
        #: the first steps decided without their estimate (at most `_STEPS_KEPT`)
        self.without_steps: list[int] = []

    # -- inputs ----------------------------------------------------------------------------
    def on_estimate(self, k: int, stamp: int, x_hat: Any, innovation: float, now: float
                    ) -> Outcome:
        """Estimate ``k`` (stamped ``stamp`` ns) from the wire, at steady time ``now``."""
        seq = self.sequence
        if seq is None:
            msg = "ControllerStep.on_estimate needs the estimate topic's StepSequence"
            raise TypeError(msg)
        x, reason, detail = check_vector(x_hat, self.n_x, "x_hat")
        if x is None:
            seq.rejections.reject(reason, f"{seq.topic} k={k}: {detail}")
            return None
        if k == self.last_est:  # repeated (the plant asked again)
            return Reply.REPEAT if k == self.decided else None
        order = seq.check(k, stamp)
        if order is StepOrder.REJECTED:
            return None
        if order is StepOrder.RESYNC:
            self.resync()
        return self.estimated(k, x, innovation, now)

    def resync(self) -> None:
        """The stream restarted after a long gap: the commands in flight before it are gone."""
        self.ctl.history[:] = 0.0

    def estimated(self, k: int, x: FloatArray, innovation: float | None, now: float
                  ) -> FloatArray | Reply:
        """Command k from estimate ``x`` = x̂_{k|k} (its innovation norm for the monitor; None:
        no monitor, as in an open loop that commands a dither only); `Reply.LATE` when step k
        was decided already without it (counted)."""
        self.last_est, self.last_est_at, self.last_x = k, now, x
        if k <= self.decided:
            self.late_estimates += 1
            return Reply.LATE
        self._watch(self.watchdog.check(k, k), k)
        was = self.monitor.tripped
        if innovation is not None and self.monitor.update(k, innovation):
            if not was:
                self._monitor_tripped(k)
            rate = self.ctl.fallback(self.monitor.since_trip)
        else:
            rate = self.ctl.command(x, k)
        return self._decided(k, now, rate)

    def without_estimate(self, k: int, now: float) -> FloatArray:
        """Command k decided without its estimate (see the module docstring)."""
        tripped = self.watchdog.check(k, self.last_est)
        self._watch(tripped, k)
        if self.monitor.tripped:
            rate = self.ctl.fallback(self.monitor.since_trip)
            self.fallback_commands += 1
        elif tripped or self.last_x is None:
            rate = self.ctl.fallback()
            self.fallback_commands += 1
        else:
            rate = self.ctl.command(self.last_x, k)
            self.stale_commands += 1
        if len(self.without_steps) < _STEPS_KEPT:
            self.without_steps.append(k)
        return self._decided(k, now, rate)

    def _decided(self, k: int, now: float, rate: FloatArray) -> FloatArray:
        self.decided, self.decided_at = k, now
        self.commands += 1
        return rate

    # -- steps without their estimate ------------------------------------------------------
    def overdue_realtime(self, now: float) -> range | None:
        """Realtime, at steady time ``now``: None while the newest estimate is at most
        ``watchdog.periods`` periods old (or none came yet: the plant applies zero rate until
        the first command); else the steps to decide without it now (possibly none: decided
        already) — those the plant has reached since, at most `CATCH_UP_STEPS`."""
        if self.last_est is None:
            return None
        behind = int((now - self.last_est_at) / self.dt)
        if behind <= self.watchdog.periods:
            return None
        k_now = self.last_est + behind
        return range(max(self.decided + 1, k_now - CATCH_UP_STEPS + 1), k_now + 1)

    def overdue_lockstep(self, now: float, estimator_gone: Callable[[], bool]) -> int | None:
        """Lockstep, at steady time ``now``: the step to decide without its estimate
        (``decided + 1``) once ``estimate_timeout`` passed after the last command or the
        estimator is gone (asked only once an estimate came); else None. The caller decides
        it only if the plant has reached it."""
        if self.last_est is None:
            return None
        if not estimator_gone() and now - self.decided_at <= self.timeout:
            return None
        return self.decided + 1

    # -- trips -----------------------------------------------------------------------------
    def _watch(self, tripped: bool, k: int) -> None:
        was = len(self.trip_steps) > len(self.recover_steps)
        if tripped and not was:
            self.trip_steps.append(k)
            self.log.warning(f"watchdog tripped at step {k}: no estimate since step "
                      f"{self.last_est} (> {self.watchdog.periods} periods); zero rate, hold "
                      f"ua {self.watchdog.hold_periods} periods, then decay at "
                      f"{self.watchdog.decay_rate:g} V/s")
            self.on_change()
        elif was and not tripped:
            self.recover_steps.append(k)
            self.log.info(f"watchdog recovered at step {k}: estimates are back")
            self.on_change()

    def _monitor_tripped(self, k: int) -> None:
        m, w = self.monitor, self.watchdog
        self.log.error(f"stability monitor tripped at step {k}: the innovation energy grew "
                  f"past {m.ratio:g} x its reference for {m.hold} windows of {m.window} steps "
                  "(sustained growth: the loop is going unstable); safe state: zero rate, hold "
                  f"ua {w.hold_periods} periods, then decay at {w.decay_rate:g} V/s; an "
                  "operator re-arms it (`blade rearm`)")
        self.on_change()

    def rearm(self) -> bool:
        """Re-arm a tripped stability monitor (an operator's action); whether it was tripped."""
        if not self.monitor.tripped:
            return False
        self.monitor.reset()
        self.rearm_steps.append(self.decided)
        self.log.warning(f"stability monitor re-armed at step {self.decided} (an "
                  "operator's request): closing the loop again")
        return True

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The controller's counters."""
        c, m, w = self.ctl, self.monitor, self.watchdog
        return {
            "commands": self.commands, "last_step": self.decided,
            "watchdog_tripped": w.tripped, "watchdog_trips": w.trips,
            "trip_steps": self.trip_steps, "recover_steps": self.recover_steps,
            "stale_commands": self.stale_commands, "fallback_commands": self.fallback_commands,
            "late_estimates": self.late_estimates, "without_estimate_steps": self.without_steps,
            "rate_limited": c.rate_limited, "voltage_limited": c.voltage_limited,
            "monitor_tripped": m.tripped, "monitor_trips": m.trips,
            "monitor_trip_step": m.trip_step, "monitor_max_ratio": m.max_ratio,
            "monitor_rearm_steps": self.rearm_steps,
            "max_abs_ua": float(np.abs(c.ua).max()),
        }

    def status(self, rejected: int, hostile: tuple[int, str] | None) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR while the stability monitor is
        tripped or on ``hostile`` inputs (the caller's verdict on them); WARN while the
        watchdog is tripped or on ``rejected`` other inputs."""
        if self.monitor.tripped:
            return 2, (f"STABILITY MONITOR tripped at step {self.monitor.trip_step}: sustained "
                       f"growth; safe state (zero rate / ua decay), step {self.decided}; "
                       "`blade rearm` re-arms it")
        if hostile is not None:
            return hostile[0], f"step {self.decided}; {hostile[1]}"
        if self.watchdog.tripped:
            return 1, (f"WATCHDOG: no fresh estimate since step {self.last_est}; "
                       f"commanding zero rate / ua decay (step {self.decided})")
        if rejected:
            return 1, f"step {self.decided}; {rejected} rejected estimates"
        return 0, f"closed loop, step {self.decided}"


class FusedController:
    """The fused controller: the estimator stream and the controller in one call chain
    (sensor step k in, command k out; one hop and one process less than the three-node set).
    """

    def __init__(self, stream: Any, step: ControllerStep) -> None:
        from .estimator_stream import EstimatorStream

        self.stream: EstimatorStream = stream
        self.step = step

    def on_sensor(self, k: int, stamp: int, us: Any, applied: int, applied_rate: Any,
                  now: float) -> Outcome:
        """Sensor step ``k`` (stamped ``stamp`` ns) from the wire, at steady time ``now``."""
        if self.stream.repeats(k):  # the plant asks again
            return Reply.REPEAT if k == self.step.decided else None
        restarts = self.stream.kf.restarts
        if self.stream.accept(k, stamp, us, applied, applied_rate) is None:
            return None
        if self.stream.kf.restarts != restarts:  # resynchronised after a long gap
            self.step.resync()
        rate = self.step.estimated(k, self.stream.x, self.stream.innovation_norm, now)
        if not isinstance(rate, Reply):
            self.stream.note_command(k, rate)
        return rate

    def without_estimate(self, k: int, now: float) -> FloatArray:
        """Command k decided without its sensor step (see `ControllerStep.without_estimate`)."""
        rate = self.step.without_estimate(k, now)
        self.stream.note_command(k, rate)
        return rate

"""The plant's side of the loop: `PlantStep`.

Per control step k the plant measures ``us_k`` (noisy), draws the disturbance ``w_k`` it
applies over [k, k+1) (:meth:`PlantStep.measure`), then applies the command due for the
period — command k - d for a design with loop delay d (the delay line) — plus command noise,
the amplifiers' slew limit and the exact ±V_max clamp (counted), and advances
(:meth:`PlantStep.advance`; :mod:`blade_model.simplant`).

- **lockstep**: after step k is measured the plant waits for command k
  (:meth:`PlantStep.offer`), then applies command k - d (:meth:`PlantStep.lockstep_command`):
  deterministic for a seed, as fast as the loop allows. While it waits it re-sends step k
  every ``resend_period`` s (a reader that joined late or lost the message gets it; the
  others answer a repeated step by repeating their output) and gives up after
  ``step_timeout`` s.
- **realtime**: steps are due on the wall clock (:class:`blade_loop.realtime.RealtimeGrid`);
  the command due (command k - d) is applied if it has arrived, else the newest one received
  before it — a **deadline miss**, counted (:meth:`PlantStep.realtime_command`). A command
  that arrived after its deadline is applied if it is the one due, but is a miss too: late
  is never on time. With no fresh command for ``watchdog.periods`` periods (a dead
  controller or a cut link) the plant applies its own **safe state**: zero rate, hold ua,
  then decay to 0 V (trips counted; left when commands return).

Commands are admitted by step: one for a step the plant has not reached is ``future_step``,
one already received or past is ``stale_step`` (both rejected and counted); in lockstep an
answer to a re-sent step whose command was applied already is a repeat (counted, ignored).
The RMS of the first observed node's (F, M, V, Ω) over the steps measured is accumulated.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from blade_model.feedback import Watchdog, safe_rate
from blade_model.simplant import SimulatedPlant

from .checks import FloatArray, Histogram, Rejections, check_vector
from .faults import Fault
from .realtime import RealtimeGrid
from .sequence import SILENT, Log

__all__ = ["MAX_DELAY_STEPS", "Admission", "Measurement", "PlantStep"]

#: Largest loop delay ``on_time_by_delay`` reports (and ``--delay-steps auto`` may choose).
MAX_DELAY_STEPS = 8

_LATENCY_KEEP = 1000  # publish times kept for commands that never come (steps)


class Admission(enum.Enum):
    """What `PlantStep.offer` made of a command."""

    ACCEPTED = "accepted"
    REPEATED = "repeated"  # lockstep: an answer to a re-sent step applied already (counted)
    REJECTED = "rejected"  # counted in the rejections (future_step, stale_step, bad vector)


@dataclasses.dataclass(frozen=True, slots=True)
class Measurement:
    """Step k as the plant publishes it.

    Attributes:
        k: the step.
        us: (n_s,) sensor voltages (V), noisy.
        w: (n_elements, 6) the disturbance applied over [k, k+1).
        states: (n_observed, 12) true (F, M, V, Ω) perturbation at the observed nodes.
        applied_k: the command applied over [k-1, k) (-1: none).
        applied_rate: (n_act,) its rate as commanded (before noise and limits).
    """

    k: int
    us: FloatArray
    w: FloatArray
    states: FloatArray
    applied_k: int
    applied_rate: FloatArray


class PlantStep:
    """The plant's loop semantics (see the module docstring).

    Args:
        sim: the simulated plant (its ``rate_max`` is the slew limit).
        mode: ``lockstep`` or ``realtime``.
        delay_steps: the design's loop delay d.
        n_steps: steps to run (None: until stopped).
        open_loop: apply zero rate and take no command.
        watchdog: the realtime safe state (its ``periods`` without a fresh command trip it).
        rejections: where rejected commands are counted.
        log: where the safe state's trips are reported.
        on_change: called when the safe state trips (report now).
        resend_period, step_timeout: lockstep (s): re-send the step waited for after
            ``resend_period`` (0: never), give up after ``step_timeout``.
        faults: what the plant suffers from their onset on (:mod:`blade_loop.faults`).
    """

    def __init__(self, sim: SimulatedPlant, mode: str, delay_steps: int, n_steps: int | None,
                 *, open_loop: bool = False, watchdog: Watchdog | None = None,
                 rejections: Rejections | None = None, log: Log | None = None,
                 on_change: Callable[[], None] | None = None, resend_period: float = 0.25,
                 step_timeout: float = 10.0, faults: Sequence[Fault] = ()) -> None:
        self.sim = sim
        self.mode = mode
        self.realtime = mode == "realtime"
        self.dt = sim.dt
        self.d = int(delay_steps)
        self.n_steps = n_steps
        self.open_loop = bool(open_loop)
        self.watchdog = Watchdog() if watchdog is None else watchdog
        self.rejections = Rejections(lambda _m: None, 0.0) if rejections is None else rejections
        self.log = SILENT if log is None else log
        self.on_change = on_change or (lambda: None)
        self.resend_period = float(resend_period)
        self.step_timeout = float(step_timeout)
        self.faults = tuple(faults)
        self.grid = RealtimeGrid(self.dt)
        self.zero = np.zeros(sim.n_act)
        self.k = 0
        self.w = np.zeros((sim.n_el, 6))
        self.cmds: dict[int, FloatArray] = {}  # the delay line: command index -> rate
        self.arrived: dict[int, int] = {}  # realtime: command index -> receive time (ns)
        self.newest_command = -1  # realtime: newest command index received (safe state)
        self.applied_index = -1  # command index applied over the last period
        self.applied_rate: FloatArray = self.zero
        self.t_pub: dict[int, int] = {}  # step -> its sensor message's publish time (ns)
        self.latency = Histogram()  # sensor publish -> command received
        self.tick_late = Histogram()  # realtime: plant step run after its nominal time
        # realtime: command k's receive time after step k's nominal time: on time for a loop
        # delay d when below d periods (what --delay-steps auto calibrates on)
        self.command_age = Histogram()
        self.deadline_misses = 0
        self.due_steps = 0
        self.late_commands = 0
        self.late_applied = 0  # commands due that arrived after their deadline (misses)
        self.safe_steps = 0
        self.resent = 0
        self.repeated = 0
        self.sumsq = np.zeros(12)
        self.n_measured = 0
        self.waiting = False  # lockstep: step k is out, its command not yet in
        self.wait_since = 0.0
        self.sent_at = 0.0
        self.started_at: float | None = None
        self.finished_at: float | None = None
        self.error = ""
        if self.realtime and self.d < 1 and not self.open_loop:
            self.log.warning("realtime mode with delay_steps=0: the command of step k cannot "
                        "arrive before step k is applied, every step will be a deadline miss; "
                        "use a delay-aware design (delay_steps >= 1)")

    @property
    def finished(self) -> bool:
        """Every step requested has run, or the run stopped on an error."""
        return self.finished_at is not None

    def start(self, now: float) -> None:
        """The run starts at steady time ``now``."""
        self.started_at = now

    def finish(self, now: float, error: str = "") -> None:
        """The run ends at steady time ``now`` (``error``: why, when it did not complete)."""
        self.finished_at = now
        self.waiting = False
        self.error = self.error or error

    # -- one step --------------------------------------------------------------------------
    def measure(self) -> Measurement:
        """Step k: sensors (with noise), the disturbance drawn for [k, k+1), the observed
        nodes' states (accumulated into the RMS)."""
        us = self.sim.measure()
        for f in self.faults:
            us = f.measured(self.k, self.dt, us)
        self.w = self.sim.draw_disturbance()
        states = self.sim.node_states()
        self.sumsq += states[0] ** 2
        self.n_measured += 1
        return Measurement(self.k, us, self.w, states, self.applied_index, self.applied_rate)

    def sent(self, t_wall_ns: int, now: float) -> None:
        """Step k's sensor message goes out now (system clock ``t_wall_ns``, steady ``now``);
        lockstep closed loop: the plant waits for command k from here."""
        self.t_pub[self.k] = t_wall_ns
        self.sent_at = now
        if not self.realtime and not self.open_loop:
            self.waiting, self.wait_since = True, now

    def advance(self, rate: FloatArray, index: int) -> bool:
        """Apply ``rate`` (command ``index``, -1: none) and the drawn disturbance over the
        period (through the faults: the rate reported as applied stays the commanded one);
        whether the run is complete."""
        effective = rate
        for f in self.faults:
            effective = f.applied(self.k, self.dt, effective, self.sim.ua)
        self.sim.advance(effective, self.w)
        self.applied_index, self.applied_rate = index, rate
        self.k += 1
        for old in [j for j in self.cmds if j < self.k - self.d - 2]:
            del self.cmds[old]
            self.arrived.pop(old, None)
        while self.t_pub:  # oldest first (insertion order): bounded without a command
            first = next(iter(self.t_pub))
            if first >= self.k - _LATENCY_KEEP:
                break
            del self.t_pub[first]
        return self.n_steps is not None and self.k >= self.n_steps

    # -- commands --------------------------------------------------------------------------
    def offer(self, k: int, rate: Any, received_ns: int, topic: str = "actuator_command"
              ) -> Admission:
        """Command ``k`` (its rate ``rate`` from the wire), received at ``received_ns``
        (system clock): kept for its period, or rejected (see the module docstring)."""
        values, reason, detail = check_vector(rate, self.sim.n_act, "ua_dot")
        if values is None:
            self.rejections.reject(reason, f"{topic} k={k}: {detail}")
            return Admission.REJECTED
        if k >= self.k + (0 if self.realtime else 1):
            self.rejections.reject("future_step", f"{topic} k={k}: the plant is at step "
                                   f"{self.k}")
            return Admission.REJECTED
        if not self.realtime and self.k - 2 <= k < self.k:
            self.repeated += 1  # answer to a re-sent step that had its command already
            return Admission.REPEATED
        if k in self.cmds or (not self.realtime and (k != self.k or not self.waiting)):
            self.rejections.reject("stale_step", f"{topic} k={k}: already received or past "
                                   f"(plant at step {self.k})")
            return Admission.REJECTED
        sent = self.t_pub.pop(k, None)
        if sent is not None:
            self.latency.add(received_ns - sent)
        self.cmds[k] = values
        if self.realtime:
            self.arrived[k] = received_ns
            self.newest_command = max(self.newest_command, k)
            self.command_age.add(self.grid.age_ns(k, received_ns))
            if k < self.k - self.d:
                self.late_commands += 1
        else:
            self.waiting = False
        return Admission.ACCEPTED

    def lockstep_command(self) -> tuple[FloatArray, int]:
        """Lockstep: the rate to apply over step k's period and its command index (-1: none):
        command k - d, which the delay line holds."""
        j = self.k - self.d
        return (self.cmds[j], j) if j >= 0 else (self.zero, -1)

    def realtime_command(self, now: float) -> tuple[FloatArray, int]:
        """Realtime, at steady time ``now`` (the commands received so far offered): the rate
        to apply over step k's period and its command index (-1: none); deadline misses and
        the safe state counted."""
        k = self.k
        self.tick_late.add(self.grid.lateness_ns(k, now))
        if self.open_loop:
            return self.zero, -1
        due = k - self.d
        if due >= 0:
            self.due_steps += 1
        if due in self.cmds:
            rate, index = self.cmds[due], due
            if self.arrived.get(due, 0) > self.grid.deadline_ns(k):
                self.deadline_misses += 1
                self.late_applied += 1
        else:
            older = [j for j in self.cmds if j < due]
            if due >= 0:
                self.deadline_misses += 1
            index = max(older) if older else -1
            rate = self.cmds[index] if older else self.zero
        return self._safe_state(due, index, rate), index

    def _safe_state(self, due: int, index: int, rate: FloatArray) -> FloatArray:
        """The rate to apply for the command ``due`` when the newest command at hand is
        ``index``: ``rate``, unless no fresh command came for ``watchdog.periods`` periods.
        Before the first command the plant applies zero rate anyway. ``index`` is -1 once the
        commands at hand have aged out (`advance` keeps the last few): the newest command
        ever received is the reference then."""
        index = max(index, self.newest_command)
        if index < 0 or due < 0:
            return rate
        w = self.watchdog
        was = w.tripped
        if not w.check(due, index):
            if was:
                self.log.info(f"commands are back at step {self.k}: safe state left")
            return rate
        if not was:
            self.log.warning(f"no fresh command since command {index} (> {w.periods} periods) "
                             f"at step {self.k}: safe state (zero rate, hold ua "
                             f"{w.hold_periods} periods, then decay at {w.decay_rate:g} V/s)")
            self.on_change()
        self.safe_steps += 1
        return safe_rate(self.sim.ua, w.since_trip, w, self.dt)

    # -- lockstep waiting ------------------------------------------------------------------
    def resend_due(self, now: float) -> bool:
        """Lockstep, at steady time ``now``: whether to re-send the step waited for (counted;
        the caller sends it)."""
        if not (self.waiting and self.resend_period > 0
                and now - self.sent_at > self.resend_period):
            return False
        self.sent_at = now
        self.resent += 1
        return True

    def timeout_error(self, now: float) -> str:
        """Lockstep, at steady time ``now``: why the run must stop when no command came for
        ``step_timeout`` s, else ""."""
        if not (self.waiting and now - self.wait_since > self.step_timeout):
            return ""
        rejected = dict(self.rejections.counts)
        return (f"no actuator command for step {self.k} within {self.step_timeout:g} s (are "
                "estimator and lqr running?"
                + (f" rejected commands: {rejected}" if rejected else "") + ")")

    # -- reporting -------------------------------------------------------------------------
    def rms(self) -> dict[str, list[float]]:
        """RMS over the steps measured of the first observed node's F, M, V, Ω perturbation
        (3-vectors)."""
        r = np.sqrt(self.sumsq / max(self.n_measured, 1))
        return {"F": r[0:3].tolist(), "M": r[3:6].tolist(), "V": r[6:9].tolist(),
                "Omega": r[9:12].tolist()}

    def counters(self, now: float) -> dict[str, Any]:
        """The loop's counters at steady time ``now``."""
        wall = None
        if self.started_at is not None:
            wall = (self.finished_at or now) - self.started_at
        on_time = (1.0 - self.deadline_misses / self.due_steps) if self.due_steps else None
        age = self.command_age
        return {
            "steps": self.k, "requested_steps": self.n_steps, "open_loop": self.open_loop,
            "delay_steps": self.d, "deadline_misses": self.deadline_misses,
            "due_steps": self.due_steps, "on_time_fraction": on_time,
            "late_commands": self.late_commands, "late_applied": self.late_applied,
            "tick_overruns": self.grid.tick_overruns,
            "resent_sensor_messages": self.resent, "repeated_commands": self.repeated,
            "skipped_periods": self.grid.skipped_periods,
            "realtime_factor": (self.k * self.dt / wall) if wall else None,
            "latency_us": self.latency.summary_us(), "latency_samples": self.latency.n,
            "tick_lateness_us": self.tick_late.summary_us(),
            "command_age_us": age.summary_us(),
            "on_time_by_delay": {str(d): age.fraction_below(d * self.dt * 1e9)
                                 for d in range(1, MAX_DELAY_STEPS + 1)} if age.n else None,
            "clamp_count": self.sim.clamp_count, "slew_count": self.sim.slew_count,
            "safe_trips": self.watchdog.trips, "safe_steps": self.safe_steps,
            "safe_tripped": self.watchdog.tripped,
            "wall_time_s": wall, "steps_per_s": (self.k / wall) if wall else None,
            "error": self.error, "faults": [f.spec() for f in self.faults],
        }

    def status(self, waiting_for: str) -> tuple[int, str]:
        """(level, message) of the loop: ERROR in the safe state; before the start, what it
        waits for (``waiting_for``); WARN on rejected commands and deadline misses."""
        w = self.watchdog
        if w.tripped:
            return 2, (f"SAFE STATE since step {self.k - w.since_trip}: no fresh command for "
                       f"> {w.periods} periods")
        if self.started_at is None:
            return 0, f"waiting for {waiting_for}"
        warnings = [f"{n} {what}" for n, what in ((self.rejections.total, "rejected commands"),
                                                   (self.deadline_misses, "deadline misses"))
                    if n]
        return (1 if warnings else 0), "; ".join([f"step {self.k}", *warnings])

"""The order of the steps of one input stream: which step may follow the last one accepted.

Every loop message carries its step k and a header stamp. In lockstep the stamp is the step's
sim time k dt exactly; in realtime it is the writer's wall clock, and a step may not advance
faster than its stamps (a poisoned index would otherwise throw the reader far ahead). A gap
larger than ``max_jump`` whose stamps agree means the writer went on while the reader heard
nothing (a cut link): the reader resynchronises instead of rejecting every later message.
"""

from __future__ import annotations

import enum
from typing import Protocol

from .checks import Rejections

__all__ = ["SILENT", "STAMP_SLACK_NS", "Log", "StepOrder", "StepSequence", "step_time_ns"]

#: Realtime: how far a step index may run ahead of its stamps (ns) before it is poisoned.
STAMP_SLACK_NS = 50_000_000


def step_time_ns(k: int, dt: float) -> int:
    """The sim time of step ``k`` (ns): its stamp in lockstep, its nominal time in realtime."""
    return round(k * dt * 1e9)


class Log(Protocol):
    """Where the loop layer says what happened (an rclpy logger or a `logging.Logger`).

    Each call site uses one level: rclpy's logger refuses a second severity from one line.
    """

    def info(self, message: str, /) -> object:
        """An event of note."""

    def warning(self, message: str, /) -> object:
        """Something went wrong and was handled."""

    def error(self, message: str, /) -> object:
        """Something that makes the run degraded."""


class _Silent:
    """A `Log` that drops everything (the direct-call loop's)."""

    def info(self, message: str, /) -> None:
        """Drop ``message``."""

    def warning(self, message: str, /) -> None:
        """Drop ``message``."""

    def error(self, message: str, /) -> None:
        """Drop ``message``."""


#: A log that says nothing.
SILENT: Log = _Silent()


class StepOrder(enum.Enum):
    """Where a step stands against the last one accepted (`StepSequence.check`)."""

    NEXT = "next"  # in order (a gap up to max_jump included)
    RESYNC = "resync"  # a larger jump whose stamps agree: restart at this step
    REJECTED = "rejected"  # counted in the rejections, not to be used


class StepSequence:
    """The steps of one input topic (see the module docstring).

    Args:
        topic: the topic's name (for the rejections' detail).
        mode: ``lockstep`` or ``realtime``.
        dt: the loop period (s).
        max_jump: the largest gap (steps) that is still ``NEXT``.
        rejections: where rejected steps are counted (``stamp_mismatch``, ``stale_step``,
            ``step_jump``).
        log: where a resynchronisation is reported.
    """

    def __init__(self, topic: str, mode: str, dt: float, max_jump: int, rejections: Rejections,
                 log: Log) -> None:
        self.topic = topic
        self.lockstep = mode == "lockstep"
        self.dt = float(dt)
        self.max_jump = int(max_jump)
        self.rejections = rejections
        self.log = log
        #: the last step accepted (None before the first) and its stamp (ns)
        self.last: int | None = None
        self.last_stamp = 0
        self.resyncs = 0

    def check(self, k: int, stamp: int) -> StepOrder:
        """Whether step ``k`` stamped ``stamp`` (ns) may follow the last accepted one; it
        becomes the last one unless ``REJECTED`` (see `StepOrder`)."""
        order = self._order(k, stamp)
        if order is not StepOrder.REJECTED:
            self.last, self.last_stamp = k, stamp
        return order

    def _order(self, k: int, stamp: int) -> StepOrder:
        topic, last = self.topic, self.last
        sim_time = step_time_ns(k, self.dt)
        if self.lockstep and stamp != sim_time:
            self.rejections.reject("stamp_mismatch", f"{topic} k={k}: stamp {stamp} ns is not "
                                   f"the step's sim time {sim_time} ns")
            return StepOrder.REJECTED
        if last is None:
            return StepOrder.NEXT
        if k <= last:
            self.rejections.reject("stale_step", f"{topic} k={k}: not after step {last}")
            return StepOrder.REJECTED
        ahead = (k - last) * self.dt * 1e9 - (stamp - self.last_stamp)
        if not self.lockstep and ahead > STAMP_SLACK_NS:
            self.rejections.reject("step_jump", f"{topic} k={k}: {k - last} steps after {last} "
                                   f"in {(stamp - self.last_stamp) * 1e-9:.3f} s of stamps")
            return StepOrder.REJECTED
        if k - last > self.max_jump:
            self.resyncs += 1
            self.log.warning(f"{topic}: resynchronised at step {k} after a gap of {k - last} "
                             f"steps (> max_step_jump {self.max_jump})")
            return StepOrder.RESYNC
        return StepOrder.NEXT

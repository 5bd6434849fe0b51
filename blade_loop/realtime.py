"""The realtime loop's time grid: step k is due at t0 + k dt.

Times are the steady clock (s, ``time.monotonic``) for the grid and the system clock (ns,
``time.time_ns``: the clock of the middleware's receive timestamps) for the deadlines of the
commands. Nothing here reads a clock: the caller passes the times in.
"""

from __future__ import annotations

__all__ = ["CATCH_UP_STEPS", "RealtimeGrid"]

#: Most steps one wake-up runs (the plant) or decides (the controller's watchdog) to catch up
#: with the wall clock; beyond that the plant moves its time grid (counted).
CATCH_UP_STEPS = 5


class RealtimeGrid:
    """The plant's realtime time grid (see the module docstring).

    Attributes:
        t0: steady time (s) of step 0's deadline (None before `start`).
        wall0: the same instant on the system clock (ns).
        tick_overruns: steps run back to back because the plant itself fell behind.
        skipped_periods: periods the grid was moved by (more than `CATCH_UP_STEPS` due).
    """

    def __init__(self, dt: float, catch_up: int = CATCH_UP_STEPS) -> None:
        self.dt = float(dt)
        self.catch_up = int(catch_up)
        self.t0: float | None = None
        self.wall0 = 0
        self.tick_overruns = 0
        self.skipped_periods = 0

    def start(self, now: float, until_next_ns: int | None, wall_now_ns: int) -> None:
        """Start the grid at the first tick of a periodic timer, at steady time ``now``, the
        timer's next call ``until_next_ns`` away, ``wall_now_ns`` on the system clock.

        The grid is the timer's own: this tick's nominal time is the next call's minus one
        period (the first callback may come late; a grid started at the callback would put
        every later tick early or late by that much, and the deadlines with it).
        """
        t0 = now + (until_next_ns or 0) * 1e-9 - self.dt
        self.t0 = min(t0, now)
        self.wall0 = wall_now_ns - round((now - self.t0) * 1e9)

    def due(self, now: float, k: int) -> int:
        """How many steps to run now, at steady time ``now``, the next one being step ``k``:
        those whose time has come, at most `catch_up` (the grid moves by the rest)."""
        assert self.t0 is not None
        due = int((now - self.t0) / self.dt) + 1 - k
        if due > self.catch_up:
            self.skipped_periods += due - self.catch_up
            self.t0 += (due - self.catch_up) * self.dt
            self.wall0 += round((due - self.catch_up) * self.dt * 1e9)
            due = self.catch_up
        if due > 1:
            self.tick_overruns += due - 1
        return due

    def lateness_ns(self, k: int, now: float) -> int:
        """How late step ``k`` runs at steady time ``now`` (ns)."""
        assert self.t0 is not None
        return round((now - self.t0 - k * self.dt) * 1e9)

    def deadline_ns(self, k: int) -> int:
        """Step ``k``'s time on the system clock (ns): the deadline of the command it applies."""
        return self.wall0 + round(k * self.dt * 1e9)

    def age_ns(self, k: int, received_ns: int) -> int:
        """How long after step ``k``'s time a message received at ``received_ns`` (system
        clock) came."""
        return received_ns - self.wall0 - round(k * self.dt * 1e9)

"""The recorder's clocks: what time a message is logged at — the plant's sim time in lockstep
(`SimClock`), the receive time in realtime (`WallClock`) — never decreasing, so no two chunks
of a recording overlap."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["SimClock", "WallClock"]


class SimClock:
    """The recorder's clock in lockstep: sim time, as a node under ``use_sim_time`` sees it
    with the plant as the clock source — the newest stamp of the plant's own topics
    (``/clock``, ``sensor_voltages``, ``disturbance``, ``plant_state``; any stamp when none of
    them is recorded). Every message is logged at this clock when received, so log times
    never decrease in the file (no overlapping chunks) and span the sim time of the run; a
    message of another node is logged at the plant's time it arrived (its own stamp is its
    publish time). A peer's stamp cannot move this clock: only the plant's topics do.
    """

    SOURCES = frozenset({"/clock", "sensor_voltages", "disturbance", "plant_state"})

    def __init__(self, recorded: Sequence[str]) -> None:
        self.sources = self.SOURCES & set(recorded) or frozenset(recorded)
        self.now = 0

    def receive(self, topic: str, stamp: int | None) -> int:
        """Log time (ns) of a message of table topic ``topic`` stamped ``stamp`` (None: no
        readable stamp) received now."""
        if stamp is not None and stamp > self.now and topic in self.sources:
            self.now = stamp
        return self.now



class WallClock:
    """The recorder's clock in wall time: the middleware's receive timestamp of each message,
    raised to the newest one logged when it is older (the recorder takes its subscriptions'
    queues one after the other, so a message received earlier on one topic can be written
    after a later one of another): log times never decrease in the file and no two chunks
    overlap. ``raised`` counts the messages so moved and ``max_raise_ns`` the largest move
    (at most a batch of takes, ``batch_period``); both are stored in the file's
    ``blade_recorder`` record."""

    def __init__(self) -> None:
        self.now = 0
        self.raised = 0
        self.max_raise_ns = 0

    def receive(self, received_ns: int) -> int:
        """Log time (ns) of a message the middleware received at ``received_ns``."""
        if received_ns >= self.now:
            self.now = received_ns
        else:
            self.raised += 1
            self.max_raise_ns = max(self.max_raise_ns, self.now - received_ns)
        return self.now

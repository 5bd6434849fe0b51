"""Hold a node's output until its expected subscribers have matched: `OutputGate`.

A loop node that publishes before its readers have matched loses those messages (the loop's
topics keep no history for late joiners). So the estimator holds its first sensor steps, and
the LQR its first commands, until every expected subscriber (the next node, a recorder) has
matched; then it releases them in order. Bounded: a subscriber that never matches must not
grow the node (the oldest held items go, counted).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

__all__ = ["HELD_MAX", "OutputGate", "StartGate"]

#: Most items a gate holds before its subscribers have matched (older ones are dropped and
#: counted).
HELD_MAX = 1000

T = TypeVar("T")


class OutputGate(Generic[T]):
    """Hold ``release``'s items until each publisher of ``needs`` has its number of matched
    subscriptions (polled on ``node``'s steady clock every ``period`` s and at each item).

    Attributes:
        dropped: items dropped because more than `HELD_MAX` were held.
    """

    def __init__(self, node: Any, needs: Sequence[tuple[Any, int]],
                 release: Callable[[T], None], period: float = 0.02) -> None:
        self._needs = [(pub, int(n)) for pub, n in needs if int(n) > 0]
        self._release = release
        self.held: list[T] = []
        self.dropped = 0
        self._timer: Any = (node.create_timer(period, self.poll, clock=node.steady)
                            if self._needs else None)

    @property
    def open(self) -> bool:
        """Every expected subscriber has matched: items pass at once."""
        return not self._needs

    def submit(self, item: T) -> None:
        """Release ``item`` now if the gate is open, else hold it."""
        if not self._needs:
            self._release(item)
            return
        self.held.append(item)
        if len(self.held) > HELD_MAX:  # bounded: the oldest go (counted)
            del self.held[0]
            self.dropped += 1
        self.poll()

    def poll(self) -> None:
        """Open the gate once every expected subscriber has matched; release what it held."""
        if any(pub.get_subscription_count() < n for pub, n in self._needs):
            return
        self._needs = []
        if self._timer is not None:
            self._timer.cancel()
        held, self.held = self.held, []
        for item in held:
            self._release(item)


class StartGate:
    """Start a node's run once ``ready()`` has held for ``delay`` seconds (polled on ``node``'s
    steady clock every ``period`` s): then ``start(now)``, once.

    ``ready`` is the node's own condition (its subscribers and publishers matched); the delay
    gives the peers a moment more to match each other.
    """

    def __init__(self, node: Any, ready: Callable[[], bool], delay: float,
                 start: Callable[[float], None], period: float = 0.02) -> None:
        import time

        self._clock = time.monotonic
        self._node, self._ready, self._delay, self._start = node, ready, float(delay), start
        self._since: float | None = None
        self._timer: Any = node.create_timer(period, self._poll, clock=node.steady)

    def _poll(self) -> None:
        now = self._clock()
        if self._since is None:
            if not self._ready():
                return
            self._since = now
        if now - self._since < self._delay:
            return
        self._timer.cancel()
        self._node.destroy_timer(self._timer)
        self._start(now)

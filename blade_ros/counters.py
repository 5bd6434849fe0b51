"""Per-topic receive counters from the step index ``k`` every msgs_schema message carries.

Used by the recorder (live) and by `blade_ros.bag_recover.recover` (recomputed from a file).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TopicCounter"]


@dataclass
class TopicCounter:
    """Receive counters of one topic.

    Attributes:
        received: Messages received (and written).
        gaps: Control steps missing between consecutive received step indices.
        out_of_order: Messages whose step index was smaller than the previous one.
        repeats: Messages with the previous one's step index (a lockstep re-send: the plant
            asks again for a step, the estimator answers with its estimate again).
        undecodable: Messages whose header / step index could not be read.
        last_k: Last step index seen, -1 before the first.
    """

    received: int = 0
    gaps: int = 0
    out_of_order: int = 0
    repeats: int = 0
    undecodable: int = 0
    last_k: int = -1

    def step(self, k: int) -> None:
        """Account for step index ``k``."""
        if self.last_k >= 0:
            if k > self.last_k + 1:
                self.gaps += k - self.last_k - 1
            elif k == self.last_k:
                self.repeats += 1
                return
            elif k < self.last_k:
                self.out_of_order += 1
                return
        self.last_k = k

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return {
            "received": self.received,
            "gaps": self.gaps,
            "out_of_order": self.out_of_order,
            "repeats": self.repeats,
            "undecodable": self.undecodable,
        }

"""The estimator node of the three-node set: the design's steady-state Kalman filter
(:class:`estimator_node.core.EstimatorCore`) on ``sensor_voltages``, publishing
``modal_estimate`` of every sensor step it accepts.

It subscribes to nothing else: the plant names the command it applied over the last period
in the sensor message. The fused controller (``lqr_node`` with ``estimator:=internal``) runs
the same core by a direct call instead of this node.
"""

from __future__ import annotations

from typing import Any

from blade_node_base.node import HELD_MAX, LoopNode
from blade_ros import topics
from blade_ros.params import ParamSpec

from .core import EstimatePublisher, EstimatorCore

__all__ = ["ESTIMATOR_PARAMETERS", "EstimatorNode"]

ESTIMATOR_PARAMETERS: dict[str, ParamSpec] = {
    "expected_subscribers": ParamSpec(-1, "matched modal_estimate subscriptions to wait for "
                                      "before the first estimate (-1: 1, the lqr; +1 for a "
                                      "recorder)"),
}


class EstimatorNode(LoopNode):
    """The estimator node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "estimator", **kwargs: Any) -> None:
        super().__init__(name, ESTIMATOR_PARAMETERS, context=context, **kwargs)
        spec = topics.SENSOR_VOLTAGES
        self.core = EstimatorCore(self)
        self.out = EstimatePublisher(self)
        self.in_codec = self.make_codec(spec)
        self.input(spec, self._on_sensor)
        expected = int(self.values["expected_subscribers"])
        self.expected = 1 if expected < 0 else expected
        self.resent = 0  # estimates published again for a repeated sensor step
        self.held: list[Any] = []
        self.dropped_before_start = 0  # sensor messages before every expected subscriber matched
        self._wait_timer: Any = self.create_timer(0.02, self._release, clock=self.steady)

    def _on_sensor(self, data: bytes, info: dict[str, Any]) -> None:
        msg = self.admit(self.in_codec, topics.SENSOR_VOLTAGES.name, data, info)
        if msg is None:
            return
        if self.expected:  # publish nothing before every expected subscriber matched
            self.held.append(msg)
            if len(self.held) > HELD_MAX:  # bounded: the oldest go (counted)
                del self.held[0]
                self.dropped_before_start += 1
            self._release()
            return
        self._estimate(msg)

    def _estimate(self, msg: Any) -> None:
        if self.core.repeats(msg):  # the plant asks again: the estimate may have been lost
            self.resent += 1
            self.out.publish(int(msg.k), msg.header.stamp, self.core)
            return
        k = self.core.accept(msg)
        if k is not None:
            self.out.publish(k, msg.header.stamp, self.core)

    def _release(self) -> None:
        """Start once every expected subscriber matched: filter the held messages in order."""
        if self.expected and self.out.pub.get_subscription_count() < self.expected:
            return
        self.expected = 0
        self._wait_timer.cancel()
        held, self.held = self.held, []
        for msg in held:
            self._estimate(msg)

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        return {
            "node": "estimator", "mode": self.mode, "design": self.design.digest,
            **self.core.counters(), "resent": self.resent,
            "dropped_before_start": self.dropped_before_start,
            "rejected": dict(self.burst.counts), **self.security_counters(),
            **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR on unauthenticated, foreign-writer
        or foreign-design messages; WARN on other rejections or predict-only steps."""
        last, bridged = self.core.last_k, self.core.kf.predict_only
        hostile = self.security_status()
        if hostile is not None:
            return hostile[0], f"step {last}; {hostile[1]}"
        if self.burst.total or bridged:
            return 1, (f"step {last}; rejected {self.burst.total}, predict-only {bridged}")
        return 0, f"step {last}"

"""The estimator node of the three-node set: the design's steady-state Kalman filter on
``sensor_voltages`` (:class:`blade_loop.estimator_stream.EstimatorStream`), publishing
``modal_estimate`` of every sensor step it accepts.

It subscribes to nothing else: the plant names the command it applied over the last period
in the sensor message. The fused controller (``lqr_node`` with ``topology:=fused``) runs the
same stream by a direct call instead of this node.
"""

from __future__ import annotations

from typing import Any

from blade_node_base.estimate import EstimatePublisher, estimator_stream
from blade_node_base.gate import OutputGate
from blade_node_base.node import LoopNode
from blade_node_base.wire import stamp_ns
from blade_ros import topics
from blade_ros.params import ParamSpec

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
        self.stream = estimator_stream(self)
        self.out = EstimatePublisher(self)
        self.in_codec = self.make_codec(spec)
        self.subscribe_pinned(spec, self._on_sensor)
        expected = int(self.values["expected_subscribers"])
        # sensor steps are filtered only once every expected subscriber matched
        self.gate: OutputGate[Any] = OutputGate(
            self, [(self.out.pub, 1 if expected < 0 else expected)], self._estimate)
        self.resent = 0  # estimates published again for a repeated sensor step

    def _on_sensor(self, data: bytes, info: dict[str, Any]) -> None:
        msg = self.admit(self.in_codec, topics.SENSOR_VOLTAGES.name, data, info)
        if msg is not None:
            self.gate.submit((msg, info))

    def _estimate(self, item: tuple[Any, dict[str, Any]]) -> None:
        msg, info = item
        k = int(msg.k)
        if self.stream.repeats(k):  # the plant asks again: the estimate may have been lost
            self.resent += 1
            self.out.publish(k, msg.header.stamp, self.stream)
            return
        if self.stream.accept(k, stamp_ns(msg.header.stamp), msg.us, int(msg.applied_k),
                              msg.applied_ua_dot) is not None:
            self.accepted(topics.SENSOR_VOLTAGES.name, info)
            self.out.publish(k, msg.header.stamp, self.stream)

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        return {
            "node": "estimator", "mode": self.mode, "design": self.design.digest,
            **self.stream.counters(), "resent": self.resent,
            "dropped_before_start": self.gate.dropped,
            "rejected": dict(self.rejections.counts), **self.security_counters(),
            **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR on unauthenticated, foreign-writer
        or foreign-design messages; WARN on other rejections or predict-only steps."""
        last, bridged = self.stream.last_k, self.stream.kf.predict_only
        hostile = self.security_status()
        if hostile is not None:
            return hostile[0], f"step {last}; {hostile[1]}"
        if self.rejections.total or bridged:
            return 1, (f"step {last}; rejected {self.rejections.total}, predict-only {bridged}")
        return 0, f"step {last}"

"""The estimator node: the design's steady-state Kalman filter
(:class:`blade_model.closed_loop.KalmanEstimator`) on ``sensor_voltages`` and ``actuator_command``.

For sensor step k the filter predicts with the command the plant applied over [k-1, k) — the
plant names it in the sensor message's ``header.frame_id`` (``applied=j``, see
:mod:`blade_node_base.wire`) and this node looks it up among the commands it received — then
updates with us_k and publishes ``modal_estimate`` of step k.

- A sensor message waits (in order) until its command j has arrived; if j never comes (a later
  command arrived, or ``command_wait`` seconds passed) the nearest older command is used and
  the step is counted as ``command_unknown``.
- Missing sensor steps (a gap in k) are bridged by predict-only steps, counted.
- Malformed messages (wrong length, NaN/Inf, a step index from the past or a jump beyond
  ``max_step_jump``, an unreadable frame_id) are rejected, counted per reason and logged
  once per burst; a message of another design stops the node (design mismatch).
"""

from __future__ import annotations

import collections
import time
from typing import Any

import numpy as np

from blade_model.closed_loop import KalmanEstimator
from blade_node_base.node import LoopNode
from blade_node_base.wire import f64, format_frame, parse_frame, pub_options, sub_options, sub_qos
from blade_ros import topics
from blade_ros.params import ParamSpec

__all__ = ["ESTIMATOR_PARAMETERS", "EstimatorNode"]

ESTIMATOR_PARAMETERS: dict[str, ParamSpec] = {
    "expected_subscribers": ParamSpec(-1, "matched modal_estimate subscriptions to wait for "
                                      "before the first estimate (-1: 1, the lqr; +1 for a "
                                      "recorder)"),
    "command_wait": ParamSpec(0.5, "seconds a sensor message waits for the command the plant "
                              "applied before the nearest older command is used (counted)"),
}


class _Pending:
    __slots__ = ("applied", "arrived", "k", "stamp", "us")

    def __init__(self, k: int, us: np.ndarray[Any, Any], applied: int, stamp: Any) -> None:
        self.k, self.us, self.applied, self.stamp = k, us, applied, stamp
        self.arrived = time.monotonic()


class EstimatorNode(LoopNode):
    """The estimator node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "estimator", **kwargs: Any) -> None:
        super().__init__(name, ESTIMATOR_PARAMETERS, context=context,
                         **kwargs)
        ActuatorCommand = topics.message_class(topics.ACTUATOR_COMMAND.type_name)
        ModalEstimate = topics.message_class(topics.MODAL_ESTIMATE.type_name)
        SensorVoltages = topics.message_class(topics.SENSOR_VOLTAGES.type_name)

        des = self.design
        ad, bd, c, m = (des.array(n) for n in ("Ad", "Bd", "C", "M"))
        self.kf = KalmanEstimator(ad, bd, c, m, float(np.trace(des.array("P_post"))))
        self.n_s, self.n_act, self.n_x = c.shape[0], bd.shape[1], ad.shape[0]
        self.d = des.params.delay_steps
        self.command_wait = float(self.values["command_wait"])
        self.msg_cls = ModalEstimate
        self.pub = self.create_publisher(ModalEstimate, topics.MODAL_ESTIMATE.name,
                                         topics.qos_profile(topics.MODAL_ESTIMATE.qos),
                                         **pub_options())
        self.create_subscription(SensorVoltages, topics.SENSOR_VOLTAGES.name, self._on_sensor,
                                 sub_qos(topics.SENSOR_VOLTAGES, self.mode, 1), **sub_options())
        self.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND.name,
                                 self._on_command,
                                 sub_qos(topics.ACTUATOR_COMMAND, self.mode, 10), **sub_options())
        self.create_timer(0.02, self._process, clock=self.steady)
        self._frame = format_frame(des.digest)
        self.cmds: dict[int, np.ndarray[Any, Any]] = {}
        self.pending: collections.deque[_Pending] = collections.deque()
        self.last_seen: int | None = None  # newest accepted sensor step (pending included)
        self.last_k: int | None = None  # newest processed sensor step
        self.last_cmd: int | None = None
        self.estimates = 0
        self.command_unknown = 0
        expected = int(self.values["expected_subscribers"])
        self.expected = 1 if expected < 0 else expected
        self.ready = self.expected == 0

    # -- inputs ----------------------------------------------------------------------------
    def _on_sensor(self, msg: Any) -> None:
        try:
            digest, applied = parse_frame(msg.header.frame_id)
        except ValueError as exc:
            self.burst.reject("malformed_frame", f"sensor_voltages k={msg.k}: frame_id "
                              f"{msg.header.frame_id!r}: {exc}")
            return
        k = int(msg.k)
        us = self.accept_vector(topics.SENSOR_VOLTAGES.name, digest, k, msg.us, self.n_s, "us")
        if us is None:
            return
        if applied is None:
            self.burst.reject("malformed_frame", f"sensor_voltages k={k}: frame_id without "
                              "the applied command index")
            return
        if not self.step_in_order("sensor_voltages", k, self.last_seen):
            return
        self.last_seen = k
        self.pending.append(_Pending(k, us, applied, msg.header.stamp))
        self._process()

    def _on_command(self, msg: Any) -> None:
        k = int(msg.k)
        rate = self.accept_vector(topics.ACTUATOR_COMMAND.name, msg.header.frame_id, k,
                                  msg.ua_dot, self.n_act, "ua_dot")
        if rate is None:
            return
        if not self.step_in_order("actuator_command", k, self.last_cmd):
            return
        self.last_cmd = k
        self.cmds[k] = rate
        self._process()

    # -- filter ----------------------------------------------------------------------------
    def _command(self, j: int) -> np.ndarray[Any, Any]:
        if j < 0:
            return np.zeros(self.n_act)
        got = self.cmds.get(j)
        if got is not None:
            return got
        older = [i for i in self.cmds if i < j]
        return self.cmds[max(older)] if older else np.zeros(self.n_act)

    def _process(self) -> None:
        """Run the filter on every pending sensor step whose applied command is known."""
        if not self.ready:  # publish nothing before every expected subscriber matched
            if self.pub.get_subscription_count() < self.expected:
                return
            self.ready = True
        while self.pending:
            p = self.pending[0]
            if self.kf.started and p.applied >= 0 and p.applied not in self.cmds:
                newer = self.last_cmd is not None and self.last_cmd > p.applied
                if not newer and time.monotonic() - p.arrived < self.command_wait:
                    return
                self.command_unknown += 1
            self.pending.popleft()
            if self.last_k is not None:
                for m in range(self.last_k + 1, p.k):  # missing steps: predict only
                    self.kf.step(None, self._command(m - 1 - self.d))
            x = self.kf.step(p.us, self._command(p.applied))
            self.last_k = p.k
            self._publish(p, x)
            for old in [i for i in self.cmds if i < p.applied - 8]:
                del self.cmds[old]

    def _publish(self, p: _Pending, x: np.ndarray[Any, Any]) -> None:
        m = self.msg_cls()
        m.header.stamp = p.stamp
        m.header.frame_id = self._frame
        m.k = p.k
        m.x_hat = f64(x)
        m.innovation_norm = float(self.kf.innovation_norm)
        m.covariance_trace = float(self.kf.covariance_trace)
        self.pub.publish(m)
        self.estimates += 1

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        return {
            "node": "estimator", "mode": self.mode, "design": self.design.digest,
            "estimates": self.estimates, "last_step": self.last_k,
            "predict_only": self.kf.predict_only, "command_unknown": self.command_unknown,
            "pending": len(self.pending), "innovation_norm": self.kf.innovation_norm,
            "rejected": dict(self.burst.counts), **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): WARN on rejected messages, predict-only
        steps or unknown commands."""
        if self.burst.total or self.kf.predict_only or self.command_unknown:
            return 1, (f"step {self.last_k}; rejected {self.burst.total}, predict-only "
                       f"{self.kf.predict_only}, command unknown {self.command_unknown}")
        return 0, f"step {self.last_k}"

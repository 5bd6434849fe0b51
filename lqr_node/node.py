"""The LQR node: the loop layer's controller (:class:`blade_loop.controller_step.ControllerStep`:
``u̇a_k = −K [x̂_k; commands in flight]`` with rate and voltage limits, the watchdog, the
stability monitor and the dither) behind the loop topics.

Two topologies (parameter ``topology``):

- ``three-node``: ``modal_estimate`` of step k from the estimator node → ``actuator_command``
  of step k;
- ``fused`` (the *fused controller*, :class:`blade_loop.controller_step.FusedController`):
  this node subscribes to ``sensor_voltages`` and runs the estimator's stream itself — one
  hop less per step and one process less; ``modal_estimate`` is still published when someone
  subscribes (a recorder).

Steps without their estimate are decided on this node's own steady timers: in realtime a
timer of ``watchdog_periods`` + 1 periods, reset by every input (no wake-up while inputs
flow), then one of one period while they are missing, as long as the plant is in the graph;
in lockstep (three-node) a 10 ms check of ``estimate_timeout``, for a step the plant has
reached (its ``/clock`` under ``use_sim_time``, else its presence in the graph).

With a dither (``dither_amplitude`` > 0) the dither of each command goes out after it, off its
critical path, on ``dither`` (same k and stamp; ``ua`` the dither voltage, ``ua_dot`` its rate).
A tripped stability monitor re-arms on an authenticated operator request (``blade rearm``).
"""

from __future__ import annotations

import time
from typing import Any

from blade_loop.controller_step import ControllerStep, FusedController, Outcome, Reply
from blade_loop.sequence import step_time_ns
from blade_model.dither import Dither, DitherSpec
from blade_model.feedback import LqrController, StabilityMonitor
from blade_model.names import TOPOLOGIES
from blade_node_base.dither import DITHER_PARAMETERS, dither_from_parameters
from blade_node_base.errors import NodeConfigError
from blade_node_base.estimate import EstimatePublisher, estimator_stream
from blade_node_base.gate import OutputGate
from blade_node_base.node import LoopNode
from blade_node_base.requests import OperatorRequests
from blade_node_base.wire import header_at, header_with, pub_options, stamp_ns
from blade_ros import topics
from blade_ros.params import ParamSpec

__all__ = ["LQR_PARAMETERS", "LqrNode"]

LQR_PARAMETERS: dict[str, ParamSpec] = {
    "topology": ParamSpec("three-node", "three-node: estimates from the estimator node; fused: "
                          "this node filters sensor_voltages itself (the estimator's stream, "
                          "called directly)"),
    "rate_limit": ParamSpec(1.0e6, "largest commanded voltage rate |ua_dot| (V/s)"),
    "watchdog_periods": ParamSpec(5, "control periods without a fresh estimate that trip "
                                  "the watchdog"),
    "watchdog_hold_periods": ParamSpec(50, "periods the watchdog holds ua before the decay"),
    "watchdog_decay_rate": ParamSpec(500.0, "rate at which the watchdog ramps ua to 0 V (V/s)"),
    "expected_subscribers": ParamSpec(-1, "matched actuator_command subscriptions to wait "
                                      "for before the first command (-1: 1, the plant; +1 "
                                      "for a recorder process)"),
    "estimate_timeout": ParamSpec(2.0, "lockstep, three-node: wall-clock seconds to wait for "
                                  "estimate k+1 after command k before deciding without it "
                                  "(counted: the run is then DEGRADED, naming the steps)"),
    "monitor_window": ParamSpec(100, "stability monitor: steps per window of the innovation "
                                "energy"),
    "monitor_ratio": ParamSpec(6.0, "stability monitor: trip when a window's innovation energy "
                               "exceeds this multiple of the run's reference"),
    "monitor_hold": ParamSpec(3, "stability monitor: consecutive windows over the ratio that "
                              "trip it"),
    **DITHER_PARAMETERS,
    "expected_dither_subscribers": ParamSpec(0, "matched dither subscriptions (a recorder) to "
                                             "wait for before the first command"),
}


class LqrNode(LoopNode):
    """The LQR node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "lqr", **kwargs: Any) -> None:
        super().__init__(name, LQR_PARAMETERS, context=context, **kwargs)
        v, des = self.values, self.design
        self.topology = str(v["topology"])
        if self.topology not in TOPOLOGIES:
            msg = (f"parameter topology={self.topology!r}: expected one of "
                   f"{', '.join(TOPOLOGIES)}")
            raise NodeConfigError(msg)
        self.step = self._controller(v)
        self.dither_spec = self.step.ctl.dither.spec if self.step.ctl.dither else DitherSpec()
        self.requests = OperatorRequests(self, {"rearm": self._rearm})
        cls = topics.message_class(topics.ACTUATOR_COMMAND.type_name)
        self.pub = self.create_publisher(cls, topics.ACTUATOR_COMMAND.name,
                                         topics.loop_qos(topics.ACTUATOR_COMMAND, self.mode),
                                         **pub_options())
        self.codec = self.make_codec(topics.ACTUATOR_COMMAND, self.pub)
        # The dither's own topic, only when it is on (off: no endpoint at all).
        self.dither_pub: Any = None
        if self.step.ctl.dither is not None:
            self.dither_pub = self.create_publisher(
                cls, topics.DITHER.name, topics.loop_qos(topics.DITHER, self.mode),
                **pub_options())
            self.dither_codec = self.make_codec(topics.DITHER, self.dither_pub)
        self.dither_messages = 0
        self.fused: FusedController | None = None
        self.est_out: EstimatePublisher | None = None
        if self.topology == "fused":
            self.fused = FusedController(estimator_stream(self), self.step)
            self.est_out = EstimatePublisher(self)
            spec, callback = topics.SENSOR_VOLTAGES, self._on_sensor
        else:
            self.step.sequence = self.sequence(topics.MODAL_ESTIMATE.name)
            spec, callback = topics.MODAL_ESTIMATE, self._on_estimate
        self.in_codec = self.make_codec(spec)
        self.in_topic = spec.name
        self.in_sub = self.subscribe_pinned(spec, callback)
        self._wd_timer: Any = None
        self._step_timer: Any = None
        periods = self.step.watchdog.periods
        if self.mode == "realtime":
            self._wd_timer = self.create_timer((periods + 1) * des.dt, self._watch_realtime,
                                               clock=self.steady)
            self._step_timer = self.create_timer(des.dt, self._watch_realtime,
                                                 clock=self.steady)
            self._step_timer.cancel()
        elif self.topology == "three-node":
            self.create_timer(0.01, self._watch_lockstep, clock=self.steady)
        self.last_command = b""
        self.resent = 0  # commands published again for a repeated step
        expected = int(v["expected_subscribers"])
        needs = [(self.pub, 1 if expected < 0 else expected)]
        if self.dither_pub is not None:
            needs.append((self.dither_pub, int(v["expected_dither_subscribers"])))
        # commands (and their dither messages) decided before every subscriber matched
        self.gate: OutputGate[tuple[bytes, bytes | None]] = OutputGate(self, needs,
                                                                        self._send)

    def _controller(self, v: dict[str, Any]) -> ControllerStep:
        des = self.design
        gain = des.array("K")
        d, n_x = des.params.delay_steps, des.array("Ad").shape[0]
        if gain.shape[1] != n_x + d * gain.shape[0]:
            msg = (f"design {des.source}: K has {gain.shape[1]} columns, expected "
                   f"{n_x} + {d} x {gain.shape[0]} for delay_steps={d}")
            raise NodeConfigError(msg)
        if des.blade.actuators is None:
            msg = f"design {des.source}: the blade has no actuators"
            raise NodeConfigError(msg)
        watchdog = self.make_watchdog("watchdog_periods", "watchdog_hold_periods",
                                      "watchdog_decay_rate")
        spec = dither_from_parameters(v, des.dt, gain.shape[0])
        dither = None if spec is None else Dither(spec, gain.shape[0], des.dt)
        ctl = LqrController(gain, des.dt, des.blade.actuators.max_voltage,
                            float(v["rate_limit"]), watchdog, delay_steps=d, dither=dither)
        monitor = StabilityMonitor(int(v["monitor_window"]), float(v["monitor_ratio"]),
                                   int(v["monitor_hold"]))
        if monitor.window < 1 or monitor.ratio <= 1 or monitor.hold < 1:
            msg = (f"parameters monitor_window={monitor.window}, monitor_ratio="
                   f"{monitor.ratio:g}, monitor_hold={monitor.hold}: expected >= 1, > 1, >= 1")
            raise NodeConfigError(msg)
        return ControllerStep(ctl, monitor, estimate_timeout=float(v["estimate_timeout"]),
                              log=self.log, on_change=self.publish_diagnostics)

    # -- inputs ----------------------------------------------------------------------------
    def _on_sensor(self, data: bytes, info: dict[str, Any]) -> None:
        """Fused controller: filter sensor step k, then decide command k."""
        msg = self.admit(self.in_codec, self.in_topic, data, info)
        if msg is None or self.fused is None:
            return
        k, stamp = int(msg.k), msg.header.stamp
        out = self.fused.on_sensor(k, stamp_ns(stamp), msg.us, int(msg.applied_k),
                                   msg.applied_ua_dot, time.monotonic())
        self._outcome(k, stamp, out, info)
        if out is not None and out is not Reply.REPEAT and self.est_out is not None \
                and self.est_out.pub.get_subscription_count():  # after the command
            self.est_out.publish(k, stamp, self.fused.stream)

    def _on_estimate(self, data: bytes, info: dict[str, Any]) -> None:
        msg = self.admit(self.in_codec, self.in_topic, data, info)
        if msg is None:
            return
        k, stamp = int(msg.k), msg.header.stamp
        self._outcome(k, stamp, self.step.on_estimate(k, stamp_ns(stamp), msg.x_hat,
                                                      float(msg.innovation_norm),
                                                      time.monotonic()), info)

    def _outcome(self, k: int, stamp: Any, out: Outcome, info: dict[str, Any]) -> None:
        if out is None:
            return
        self.accepted(self.in_topic, info)
        if out is Reply.REPEAT:  # the plant asked again: the command may have been lost
            if self.gate.open:
                self.pub.publish(self.last_command)
                self.resent += 1
            return
        if self._wd_timer is not None:  # an estimate came: the watchdog's timers restart
            self._wd_timer.reset()
            if not self._step_timer.is_canceled():
                self._step_timer.cancel()
        if out is not Reply.LATE:
            self._publish(k, header_with(stamp), out)

    def _rearm(self) -> str:
        return "" if self.step.rearm() else "the stability monitor is not tripped"

    # -- steps without their estimate ------------------------------------------------------
    def _watch_realtime(self) -> None:
        ks = self.step.overdue_realtime(time.monotonic())
        if ks is None:
            return
        if not self._plant_present():
            self._step_timer.cancel()
            return  # the plant finished or left: nobody applies these steps
        if self._step_timer.is_canceled():
            self._step_timer.reset()
        for k in ks:
            self._without_estimate(k)

    def _watch_lockstep(self) -> None:
        # (A SIGKILLed estimator stays in the DDS graph until its lease expires, seconds:
        # the timeout is what catches it.)
        k = self.step.overdue_lockstep(time.monotonic(),
                                       lambda: self.in_sub.get_publisher_count() == 0)
        if k is not None and self._plant_reached(k):
            self._without_estimate(k)

    def _without_estimate(self, k: int) -> None:
        now = time.monotonic()
        rate = (self.fused.without_estimate(k, now) if self.fused is not None
                else self.step.without_estimate(k, now))
        t_ns = step_time_ns(k, self.design.dt) if self.mode == "lockstep" else time.time_ns()
        self._publish(k, header_at(t_ns), rate)

    def _plant_reached(self, k: int) -> bool:
        """Lockstep: whether the plant has published step ``k`` and waits for its command:
        under ``use_sim_time`` its ``/clock`` shows k dt (never a step not reached, nor one
        after its last); without, only the graph can tell (the plant is present — a graph
        update can lag a finished plant by a fraction of a second)."""
        if bool(self.get_parameter("use_sim_time").value):
            return self.get_clock().now().nanoseconds >= step_time_ns(k, self.design.dt)
        return self._plant_present()

    def _plant_present(self) -> bool:
        """A publisher of ``sensor_voltages`` is in the graph (the plant removes it when it
        finishes)."""
        return self.count_publishers(topics.SENSOR_VOLTAGES.name) > 0

    # -- output ----------------------------------------------------------------------------
    def _publish(self, k: int, header: dict[str, Any], rate: Any) -> None:
        data = self.codec.encode({"header": header, "k": k, "ua_dot": rate,
                                  "ua": self.step.ctl.ua, "design": self.design.digest})
        self.last_command = data
        if not self.gate.open:
            self.gate.submit((data, self._dither(k, header)))
            return
        self.pub.publish(data)
        if self.dither_pub is not None:  # after the command: off its critical path
            self._send_dither(self._dither(k, header))

    def _dither(self, k: int, header: dict[str, Any]) -> bytes | None:
        """The ``dither`` message of the newest command (step ``k``), None without a dither."""
        if self.dither_pub is None:
            return None
        ctl = self.step.ctl
        data: bytes = self.dither_codec.encode({
            "header": header, "k": k, "ua_dot": ctl.dither_rate, "ua": ctl.dither_voltage,
            "design": self.design.digest})
        return data

    def _send(self, item: tuple[bytes, bytes | None]) -> None:
        self.pub.publish(item[0])
        self._send_dither(item[1])

    def _send_dither(self, data: bytes | None) -> None:
        if data is not None:
            self.dither_pub.publish(data)
            self.dither_messages += 1

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        s = self.dither_spec
        stream = {} if self.fused is None else self.fused.stream.counters()
        return {
            "node": "lqr", "mode": self.mode, "design": self.design.digest,
            "topology": self.topology, **{"estimator_" + k: v for k, v in stream.items()},
            **self.step.counters(), "resent": self.resent,
            "dropped_before_start": self.gate.dropped,
            "dither_on": self.step.ctl.dither is not None, "dither": s.describe(),
            "dither_amplitude": s.amplitude, "dither_f_lo": s.f_lo, "dither_f_hi": s.f_hi,
            "dither_tilt": s.tilt, "dither_seed": s.seed, "dither_messages": self.dither_messages,
            **self.requests.counters(), "rejected": dict(self.rejections.counts),
            **self.security_counters(), **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message) (`ControllerStep.status`)."""
        return self.step.status(self.rejections.total, self.security_status())

"""The LQR node: ``u̇a_k = −K [x̂_k; commands in flight]`` with rate and voltage limits and the
watchdog (:class:`blade_model.closed_loop.LqrController`,
:class:`blade_model.closed_loop.Watchdog`).

It publishes ``actuator_command`` of step k when ``modal_estimate`` of step k arrives. It also
reads the step index of every ``sensor_voltages`` message (header only, not deserialized) so
it knows which step the plant is at when estimates stop:

- **realtime**: when sensor step k arrives and the newest estimate is more than
  ``watchdog_periods`` steps old, the command of step k is decided at once (the watchdog trips:
  zero rate, hold ua for ``watchdog_hold_periods``, then ramp ua to 0 V at
  ``watchdog_decay_rate``);
- **lockstep**: the plant waits for command k, so when estimate k has not come
  ``estimate_timeout`` wall-clock seconds after sensor k (or no estimator is in the graph any
  more; before the first estimate only the latter) the step is decided without it: from the
  last estimate while it is at most ``watchdog_periods`` steps old (counted as
  ``stale_commands``), else by the watchdog.

The watchdog reports its trips and recoveries on ``diagnostics`` at once; estimates returning
reset it (closed-loop control resumes). Malformed estimates (wrong length, NaN/Inf, a step
from the past or a step already decided) are rejected, counted, logged once per burst.

The stability monitor (:class:`blade_model.closed_loop.StabilityMonitor`) watches the
innovation energy the estimator reports with each estimate; on sustained growth it trips to
the same safe state, reports ERROR on ``diagnostics`` and stays tripped until
``monitor_reset`` is set to true.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from blade_model.closed_loop import LqrController, StabilityMonitor, Watchdog
from blade_node_base.errors import NodeConfigError
from blade_node_base.node import LoopNode
from blade_node_base.wire import (
    f64,
    format_frame,
    parse_frame,
    peek_header,
    pub_options,
    sub_options,
    sub_qos,
)
from blade_ros import topics
from blade_ros.params import ParamSpec

__all__ = ["LQR_PARAMETERS", "LqrNode"]

LQR_PARAMETERS: dict[str, ParamSpec] = {
    "rate_limit": ParamSpec(1.0e6, "largest commanded voltage rate |ua_dot| (V/s)"),
    "watchdog_periods": ParamSpec(5, "control periods without a fresh estimate that trip "
                                  "the watchdog"),
    "watchdog_hold_periods": ParamSpec(50, "periods the watchdog holds ua before the decay"),
    "watchdog_decay_rate": ParamSpec(500.0, "rate at which the watchdog ramps ua to 0 V (V/s)"),
    "expected_subscribers": ParamSpec(-1, "matched actuator_command subscriptions to wait "
                                      "for before the first command (-1: 2, plant and "
                                      "estimator; +1 for a recorder)"),
    "estimate_timeout": ParamSpec(0.5, "lockstep: wall-clock seconds to wait for estimate k "
                                  "after sensor step k before deciding without it"),
    "monitor_window": ParamSpec(100, "stability monitor: steps per window of the innovation "
                                "energy"),
    "monitor_ratio": ParamSpec(6.0, "stability monitor: trip when a window's innovation energy "
                               "exceeds this multiple of the run's reference"),
    "monitor_hold": ParamSpec(3, "stability monitor: consecutive windows over the ratio that "
                              "trip it"),
    "monitor_reset": ParamSpec(False, "set to true to re-arm a tripped stability monitor (the "
                               "loop closes again; the reference is learnt anew)"),
}


class LqrNode(LoopNode):
    """The LQR node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "lqr", **kwargs: Any) -> None:
        super().__init__(name, LQR_PARAMETERS, context=context, **kwargs)
        ActuatorCommand = topics.message_class(topics.ACTUATOR_COMMAND.type_name)
        ModalEstimate = topics.message_class(topics.MODAL_ESTIMATE.type_name)
        SensorVoltages = topics.message_class(topics.SENSOR_VOLTAGES.type_name)

        v = self.values
        des = self.design
        gain = des.array("K")
        self.d = des.params.delay_steps
        self.n_x = des.array("Ad").shape[0]
        self.n_act = gain.shape[0]
        if gain.shape[1] != self.n_x + self.d * self.n_act:
            msg = (f"design {des.source}: K has {gain.shape[1]} columns, expected "
                   f"{self.n_x} + {self.d} x {self.n_act} for delay_steps={self.d}")
            raise NodeConfigError(msg)
        if des.blade.actuators is None:
            msg = f"design {des.source}: the blade has no actuators"
            raise NodeConfigError(msg)
        periods = int(v["watchdog_periods"])
        if periods < 1:
            msg = f"parameter watchdog_periods={periods}: must be >= 1"
            raise NodeConfigError(msg)
        self.watchdog = Watchdog(periods, int(v["watchdog_hold_periods"]),
                                 float(v["watchdog_decay_rate"]))
        self.ctl = LqrController(gain, des.dt, des.blade.actuators.max_voltage,
                                 float(v["rate_limit"]), self.watchdog, delay_steps=self.d)
        self.timeout = float(v["estimate_timeout"])
        self.monitor = StabilityMonitor(int(v["monitor_window"]), float(v["monitor_ratio"]),
                                        int(v["monitor_hold"]))
        if self.monitor.window < 1 or self.monitor.ratio <= 1 or self.monitor.hold < 1:
            msg = (f"parameters monitor_window={self.monitor.window}, monitor_ratio="
                   f"{self.monitor.ratio:g}, monitor_hold={self.monitor.hold}: expected >= 1, "
                   "> 1, >= 1")
            raise NodeConfigError(msg)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.msg_cls = ActuatorCommand
        self.pub = self.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND.name,
                                         topics.qos_profile(topics.ACTUATOR_COMMAND.qos),
                                         **pub_options())
        self.est_sub = self.create_subscription(
            ModalEstimate, topics.MODAL_ESTIMATE.name, self._on_estimate,
            sub_qos(topics.MODAL_ESTIMATE, self.mode, 1), **sub_options())
        self.create_subscription(SensorVoltages, topics.SENSOR_VOLTAGES.name, self._on_sensor,
                                 sub_qos(topics.SENSOR_VOLTAGES, self.mode, 1), raw=True,
                                 **sub_options())
        self.create_timer(0.01, self._check_pending, clock=self.steady)
        self._frame = format_frame(des.digest)
        self.pending: dict[int, tuple[Any, float]] = {}  # lockstep: step -> (stamp, since)
        self.first_sensor: int | None = None
        self.last_sensor: int | None = None
        self.last_est: int | None = None
        self.last_x: np.ndarray[Any, Any] | None = None
        self.decided = -1  # newest step a command was published for
        self.commands = 0
        self.stale_commands = 0
        self.fallback_commands = 0
        self.late_estimates = 0
        expected = int(v["expected_subscribers"])
        self.expected = 2 if expected < 0 else expected
        self.held: list[Any] = []  # commands computed before every subscriber matched
        self.trip_steps: list[int] = []
        self.recover_steps: list[int] = []

    # -- inputs ----------------------------------------------------------------------------
    def _on_sensor(self, data: bytes) -> None:
        try:
            stamp_ns, frame, k = peek_header(data)
            digest, _ = parse_frame(frame)
        except ValueError as exc:
            self.burst.reject("malformed_frame", f"sensor_voltages: {exc}")
            return
        self.check_digest(digest, topics.SENSOR_VOLTAGES.name)
        if not self.step_in_order("sensor_voltages", k, self.last_sensor):
            return
        if self.last_sensor is None:
            self.first_sensor = k
        self.last_sensor = k
        if k <= self.decided:
            return
        from builtin_interfaces.msg import Time  # type: ignore[import-untyped]

        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        stamp = Time(sec=sec, nanosec=nsec)
        if self.mode == "realtime":
            if k - self._reference() > self.watchdog.periods:
                self._decide_without_estimate(k, stamp)
        else:
            self.pending[k] = (stamp, time.monotonic())

    def _reference(self) -> int:
        """Step of the newest estimate (before the first one: the first sensor step - 1)."""
        if self.last_est is not None:
            return self.last_est
        return (self.first_sensor if self.first_sensor is not None else 0) - 1

    def _on_estimate(self, msg: Any) -> None:
        k = int(msg.k)
        x = self.accept_vector(topics.MODAL_ESTIMATE.name, msg.header.frame_id, k, msg.x_hat,
                               self.n_x, "x_hat")
        if x is None:
            return
        if not self.step_in_order("modal_estimate", k, self.last_est):
            return
        self.last_est = k
        self.last_x = x
        if k <= self.decided:
            self.late_estimates += 1  # its step was already decided without it
            return
        self._watch(self.watchdog.check(k, k), k)
        was = self.monitor.tripped
        if self.monitor.update(k, float(msg.innovation_norm)):
            if not was:
                self._monitor_tripped(k)
            rate = self.ctl.fallback(self.monitor.since_trip)
        else:
            rate = self.ctl.command(x)
        self.pending.pop(k, None)
        self._publish(k, msg.header.stamp, rate)

    def _monitor_tripped(self, k: int) -> None:
        self.log.error(
            f"stability monitor tripped at step {k}: the innovation energy grew past "
            f"{self.monitor.ratio:g} x its reference for {self.monitor.hold} windows of "
            f"{self.monitor.window} steps (sustained growth: the loop is going unstable); "
            f"safe state: zero rate, hold ua {self.watchdog.hold_periods} periods, then decay "
            f"at {self.watchdog.decay_rate:g} V/s; set monitor_reset:=true to re-arm")
        self.publish_diagnostics()

    def _on_parameters(self, params: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]

        for p in params:
            if p.name == "monitor_reset" and p.value is True and self.monitor.tripped:
                self.monitor.reset()
                self.log.warning("stability monitor re-armed (monitor_reset): closing the "
                                 "loop again")
        return SetParametersResult(successful=True)

    # -- decisions -------------------------------------------------------------------------
    def _check_pending(self) -> None:
        """Release held commands; lockstep: decide the steps whose estimate is overdue."""
        if self.held:
            self._release()
        if not self.pending:
            return
        now = time.monotonic()
        gone = self.est_sub.get_publisher_count() == 0
        if self.last_est is None and not gone:
            # Start-up: the estimator is in the graph but holds its first estimate until its
            # subscribers (a recorder) have matched, which can take a second or two; deciding
            # step 0 without it would make a lockstep run depend on discovery timing. The
            # plant's step_timeout bounds the wait.
            return
        for k in sorted(self.pending):
            stamp, since = self.pending[k]
            if gone or now - since > self.timeout:
                del self.pending[k]
                if k > self.decided:
                    self._decide_without_estimate(k, stamp)

    def _decide_without_estimate(self, k: int, stamp: Any) -> None:
        tripped = self.watchdog.check(k, self._reference())
        self._watch(tripped, k)
        if self.monitor.tripped:
            rate = self.ctl.fallback(self.monitor.since_trip)
            self.fallback_commands += 1
        elif tripped or self.last_x is None:
            rate = self.ctl.fallback()
            self.fallback_commands += 1
        else:
            rate = self.ctl.command(self.last_x)
            self.stale_commands += 1
        self._publish(k, stamp, rate)

    def _watch(self, tripped: bool, k: int) -> None:
        was = len(self.trip_steps) > len(self.recover_steps)
        if tripped and not was:
            self.trip_steps.append(k)
            self.log.warning(
                f"watchdog tripped at step {k}: no estimate since step {self._reference()} "
                f"(> {self.watchdog.periods} periods); zero rate, hold ua "
                f"{self.watchdog.hold_periods} periods, then decay at "
                f"{self.watchdog.decay_rate:g} V/s")
            self.publish_diagnostics()
        elif was and not tripped:
            self.recover_steps.append(k)
            self.log.info(f"watchdog recovered at step {k}: estimates are back")
            self.publish_diagnostics()

    def _publish(self, k: int, stamp: Any, rate: np.ndarray[Any, Any]) -> None:
        m = self.msg_cls()
        m.header.stamp = stamp
        m.header.frame_id = self._frame
        m.k = k
        m.ua_dot = f64(rate)
        m.ua = f64(self.ctl.ua)
        self.decided = k
        self.commands += 1
        self.held.append(m)
        self._release()

    def _release(self) -> None:
        """Publish the held commands once every expected subscriber has matched."""
        if self.expected and self.pub.get_subscription_count() < self.expected:
            return
        self.expected = 0
        for m in self.held:
            self.pub.publish(m)
        self.held.clear()

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        return {
            "node": "lqr", "mode": self.mode, "design": self.design.digest,
            "commands": self.commands, "last_step": self.decided,
            "watchdog_tripped": self.watchdog.tripped, "watchdog_trips": self.watchdog.trips,
            "trip_steps": self.trip_steps, "recover_steps": self.recover_steps,
            "stale_commands": self.stale_commands, "fallback_commands": self.fallback_commands,
            "late_estimates": self.late_estimates, "rate_limited": self.ctl.rate_limited,
            "voltage_limited": self.ctl.voltage_limited,
            "monitor_tripped": self.monitor.tripped, "monitor_trips": self.monitor.trips,
            "monitor_trip_step": self.monitor.trip_step,
            "monitor_max_ratio": self.monitor.max_ratio,
            "max_abs_ua": float(np.abs(self.ctl.ua).max()),
            "rejected": dict(self.burst.counts), **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR while the stability monitor is
        tripped, WARN while the watchdog is tripped or on rejected estimates."""
        if self.monitor.tripped:
            return 2, (f"STABILITY MONITOR tripped at step {self.monitor.trip_step}: sustained "
                       f"growth; safe state (zero rate / ua decay), step {self.decided}; set "
                       "monitor_reset:=true to re-arm")
        if self.watchdog.tripped:
            return 1, (f"WATCHDOG: no fresh estimate since step {self._reference()}; "
                       f"commanding zero rate / ua decay (step {self.decided})")
        if self.burst.total:
            return 1, f"step {self.decided}; {self.burst.total} rejected estimates"
        return 0, f"closed loop, step {self.decided}"

"""The LQR node: ``u̇a_k = −K [x̂_k; commands in flight]`` with rate and voltage limits and the
watchdog (:class:`blade_model.feedback.LqrController`,
:class:`blade_model.feedback.Watchdog`).

Two topologies (parameter ``estimator``):

- ``external`` (the three-node set): ``modal_estimate`` of step k from the estimator node
  → ``actuator_command`` of step k;
- ``internal`` (the *fused controller*): this node subscribes to ``sensor_voltages`` and runs
  the estimator's code (:class:`estimator_node.core.EstimatorCore`) by a direct call — one
  hop less per step and one process less; ``modal_estimate`` is still published when someone
  subscribes (a recorder).

The watchdog runs on this node's own steady timer, independent of the messages it accepts:

- **realtime** (timer every period): when no estimate (or, fused, no sensor step) came for
  more than ``watchdog_periods`` periods, the steps the plant has reached since are decided
  at once by the watchdog (zero rate, hold ua for ``watchdog_hold_periods``, then ramp ua to
  0 V at ``watchdog_decay_rate``) — the plant's step is inferred from the wall clock;
- **lockstep** (three-node only): the plant waits for command k+1 after command k; when
  estimate k+1 has not come ``estimate_timeout`` seconds after command k (or no estimator is
  in the graph any more) the step is decided without it — from the last estimate while it is
  at most ``watchdog_periods`` steps old (``stale_commands``), else by the watchdog — as long
  as the plant is in the graph (it removes its sensor publisher when it finishes).

The watchdog reports its trips and recoveries on ``diagnostics`` at once; estimates returning
reset it (closed-loop control resumes). Malformed estimates (wrong length, NaN/Inf, a step
from the past or a step already decided) are rejected, counted, logged once per burst.

The stability monitor (:class:`blade_model.feedback.StabilityMonitor`) watches the
innovation energy of each estimate; on sustained growth it trips to the same safe state,
reports ERROR on ``diagnostics`` and stays tripped until ``monitor_reset`` is set to true.

The dither (``dither_amplitude`` > 0; off by default): a low-crest multisine
(:class:`blade_model.dither.Dither`, band ``dither_f_lo``–``dither_f_hi``, ``dither_tilt``,
phases from ``dither_seed``) added to command k (the safe state adds none), published after
the command, off its critical path, on ``dither`` (same k and stamp; ``ua`` the dither voltage d_k,
``ua_dot`` its rate): the input of a closed-loop identification.
"""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from blade_model.dither import Dither, DitherSpec
from blade_model.feedback import LqrController, StabilityMonitor
from blade_node_base.dither import DITHER_PARAMETERS, dither_from_parameters
from blade_node_base.errors import NodeConfigError
from blade_node_base.node import HELD_MAX, LoopNode
from blade_node_base.wire import header_with, pub_options
from blade_ros import topics
from blade_ros.params import ParamSpec

__all__ = ["ESTIMATOR_MODES", "LQR_PARAMETERS", "LqrNode"]

#: Values of the ``estimator`` parameter: the three-node set, or the fused controller.
ESTIMATOR_MODES = ("external", "internal")

LQR_PARAMETERS: dict[str, ParamSpec] = {
    "estimator": ParamSpec("external", "external: estimates from the estimator node "
                           "(three-node set); internal: the fused controller, this node "
                           "filters sensor_voltages itself (estimator_node's code, called "
                           "directly)"),
    "rate_limit": ParamSpec(1.0e6, "largest commanded voltage rate |ua_dot| (V/s)"),
    "watchdog_periods": ParamSpec(5, "control periods without a fresh estimate that trip "
                                  "the watchdog"),
    "watchdog_hold_periods": ParamSpec(50, "periods the watchdog holds ua before the decay"),
    "watchdog_decay_rate": ParamSpec(500.0, "rate at which the watchdog ramps ua to 0 V (V/s)"),
    "expected_subscribers": ParamSpec(-1, "matched actuator_command subscriptions to wait "
                                      "for before the first command (-1: 1, the plant; +1 "
                                      "for a recorder process)"),
    "estimate_timeout": ParamSpec(0.5, "lockstep, three-node: wall-clock seconds to wait for "
                                  "estimate k+1 after command k before deciding without it"),
    "monitor_window": ParamSpec(100, "stability monitor: steps per window of the innovation "
                                "energy"),
    "monitor_ratio": ParamSpec(6.0, "stability monitor: trip when a window's innovation energy "
                               "exceeds this multiple of the run's reference"),
    "monitor_hold": ParamSpec(3, "stability monitor: consecutive windows over the ratio that "
                              "trip it"),
    "monitor_reset": ParamSpec(False, "set to true to re-arm a tripped stability monitor (the "
                               "loop closes again; the reference is learnt anew)"),
    **DITHER_PARAMETERS,
    "expected_dither_subscribers": ParamSpec(0, "matched dither subscriptions (a recorder) to "
                                             "wait for before the first command"),
}

_CATCH_UP = 5  # realtime watchdog: most steps one timer tick decides


class LqrNode(LoopNode):
    """The LQR node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "lqr", **kwargs: Any) -> None:
        super().__init__(name, LQR_PARAMETERS, context=context, **kwargs)
        ActuatorCommand = topics.message_class(topics.ACTUATOR_COMMAND.type_name)

        v = self.values
        des = self.design
        gain = des.array("K")
        self.d = des.params.delay_steps
        self.dt = des.dt
        self.n_x = des.array("Ad").shape[0]
        self.n_act = gain.shape[0]
        if gain.shape[1] != self.n_x + self.d * self.n_act:
            msg = (f"design {des.source}: K has {gain.shape[1]} columns, expected "
                   f"{self.n_x} + {self.d} x {self.n_act} for delay_steps={self.d}")
            raise NodeConfigError(msg)
        if des.blade.actuators is None:
            msg = f"design {des.source}: the blade has no actuators"
            raise NodeConfigError(msg)
        self.topology = str(v["estimator"])
        if self.topology not in ESTIMATOR_MODES:
            msg = (f"parameter estimator={self.topology!r}: expected one of "
                   f"{', '.join(ESTIMATOR_MODES)}")
            raise NodeConfigError(msg)
        self.watchdog = self.make_watchdog("watchdog_periods", "watchdog_hold_periods",
                                           "watchdog_decay_rate")
        periods = self.watchdog.periods
        dspec = dither_from_parameters(v, self.dt, self.n_act)
        self.dither_spec = dspec if dspec is not None else DitherSpec()
        dither = None if dspec is None else Dither(dspec, self.n_act, self.dt)
        self.ctl = LqrController(gain, des.dt, des.blade.actuators.max_voltage,
                                 float(v["rate_limit"]), self.watchdog, delay_steps=self.d,
                                 dither=dither)
        self.timeout = float(v["estimate_timeout"])
        self.monitor = StabilityMonitor(int(v["monitor_window"]), float(v["monitor_ratio"]),
                                        int(v["monitor_hold"]))
        if self.monitor.window < 1 or self.monitor.ratio <= 1 or self.monitor.hold < 1:
            msg = (f"parameters monitor_window={self.monitor.window}, monitor_ratio="
                   f"{self.monitor.ratio:g}, monitor_hold={self.monitor.hold}: expected >= 1, "
                   "> 1, >= 1")
            raise NodeConfigError(msg)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.pub = self.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND.name,
                                         topics.loop_qos(topics.ACTUATOR_COMMAND, self.mode),
                                         **pub_options())
        self.core: Any = None
        self.est_out: Any = None
        self.codec = self.make_codec(topics.ACTUATOR_COMMAND)
        # The dither's own topic, only when it is on (off: no endpoint at all).
        self.dither_pub: Any = None
        self.dither_codec: Any = None
        if dither is not None:
            self.dither_pub = self.create_publisher(
                ActuatorCommand, topics.DITHER.name, topics.loop_qos(topics.DITHER, self.mode),
                **pub_options())
            self.dither_codec = self.make_codec(topics.DITHER)
        self.dither_messages = 0
        if self.topology == "internal":
            from estimator_node.core import EstimatePublisher, EstimatorCore

            self.core = EstimatorCore(self)
            self.est_out = EstimatePublisher(self)
            spec = topics.SENSOR_VOLTAGES
            callback = self._on_sensor
        else:
            spec = topics.MODAL_ESTIMATE
            callback = self._on_estimate
        self.in_codec = self.make_codec(spec)
        self.in_topic = spec.name
        self.in_sub = self.input(spec, callback)
        # Realtime watchdog: a timer of watchdog_periods + 1 periods (its first firing must
        # find more than watchdog_periods periods passed), reset by every input, so it costs
        # no wake-up while inputs flow; when it fires, a timer of one period decides step
        # after step until inputs return.
        self._wd_timer: Any = None
        self._step_timer: Any = None
        if self.mode == "realtime":
            self._wd_timer = self.create_timer((periods + 1) * self.dt, self._watch_realtime,
                                               clock=self.steady)
            self._step_timer = self.create_timer(self.dt, self._watch_realtime,
                                                 clock=self.steady)
            self._step_timer.cancel()
        elif self.topology == "external":
            self.create_timer(0.01, self._watch_lockstep, clock=self.steady)
        self._release_timer: Any = self.create_timer(0.02, self._release, clock=self.steady)
        self.last_command = b""
        self.last_est: int | None = None  # step of the newest estimate
        self.last_est_stamp = 0  # its stamp (ns)
        self.last_est_at = 0.0  # steady time it arrived
        self.last_x: np.ndarray[Any, Any] | None = None
        self.decided = -1  # newest step a command was published for
        self.decided_at = 0.0
        self.commands = 0
        self.stale_commands = 0
        self.fallback_commands = 0
        self.late_estimates = 0
        self.resent = 0  # commands published again for a repeated step
        expected = int(v["expected_subscribers"])
        self.expected = 1 if expected < 0 else expected
        self.expected_dither = int(v["expected_dither_subscribers"]) if dither is not None else 0
        # commands (and their dither messages) computed before every subscriber matched
        self.held: list[tuple[bytes, bytes | None]] = []
        self.dropped_before_start = 0
        self.trip_steps: list[int] = []
        self.recover_steps: list[int] = []

    # -- inputs ----------------------------------------------------------------------------
    def _on_sensor(self, data: bytes, info: dict[str, Any]) -> None:
        """Fused controller: filter sensor step k, then decide command k."""
        msg = self.admit(self.in_codec, self.in_topic, data, info)
        if msg is None:
            return
        if self.core.repeats(msg):  # the plant asks again
            self._repeat(int(msg.k))
            return
        restarts = self.core.kf.restarts
        k = self.core.accept(msg)
        if k is None:
            return
        if self.core.kf.restarts != restarts:  # resynchronised after a long gap
            self.ctl.history[:] = 0.0
        self._estimated(k, self.core.x, self.core.kf.innovation_norm, msg.header.stamp)
        if self.est_out.pub.get_subscription_count():  # after the command: off its path
            self.est_out.publish(k, msg.header.stamp, self.core)

    def _on_estimate(self, data: bytes, info: dict[str, Any]) -> None:
        msg = self.admit(self.in_codec, self.in_topic, data, info)
        if msg is None:
            return
        k = int(msg.k)
        x = self.accept_vector(self.in_topic, k, msg.x_hat, self.n_x, "x_hat")
        if x is None:
            return
        if k == self.last_est:  # repeated (the plant asked again)
            self._repeat(k)
            return
        order = self.step_in_order(self.in_topic, msg, self.last_est, self.last_est_stamp)
        if not order:
            return
        if order == "resync":
            self.ctl.history[:] = 0.0  # the commands in flight before the gap are long gone
        self.last_est_stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._estimated(k, x, float(msg.innovation_norm), msg.header.stamp)

    def _repeat(self, k: int) -> None:
        """A repeated step: publish its command again if it is the newest one decided (it
        may have been lost on the way to the plant)."""
        if k == self.decided and not (self.expected or self.expected_dither):
            self.pub.publish(self.last_command)
            self.resent += 1

    def _estimated(self, k: int, x: np.ndarray[Any, Any], innovation: float, stamp: Any
                   ) -> None:
        """Decide command k from estimate k (unless the step was decided already)."""
        self.last_est = k
        self.last_est_at = time.monotonic()
        self.last_x = x
        if self._wd_timer is not None:
            self._wd_timer.reset()
            if not self._step_timer.is_canceled():
                self._step_timer.cancel()
        if k <= self.decided:
            self.late_estimates += 1  # its step was already decided without it
            return
        self._watch(self.watchdog.check(k, k), k)
        was = self.monitor.tripped
        if self.monitor.update(k, innovation):
            if not was:
                self._monitor_tripped(k)
            rate = self.ctl.fallback(self.monitor.since_trip)
        else:
            rate = self.ctl.command(x, k)
        self._publish(k, stamp, rate)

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

    # -- the watchdog's timers -------------------------------------------------------------
    def _watch_realtime(self) -> None:
        """Realtime: decide the steps the plant has reached since the newest estimate, when
        that estimate is more than ``watchdog_periods`` periods old (wall clock)."""
        if self.last_est is None:
            return  # not started: the plant applies zero rate until the first command
        behind = int((time.monotonic() - self.last_est_at) / self.dt)
        if behind <= self.watchdog.periods:
            return
        if not self._plant_present():
            self._step_timer.cancel()
            return  # the plant finished or left: nobody applies these steps
        if self._step_timer.is_canceled():
            self._step_timer.reset()
        k_now = self.last_est + behind
        for k in range(max(self.decided + 1, k_now - _CATCH_UP + 1), k_now + 1):
            self._decide_without_estimate(k)

    def _watch_lockstep(self) -> None:
        """Lockstep, three-node: decide step ``decided + 1`` without its estimate if overdue.

        Overdue: ``estimate_timeout`` after the last command, or the estimator left the graph;
        only while the plant is in the graph. (A SIGKILLed estimator stays in the DDS graph
        until its lease expires, seconds: the timeout is what catches it.)
        """
        if self.last_est is None:
            return
        gone = self.in_sub.get_publisher_count() == 0
        if not gone and time.monotonic() - self.decided_at <= self.timeout:
            return
        if self._plant_reached(self.decided + 1):
            self._decide_without_estimate(self.decided + 1)

    def _plant_reached(self, k: int) -> bool:
        """Lockstep: whether the plant has published step ``k`` and waits for its command.

        Under ``use_sim_time`` (the bringup sets it in lockstep) the node's clock is the
        plant's ``/clock``: step ``k`` is reached when the clock shows k dt, so the watchdog
        never decides a step the plant has not reached (nor one after its last). Without it,
        only the graph can tell: the plant is present (a publisher of ``sensor_voltages``) —
        a graph update can lag a finished plant by a fraction of a second, when the watchdog
        may decide a few steps nobody applies."""
        if bool(self.get_parameter("use_sim_time").value):
            return self.get_clock().now().nanoseconds >= round(k * self.dt * 1e9)
        return self._plant_present()

    def _plant_present(self) -> bool:
        """Whether the plant is running: a publisher of ``sensor_voltages`` is in the graph
        (a graph query, no subscription; the plant removes its publisher when it finishes)."""
        return self.count_publishers(topics.SENSOR_VOLTAGES.name) > 0

    def _decide_without_estimate(self, k: int) -> None:
        tripped = self.watchdog.check(k, self.last_est)
        self._watch(tripped, k)
        if self.monitor.tripped:
            rate = self.ctl.fallback(self.monitor.since_trip)
            self.fallback_commands += 1
        elif tripped or self.last_x is None:
            rate = self.ctl.fallback()
            self.fallback_commands += 1
        else:
            rate = self.ctl.command(self.last_x, k)
            self.stale_commands += 1
        t_ns = round(k * self.dt * 1e9) if self.mode == "lockstep" else time.time_ns()
        sec, nsec = divmod(t_ns, 1_000_000_000)
        self._publish(k, SimpleNamespace(sec=sec, nanosec=nsec), rate)

    def _watch(self, tripped: bool, k: int) -> None:
        was = len(self.trip_steps) > len(self.recover_steps)
        if tripped and not was:
            self.trip_steps.append(k)
            self.log.warning(
                f"watchdog tripped at step {k}: no estimate since step {self.last_est} "
                f"(> {self.watchdog.periods} periods); zero rate, hold ua "
                f"{self.watchdog.hold_periods} periods, then decay at "
                f"{self.watchdog.decay_rate:g} V/s")
            self.publish_diagnostics()
        elif was and not tripped:
            self.recover_steps.append(k)
            self.log.info(f"watchdog recovered at step {k}: estimates are back")
            self.publish_diagnostics()

    # -- output ----------------------------------------------------------------------------
    def _publish(self, k: int, stamp: Any, rate: np.ndarray[Any, Any]) -> None:
        data = self.codec.encode({"header": header_with(stamp), "k": k, "ua_dot": rate,
                                  "ua": self.ctl.ua, "design": self.design.digest})
        self.last_command = data
        self.decided = k
        self.decided_at = time.monotonic()
        self.commands += 1
        if self.core is not None:
            self.core.note_command(k, rate)
        if self.expected or self.expected_dither:
            self.held.append((data, self._dither_message(k, stamp)))
            if len(self.held) > HELD_MAX:  # bounded: the oldest go (counted)
                del self.held[0]
                self.dropped_before_start += 1
            self._release()
            return
        self.pub.publish(data)
        if self.dither_pub is not None:  # after the command: off its critical path
            self.dither_pub.publish(self._dither_message(k, stamp))
            self.dither_messages += 1

    def _dither_message(self, k: int, stamp: Any) -> bytes | None:
        """The ``dither`` message of the newest command (step ``k``), None without a dither."""
        if self.dither_codec is None:
            return None
        data: bytes = self.dither_codec.encode({
            "header": header_with(stamp), "k": k, "ua_dot": self.ctl.dither_rate,
            "ua": self.ctl.dither_voltage, "design": self.design.digest})
        return data

    def _release(self) -> None:
        """Publish the held commands (and dither messages) once every expected subscriber has
        matched."""
        if self.expected and self.pub.get_subscription_count() < self.expected:
            return
        if self.expected_dither and (self.dither_pub.get_subscription_count()
                                     < self.expected_dither):
            return
        self.expected = self.expected_dither = 0
        self._release_timer.cancel()
        for data, dither in self.held:
            self.pub.publish(data)
            if dither is not None:
                self.dither_pub.publish(dither)
                self.dither_messages += 1
        self.held.clear()

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        return {
            "node": "lqr", "mode": self.mode, "design": self.design.digest,
            "estimator": self.topology,
            **({} if self.core is None else {"estimator_" + k: v
                                              for k, v in self.core.counters().items()}),
            "commands": self.commands, "last_step": self.decided,
            "watchdog_tripped": self.watchdog.tripped, "watchdog_trips": self.watchdog.trips,
            "trip_steps": self.trip_steps, "recover_steps": self.recover_steps,
            "stale_commands": self.stale_commands, "fallback_commands": self.fallback_commands,
            "late_estimates": self.late_estimates, "resent": self.resent,
            "dropped_before_start": self.dropped_before_start,
            "rate_limited": self.ctl.rate_limited,
            "voltage_limited": self.ctl.voltage_limited,
            "monitor_tripped": self.monitor.tripped, "monitor_trips": self.monitor.trips,
            "monitor_trip_step": self.monitor.trip_step,
            "monitor_max_ratio": self.monitor.max_ratio,
            "max_abs_ua": float(np.abs(self.ctl.ua).max()),
            "dither_on": self.ctl.dither is not None, "dither": self.dither_spec.describe(),
            "dither_amplitude": self.dither_spec.amplitude, "dither_f_lo": self.dither_spec.f_lo,
            "dither_f_hi": self.dither_spec.f_hi, "dither_tilt": self.dither_spec.tilt,
            "dither_seed": self.dither_spec.seed,
            "dither_messages": self.dither_messages,
            "rejected": dict(self.burst.counts), **self.security_counters(),
            **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR while the stability monitor is
        tripped or on unauthenticated, foreign-writer or foreign-design inputs; WARN while
        the watchdog is tripped or on other rejected inputs."""
        if self.monitor.tripped:
            return 2, (f"STABILITY MONITOR tripped at step {self.monitor.trip_step}: sustained "
                       f"growth; safe state (zero rate / ua decay), step {self.decided}; set "
                       "monitor_reset:=true to re-arm")
        hostile = self.security_status()
        if hostile is not None:
            return hostile[0], f"step {self.decided}; {hostile[1]}"
        if self.watchdog.tripped:
            return 1, (f"WATCHDOG: no fresh estimate since step {self.last_est}; "
                       f"commanding zero rate / ua decay (step {self.decided})")
        if self.burst.total:
            return 1, f"step {self.decided}; {self.burst.total} rejected estimates"
        return 0, f"closed loop, step {self.decided}"

"""The plant node: the loop layer's plant (:class:`blade_loop.plant_step.PlantStep` on a
:mod:`blade_model.simplant` plant, full-order linear by default) behind the loop topics.

Per step k it publishes ``sensor_voltages`` (us_k, noisy, with the command it applied over the
last period), ``disturbance`` (w_k), optionally ``plant_state`` (the true F, M, V, Ω at
``state_nodes``) and in lockstep ``/clock`` (t = k dt) — the last three only when someone
subscribes or its composed recorder records — then applies the command due and advances.
Lockstep: it waits for command k, re-sending step k while it waits; realtime: a wall-clock
timer steps at the loop rate, and the commands queued on the subscription are taken at each
tick. The RMS of ``rms_node`` (paper node 6) and every counter go to ``diagnostics`` and to
the summary file, with the linear prediction of that RMS for the run
(:func:`blade_loop.prediction.predicted_run_rms`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from blade_loop.plant_step import Admission, PlantStep
from blade_loop.prediction import RmsByLoop
from blade_loop.sequence import step_time_ns
from blade_node_base.gate import StartGate
from blade_node_base.launcher import ProgressFile
from blade_node_base.node import LoopNode
from blade_node_base.taps import Taps, create_local_recorder
from blade_node_base.wire import pub_options, stamp_fields, stamp_ns
from blade_ros import topics
from blade_ros.executor import take_queued

from .parameters import SIM_PARAMETERS, plant_from_parameters

__all__ = ["LOCAL_TOPICS", "SIM_PARAMETERS", "BladeSimNode"]

#: The topics a recorder composed into the plant's process gets from the plant node directly.
LOCAL_TOPICS = (topics.SENSOR_VOLTAGES.name, topics.DISTURBANCE.name, topics.PLANT_STATE.name,
                topics.ACTUATOR_COMMAND.name, topics.CLOCK.name)


class BladeSimNode(LoopNode):
    """The plant node (see the module docstring)."""

    RUN_SOURCE = True  # the plant draws the run's identity when none is given

    def __init__(self, context: Any = None, name: str = "blade_sim", **kwargs: Any) -> None:
        super().__init__(name, SIM_PARAMETERS, context=context, **kwargs)
        v, des = self.values, self.design
        self.open_loop, self.linger = bool(v["open_loop"]), bool(v["linger"])
        self.setup = s = plant_from_parameters(v, des)
        for warning in s.warnings:
            self.log.warning(warning)
        self.loop = PlantStep(
            s.sim, self.mode, des.params.delay_steps, s.n_steps, open_loop=self.open_loop,
            watchdog=self.make_watchdog("command_timeout_periods", "safe_hold_periods",
                                        "safe_decay_rate"),
            rejections=self.rejections, log=self.log, on_change=self.publish_diagnostics,
            resend_period=float(v["resend_period"]), step_timeout=float(v["step_timeout"]),
            faults=s.faults)
        self._predicted: tuple[RmsByLoop, RmsByLoop | None] = ({}, None)
        self.clock_ns = 0 if self.mode == "lockstep" else None  # the plant is the clock
        self._make_endpoints(v)
        expected = int(v["expected_subscribers"])
        self.expected = (0 if self.open_loop else 1) if expected < 0 else expected
        self.expected_recorders = int(v["expected_recorders"])
        self.start_gate = StartGate(self, self._ready, float(v["start_delay"]), self._start)
        if v["progress_file"]:
            ProgressFile(self, str(v["progress_file"]),
                         lambda: (self.loop.k, self.loop.n_steps or 0))
        self._pump: Any = self.create_guard_condition(self._pump_step)
        self._retry_timer: Any = None

    def _make_endpoints(self, v: dict[str, Any]) -> None:
        def pub(spec: topics.TopicSpec) -> Any:
            cls = topics.message_class(spec.type_name)
            return self.create_publisher(cls, spec.name, topics.loop_qos(spec, self.mode),
                                         **pub_options())

        self.clock_cls = topics.message_class(topics.CLOCK.type_name)
        self.sensor_pub = pub(topics.SENSOR_VOLTAGES)
        self.dist_pub = pub(topics.DISTURBANCE)
        self.state_pub = pub(topics.PLANT_STATE) if self.setup.state_nodes else None
        self.clock_pub = pub(topics.CLOCK)
        self.codec = {spec.name: self.make_codec(spec, publisher) for spec, publisher in (
            (topics.SENSOR_VOLTAGES, self.sensor_pub), (topics.DISTURBANCE, self.dist_pub),
            (topics.PLANT_STATE, self.state_pub), (topics.ACTUATOR_COMMAND, None))}
        # realtime: commands are taken at each tick (see _tick)
        self.cmd_sub = self.subscribe_pinned(topics.ACTUATOR_COMMAND, self._on_command,
                                             poll_only=self.mode == "realtime")
        self.flow_steps = int(v["flow_control_steps"])
        self._last_sensor = b""
        self.taps = Taps()
        if output := str(v["record_output"]):
            self.compose_recorder(create_local_recorder(self.context, output, LOCAL_TOPICS))

    def compose_recorder(self, rec: Any) -> None:
        """Record with ``rec`` (a `blade_ros.recorder.Recorder` whose ``local_topics`` are
        `LOCAL_TOPICS`): this node hands it its own messages and the commands it receives,
        and it joins this node's executor as a companion."""
        self.taps.attach(rec, LOCAL_TOPICS)
        self.companions.append(rec)
        self.log.info(f"recording to {rec.writer.path} (recorder in this process)")

    # -- start -----------------------------------------------------------------------------
    def _ready(self) -> bool:
        if self.sensor_pub.get_subscription_count() < self.expected:
            return False
        others = [p for p in (self.dist_pub, self.state_pub) if p is not None]
        if self.mode == "lockstep":
            others.append(self.clock_pub)
        if any(p.get_subscription_count() < self.expected_recorders for p in others):
            return False
        return self.open_loop or self.cmd_sub.get_publisher_count() >= 1

    def _start(self, now: float) -> None:
        self.loop.start(now)
        if ready := str(self.values["ready_file"]):
            Path(ready).write_text(f"{self.get_fully_qualified_name()} started\n")
        n = self.loop.n_steps
        self.log.info(f"starting: {'open' if self.open_loop else 'closed'} loop, "
                      f"{n if n is not None else 'unlimited'} steps, seed {self.values['seed']}")
        if self.mode == "realtime":
            self._tick_timer: Any = self.create_timer(self.loop.dt, self._tick,
                                                      clock=self.steady)
        else:
            self.create_timer(0.05, self._watch_lockstep, clock=self.steady)
            self._pump.trigger()

    # -- one step --------------------------------------------------------------------------
    def _publish_step(self) -> None:
        """Measure and publish step k (the sensor message, which the loop waits for, first).
        Disturbance, plant state and ``/clock`` are built only when someone subscribes or the
        composed recorder takes them."""
        m = self.loop.measure()
        k, digest = m.k, self.design.digest
        t_ns = step_time_ns(k, self.loop.dt) if self.mode == "lockstep" else time.time_ns()
        if self.clock_ns is not None:
            self.clock_ns = t_ns
        stamp = stamp_fields(t_ns)
        header = {"stamp": stamp, "frame_id": ""}
        data = self.codec[topics.SENSOR_VOLTAGES.name].encode({
            "header": header, "k": k, "us": m.us, "applied_k": m.applied_k,
            "applied_ua_dot": m.applied_rate, "design": digest})
        self.loop.sent(time.time_ns(), time.monotonic())  # the receive timestamps' clock
        self.sensor_pub.publish(data)
        self._last_sensor = data
        self.taps.write(topics.SENSOR_VOLTAGES.name, data, t_ns, k)
        clocked = self.taps.wants(topics.CLOCK.name)
        if self.mode == "lockstep" and (clocked or self.clock_pub.get_subscription_count()):
            c = self.clock_cls()  # realtime nodes run on the wall clock
            c.clock.sec, c.clock.nanosec = stamp["sec"], stamp["nanosec"]
            self.clock_pub.publish(c)
            if clocked:
                from rclpy.serialization import serialize_message

                self.taps.write(topics.CLOCK.name, serialize_message(c), t_ns, None)
        name = topics.DISTURBANCE.name
        if self.taps.wants(name) or self.dist_pub.get_subscription_count():
            data = self.codec[name].encode({"header": header, "k": k, "n_elements": m.w.shape[0],
                                            "w": m.w.reshape(-1), "design": digest})
            self.dist_pub.publish(data)
            self.taps.write(name, data, t_ns, k)
        name = topics.PLANT_STATE.name
        if self.state_pub is not None and (self.taps.wants(name)
                                           or self.state_pub.get_subscription_count()):
            x = m.states[self.setup.state_rows]
            data = self.codec[name].encode({
                "header": header, "k": k, "nodes": self.setup.state_nodes, "f": x[:, 0:3],
                "m": x[:, 3:6], "v": x[:, 6:9], "omega": x[:, 9:12], "design": digest})
            self.state_pub.publish(data)
            self.taps.write(name, data, t_ns, k)

    def _advance(self, rate: Any, index: int) -> None:
        if self.loop.advance(rate, index):
            self._finish()

    def _finish(self, error: str = "") -> None:
        self.loop.finish(time.monotonic(), error)
        self.finished = True
        if error:
            self.fatal = RuntimeError(error)
            self.log.error(error)
        # Leave the loop topics: the controller sees the plant gone (no sensor publisher) and
        # its watchdog stops deciding steps nobody applies.
        self.destroy_subscription(self.cmd_sub)
        self.destroy_publisher(self.sensor_pub)
        if self.loop.k:
            self._predicted = self.setup.predicted_rms(self.design.file, self.loop.k)
        self.finish_run()

    # -- lockstep --------------------------------------------------------------------------
    def _pump_step(self) -> None:
        """Publish the next step (lockstep), or in open loop also advance it."""
        if self.finished or self.loop.waiting:
            return
        if (self.flow_steps and self.loop.k and self.loop.k % self.flow_steps == 0
                and not self._acked()):
            if self._retry_timer is None:
                self._retry_timer = self.create_timer(0.001, self._retry, clock=self.steady)
            return
        self._publish_step()
        if self.open_loop:
            self._advance(self.loop.zero, -1)
            if not self.finished:
                self._pump.trigger()

    def _acked(self) -> bool:
        from rclpy.duration import Duration

        pubs = [self.sensor_pub, self.dist_pub, self.clock_pub, self.state_pub]
        return all(p.wait_for_all_acked(Duration(seconds=0)) for p in pubs if p is not None)

    def _retry(self) -> None:
        if self._acked() or time.monotonic() - self.loop.sent_at > 5.0:
            self._retry_timer.cancel()
            self.destroy_timer(self._retry_timer)
            self._retry_timer = None
            self._pump.trigger()

    def _watch_lockstep(self) -> None:
        now = time.monotonic()
        if self.loop.resend_due(now):
            self.sensor_pub.publish(self._last_sensor)  # not recorded again
        if error := self.loop.timeout_error(now):
            self._finish(error)

    def _on_command(self, data: bytes, info: dict[str, Any]) -> None:
        if self.open_loop or self.finished:
            return
        name = topics.ACTUATOR_COMMAND.name
        msg = self.admit(self.codec[name], name, data, info)
        if msg is None:
            return
        k, t = int(msg.k), int(info.get("received_timestamp") or time.time_ns())
        if self.loop.offer(k, msg.ua_dot, t) is not Admission.ACCEPTED:
            return
        self.accepted(name, info)
        self.taps.write(name, data, stamp_ns(msg.header.stamp), k)
        if self.mode == "lockstep":
            self._advance(*self.loop.lockstep_command())
            if not self.finished:
                self._pump_step()

    # -- realtime --------------------------------------------------------------------------
    def _tick(self) -> None:
        """Run the steps the wall clock asks for (`blade_loop.realtime.RealtimeGrid`)."""
        if self.finished:
            return
        now, grid = time.monotonic(), self.loop.grid
        if grid.t0 is None:
            grid.start(now, self._tick_timer.time_until_next_call(), time.time_ns())
        for _ in range(grid.due(now, self.loop.k)):
            now = time.monotonic()
            if not self.open_loop:
                # A command that arrived before this step's deadline is on time even when the
                # executor has not handed it over yet: take the queued ones first.
                take_queued(self.cmd_sub)
            rate, index = self.loop.realtime_command(now)
            self._publish_step()
            self._advance(rate, index)
            if self.finished:
                self._tick_timer.cancel()
                return

    # -- reporting -------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        loop, s = self.loop.counters(time.monotonic()), self.setup
        return {
            "node": "blade_sim", "mode": self.mode, "design": self.design.digest, **loop,
            "seed": int(self.values["seed"]), "rms_node": s.rms_node, "rms": self.loop.rms(),
            "rejected": dict(self.rejections.counts), "plant": s.kind,
            "structural_damping": s.structural_damping,
            "stability": None if s.stability is None else s.stability.as_dict(),
            "predicted_rms": self._predicted[0] or None,
            "predicted_rms_dither": self._predicted[1],
            "predicted_dither": None if s.dither is None else s.dither.describe(),
            "recorded": (None if self.taps.recorder is None
                         else self.taps.recorder.counter_summary()),
            **self.security_counters(), **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR on a run error, hostile inputs
        (unauthenticated, foreign writer or design) or in the safe state; WARN on other
        rejected commands and deadline misses."""
        if self.loop.error:
            return 2, self.loop.error
        hostile = self.security_status()
        if hostile is not None:
            return hostile[0], f"step {self.loop.k}; {hostile[1]}"
        return self.loop.status(f"{self.expected} subscribers / the lqr")

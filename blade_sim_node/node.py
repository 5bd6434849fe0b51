"""The plant node: the ATR plant of :func:`blade_model.simplant.simulated_plant`
(full-order linear by default) behind the loop topics.

Per control step k it publishes ``/clock`` (t = k dt), ``sensor_voltages`` (us_k, noisy),
``disturbance`` (w_k it applies over [k, k+1)) and optionally ``plant_state`` (the true F, M,
V, Ω perturbation at ``state_nodes``), then applies the actuator command due for the period —
the command of step k - d for a design with loop delay d — plus command noise, ua clamped to
±V_max (counted), and advances exactly (ZOH).

- **lockstep**: after publishing step k the node waits for the command of step k, then
  advances and publishes step k+1 at once; deterministic for a seed (the same numbers as
  :func:`blade_loop.direct.run_direct`), as fast as the loop allows.
- **realtime**: a wall-clock timer steps at the loop rate; the command due (step k - d) is
  applied if it has arrived (commands already queued on the subscription are taken first),
  else the newest one received before it (a **deadline miss**, counted; the realtime design
  needs d >= 1). A command that arrived after its deadline t0 + k dt (its middleware receive
  timestamp) is applied if it is the one due but is a miss too: late is never on time.
  Latency = sensor publish → command received (the middleware's receive timestamp).

The RMS of the ``rms_node`` (paper node 6) F, M, V, Ω over the run and every counter go to
``diagnostics``, to the summary file and to `counters`, with the linear prediction of that RMS
for the run's noise and length (:func:`blade_model.sampled_loop.predicted_rms`) — plus, when
the ``dither_*`` parameters give the LQR's dither, the dither's part over the run
(:func:`blade_model.sampled_loop.dither_rms`) in quadrature.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from blade_model.dither import Dither, DitherSpec
from blade_model.feedback import safe_rate
from blade_model.names import DIRECTIONS, PLANT_KINDS
from blade_model.noise import NoiseSpec
from blade_model.sampled_loop import (
    UnstableLoopError,
    combined_rms,
    dither_rms,
    predicted_rms,
    stability_for,
)
from blade_model.simplant import simulated_plant
from blade_node_base.checks import Histogram
from blade_node_base.dither import DITHER_PARAMETERS, dither_from_parameters
from blade_node_base.errors import NodeConfigError
from blade_node_base.node import LoopNode
from blade_node_base.wire import pub_options, stamp_fields
from blade_ros import topics
from blade_ros.executor import take_queued
from blade_ros.params import ParamSpec

__all__ = ["LOCAL_TOPICS", "MAX_DELAY_STEPS", "SIM_PARAMETERS", "BladeSimNode"]

SIM_PARAMETERS: dict[str, ParamSpec] = {
    "duration": ParamSpec(1.0, "simulated seconds to run, then stop (0: until stopped)"),
    "seed": ParamSpec(0, "seed of the disturbance, command and sensor noise"),
    "open_loop": ParamSpec(False, "apply zero voltage rate and ignore commands"),
    "plant": ParamSpec("linear", "linear: the full-order linear plant, exact ZOH; reduced: "
                       "the design's modes only (the design model as the plant); nonlinear: the "
                       "full intrinsic equations integrated by generalized-alpha"),
    "disturbance_std": ParamSpec(0.01, "std of the white disturbance w per sample and "
                                 "component (N, N m)"),
    "disturbance_bandwidth_hz": ParamSpec(0.0, "0: w white per sample; else first-order "
                                          "low-pass corner of w (Hz)"),
    "disturbance_elements": ParamSpec([0], "1-based elements that receive w ([0]: all)"),
    "disturbance_directions": ParamSpec(["f2", "f3", "m1"], "components of w: any of "
                                        + ", ".join(DIRECTIONS)),
    "command_noise_std": ParamSpec(10.0, "noise added to the applied voltage rate (V/s)"),
    "sensor_noise_std": ParamSpec(-1.0, "sensor noise std in V (-1: the blade file's)"),
    "plant_structural_damping": ParamSpec(-1.0, "zeta_s of the simulated plant (-1: the "
                                          "design's)"),
    "state_nodes": ParamSpec([6], "1-based FE nodes published on plant_state ([0]: none)"),
    "rms_node": ParamSpec(6, "FE node whose F, M, V, Omega RMS is reported (paper: 6)"),
    "expected_subscribers": ParamSpec(-1, "sensor_voltages subscriptions to wait for before "
                                      "step 0 (-1: 1 closed loop — the estimator, or the "
                                      "fused controller — 0 open loop; +1 recorder)"),
    "expected_recorders": ParamSpec(0, "matched subscriptions to wait for on disturbance, "
                                    "plant_state and /clock before step 0 (1 with a recorder)"),
    "start_delay": ParamSpec(0.5, "seconds to wait after the peers are matched"),
    "step_timeout": ParamSpec(10.0, "lockstep: stop with an error when no command arrives "
                              "within this many wall-clock seconds"),
    "resend_period": ParamSpec(0.25, "lockstep: re-send the sensor message of the step waited "
                               "for after this many seconds without its command (a node "
                               "that joined late or lost a message gets it; the others "
                               "answer a repeated step by repeating their output)"),
    "linger": ParamSpec(False, "after the last step keep the node (and its parameter "
                        "services) up until SIGINT / SIGTERM; the summary file is written at "
                        "the last step either way"),
    "ready_file": ParamSpec("", "create this file when step 0 is about to be published (the "
                            "peers are matched): a start-up signal for whoever launched the "
                            "node"),
    "progress_file": ParamSpec("", "write the step reached (\"k n_steps\") to this file twice "
                               "a second, atomically: progress for whoever launched the node"),
    "allow_unstable": ParamSpec(False, "close the loop even when the design's sampled closed "
                                "loop on this plant is unstable (refused otherwise)"),
    "record_output": ParamSpec("", "record the run to this MCAP file with a recorder composed "
                               "into this process (node blade_recorder: its parameters come "
                               "from its section of the parameters file; the plant's own "
                               "topics and the commands it receives go to it directly, the "
                               "other topics through its subscriptions)"),
    "slew_limit": ParamSpec(1.0e6, "the actuator amplifiers' slew limit |ua_dot| (V/s), "
                            "applied by the plant to every command whatever its sender "
                            "(counted; the lqr's rate_limit is the same by default)"),
    "command_timeout_periods": ParamSpec(5, "realtime: periods without a fresh command after "
                                         "which the plant applies the safe state itself (zero "
                                         "rate, hold ua, then decay to 0 V)"),
    "safe_hold_periods": ParamSpec(50, "realtime safe state: periods ua is held before the "
                                   "decay"),
    "safe_decay_rate": ParamSpec(500.0, "realtime safe state: rate at which ua decays to "
                                 "0 V (V/s)"),
    "flow_control_steps": ParamSpec(0, "lockstep: every N steps wait until every subscriber "
                                    "acknowledged all messages (0: off; slow: Fast DDS acks "
                                    "come with heartbeats, every N steps costs up to ~3 s)"),
    **DITHER_PARAMETERS,  # the lqr's dither, for the predicted RMS (blade loop sets both)
}


#: The topics a recorder composed into the plant's process gets from the plant node directly.
LOCAL_TOPICS = (topics.SENSOR_VOLTAGES.name, topics.DISTURBANCE.name, topics.PLANT_STATE.name,
                topics.ACTUATOR_COMMAND.name, topics.CLOCK.name)

#: Largest loop delay ``on_time_by_delay`` reports (and ``--delay-steps auto`` may choose).
MAX_DELAY_STEPS = 8

_CATCH_UP = 5  # realtime: most steps one timer tick runs to catch up with the wall clock


class BladeSimNode(LoopNode):
    """The plant node (see the module docstring)."""

    def __init__(self, context: Any = None, name: str = "blade_sim", **kwargs: Any) -> None:
        super().__init__(name, SIM_PARAMETERS, context=context, **kwargs)
        from blade_model.errors import BladeError
        from blade_model.plant import build_plant

        v = self.values
        des = self.design
        self.dt = des.dt
        self.d = des.params.delay_steps
        self.open_loop = bool(v["open_loop"])
        self.linger = bool(v["linger"])
        duration = float(v["duration"])
        if duration < 0:
            msg = f"parameter duration={duration}: must be >= 0"
            raise NodeConfigError(msg)
        self.n_steps: int | None = round(duration / self.dt) if duration > 0 else None
        omega = des.params.omega
        try:
            plant = build_plant(des.blade, None if omega is None else np.array(omega))
        except (BladeError, ValueError) as exc:
            raise NodeConfigError(f"plant of {des.describe()}: {exc}") from None
        self.n_act = plant.layout.n_actuators
        self.n_el = plant.disc.n_elements
        noise = self._noise(v, plant.sensors.noise_std)
        zs = float(v["plant_structural_damping"])
        zs = des.params.structural_damping if zs < 0 else zs
        state_nodes = [int(n) for n in v["state_nodes"] if int(n) != 0]
        self.rms_node = int(v["rms_node"])
        observe = tuple(dict.fromkeys([self.rms_node, *state_nodes]))
        self.state_rows = [observe.index(n) for n in state_nodes]
        self.state_nodes = state_nodes
        kind = str(v["plant"])
        if kind not in PLANT_KINDS:
            msg = f"parameter plant={kind!r}: expected one of {', '.join(PLANT_KINDS)}"
            raise NodeConfigError(msg)
        try:
            self.plant = simulated_plant(kind, plant, des.params, zs, noise, int(v["seed"]),
                                         observe)
        except (ValueError, BladeError) as exc:
            raise NodeConfigError(str(exc)) from None
        self.kind, self.zs, self.noise, self.linear_plant = kind, zs, noise, plant
        slew = float(v["slew_limit"])
        if not slew > 0:
            msg = f"parameter slew_limit={slew:g}: must be > 0 (V/s)"
            raise NodeConfigError(msg)
        self.plant.rate_max = slew
        self.safe = self.make_watchdog("command_timeout_periods", "safe_hold_periods",
                                       "safe_decay_rate")
        self.safe_steps = 0
        self.stability = None if self.open_loop else stability_for(des.file, plant, kind, zs)
        if self.stability is not None and not self.stability.stable:
            if not bool(v["allow_unstable"]):
                raise NodeConfigError(f"{UnstableLoopError(self.stability)} (parameter "
                                      "allow_unstable:=true)")
            self.log.warning(f"allow_unstable: closing the loop on a design that is "
                             f"{self.stability.describe()}")
        self.dither = self._dither(v)
        self._predicted: dict[str, dict[str, list[float]]] | None = None
        self._predicted_dither: dict[str, dict[str, list[float]]] | None = None
        if self.mode == "realtime" and self.d < 1 and not self.open_loop:
            self.log.warning(
                "realtime mode with delay_steps=0: the command of step k cannot arrive "
                "before step k is applied, every step will be a deadline miss; use a "
                "delay-aware design (delay_steps >= 1)")
        self._make_endpoints(v)
        # loop state
        self.k = 0
        self.t_step_ns = 0  # stamp of the newest step published (lockstep: its sim time)
        self.w = np.zeros((self.n_el, 6))
        self.cmds: dict[int, np.ndarray[Any, Any]] = {}
        self.applied_index = -1  # command index applied over the last period
        self.applied_rate = np.zeros(self.n_act)
        self.t_pub: dict[int, int] = {}
        self.latency = Histogram()  # sensor publish -> command received
        self.tick_late = Histogram()  # realtime: plant step run after its nominal time
        # realtime: command k's receive time after step k's nominal time: on time for a loop
        # delay d when below d periods (what --delay-steps auto calibrates on)
        self.command_age = Histogram()
        self.deadline_misses = 0
        self.due_steps = 0
        self.late_commands = 0
        self.late_applied = 0  # commands due that arrived after their deadline (misses)
        self.tick_overruns = 0
        self.skipped_periods = 0
        self.t0: float | None = None  # realtime: steady time of step 0's deadline
        self.wall0 = 0  # the same instant on the system clock (ns; rmw receive timestamps)
        self.arrived: dict[int, int] = {}  # realtime: command index -> receive time (ns)
        self.newest_command = -1  # realtime: newest command index received (safe state)
        self.sumsq = np.zeros(12)
        self.n_pub = 0
        self.waiting = False
        self.wait_since = 0.0
        self.started_at: float | None = None
        self.finished_at: float | None = None
        self.ready_since: float | None = None
        self.error: str = ""
        expected = int(v["expected_subscribers"])
        self.expected = (0 if self.open_loop else 1) if expected < 0 else expected
        self.expected_recorders = int(v["expected_recorders"])
        self._start_timer: Any = self.create_timer(0.02, self._try_start, clock=self.steady)
        self.progress_file = str(v["progress_file"])
        if self.progress_file:
            self.create_timer(0.5, self._write_progress, clock=self.steady)
        self._pump: Any = self.create_guard_condition(self._pump_step)
        self._retry_timer: Any = None

    def _write_progress(self) -> None:
        """``progress_file``: the step reached and the steps requested (0: unlimited)."""
        if not self.progress_file:
            return
        out = Path(self.progress_file)
        tmp = out.with_name(out.name + ".tmp")
        try:
            tmp.write_text(f"{self.k} {self.n_steps or 0}\n")
            os.replace(tmp, out)
        except OSError as exc:
            self.log.warning(f"progress_file {out}: {exc.strerror or exc}; no more progress")
            self.progress_file = ""

    # -- set-up ----------------------------------------------------------------------------
    def _noise(self, v: dict[str, Any], blade_sensor_std: float) -> NoiseSpec:
        dirs = []
        for name in v["disturbance_directions"]:
            if name not in DIRECTIONS:
                msg = (f"parameter disturbance_directions: {name!r} is not one of "
                       f"{', '.join(DIRECTIONS)}")
                raise NodeConfigError(msg)
            dirs.append(DIRECTIONS.index(name))
        elements = [int(e) for e in v["disturbance_elements"]]
        bw = float(v["disturbance_bandwidth_hz"])
        sensor = float(v["sensor_noise_std"])
        spec = NoiseSpec(float(v["disturbance_std"]), bw if bw > 0 else None,
                         None if elements == [0] else tuple(elements), tuple(dirs),
                         float(v["command_noise_std"]),
                         blade_sensor_std if sensor < 0 else sensor)
        try:
            spec.mask(self.n_el)
        except ValueError as exc:
            raise NodeConfigError(f"parameter disturbance_*: {exc}") from None
        return spec

    def _dither(self, v: dict[str, Any]) -> DitherSpec | None:
        """The LQR's dither as the ``dither_*`` parameters give it (None: none; ignored in
        open loop, where no controller adds one)."""
        spec = dither_from_parameters(v, self.dt, self.n_act)
        if spec is None:
            return None
        if self.open_loop:
            self.log.warning("dither_amplitude is set but the loop is open (no controller "
                             "adds a dither): left out of the prediction")
            return None
        return spec

    def _make_endpoints(self, v: dict[str, Any]) -> None:
        Clock = topics.message_class(topics.CLOCK.type_name)

        def pub(spec: topics.TopicSpec) -> Any:
            cls = topics.message_class(spec.type_name)
            return self.create_publisher(cls, spec.name, topics.loop_qos(spec, self.mode),
                                         **pub_options())

        self.codec = {spec.name: self.make_codec(spec) for spec in (
            topics.SENSOR_VOLTAGES, topics.DISTURBANCE, topics.PLANT_STATE,
            topics.ACTUATOR_COMMAND)}
        self.clock_cls = Clock
        self.sensor_pub = pub(topics.SENSOR_VOLTAGES)
        self.dist_pub = pub(topics.DISTURBANCE)
        self.state_pub = pub(topics.PLANT_STATE) if self.state_nodes else None
        self.clock_pub = pub(topics.CLOCK)
        # realtime: commands are taken at each tick (see _realtime_step)
        self.cmd_sub = self.input(topics.ACTUATOR_COMMAND, self._on_command,
                                  poll_only=self.mode == "realtime")
        self.flow_steps = int(v["flow_control_steps"])
        self.step_timeout = float(v["step_timeout"])
        self.resend_period = float(v["resend_period"])
        self.resent = 0
        self.repeated = 0
        self._last_sensor = b""
        self._sent_at = 0.0
        self.start_delay = float(v["start_delay"])
        self.recorder: Any = None
        self.taps: dict[str, Any] = {}
        output = str(v["record_output"])
        if output:
            self._compose_recorder(output)

    def _compose_recorder(self, output: str) -> None:
        """The recorder in this process (see ``record_output``; its other parameters from
        its section of the parameters file)."""
        from blade_ros.errors import RecorderError
        from blade_ros.recorder import create_recorder

        try:
            rec = create_recorder(self.context, {"output": output,
                                                 "local_topics": list(LOCAL_TOPICS)})
        except (RecorderError, ValueError, ImportError, FileNotFoundError) as exc:
            raise NodeConfigError(f"parameter record_output={output!r}: {exc}") from None
        self.compose_recorder(rec)

    def compose_recorder(self, rec: Any) -> None:
        """Record with ``rec`` (a `blade_ros.recorder.Recorder` whose ``local_topics`` are
        `LOCAL_TOPICS`): this node hands it its own messages and the commands it receives
        (`Recorder.local_sink`), and it joins this node's executor as a companion."""
        self.recorder = rec
        self.companions.append(rec)
        for name in LOCAL_TOPICS:
            sink = rec.local_sink(name)
            if sink is not None:
                self.taps[name] = sink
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

    def _try_start(self) -> None:
        now = time.monotonic()
        if self.ready_since is None:
            if not self._ready():
                return
            self.ready_since = now
        if now - self.ready_since < self.start_delay:
            return
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        self.started_at = now
        ready = str(self.values["ready_file"])
        if ready:
            Path(ready).write_text(f"{self.get_fully_qualified_name()} started\n")
        self.log.info(
            f"starting: {'open' if self.open_loop else 'closed'} loop, "
            f"{self.n_steps if self.n_steps is not None else 'unlimited'} steps, seed "
            f"{self.values['seed']}")
        if self.mode == "realtime":
            self._tick_timer: Any = self.create_timer(self.dt, self._tick, clock=self.steady)
        else:
            self._watch: Any = self.create_timer(0.05, self._watch_lockstep, clock=self.steady)
            self._pump.trigger()

    # -- one step --------------------------------------------------------------------------
    def _publish_step(self) -> None:
        """Measure, draw w_k and publish step k (same call order as run_direct; the sensor
        message, which the loop waits for, goes out first). Disturbance, plant state and
        ``/clock`` are built only when someone subscribes or the composed recorder takes
        them."""
        k = self.k
        plant = self.plant
        us = plant.measure()
        self.w = plant.draw_disturbance()
        t_ns = round(k * self.dt * 1e9) if self.mode == "lockstep" else time.time_ns()
        self.t_step_ns = t_ns
        stamp = stamp_fields(t_ns)
        header = {"stamp": stamp, "frame_id": ""}
        digest = self.design.digest
        applied = self.applied_index
        data = self.codec[topics.SENSOR_VOLTAGES.name].encode({
            "header": header, "k": k, "us": us, "applied_k": applied,
            "applied_ua_dot": self.applied_rate, "design": digest})
        self.t_pub[k] = time.time_ns()  # the clock of the middleware's receive timestamps
        self.sensor_pub.publish(data)
        self._last_sensor, self._sent_at = data, time.monotonic()
        self._tap(topics.SENSOR_VOLTAGES.name, data, t_ns, k)
        if self.mode == "lockstep":  # realtime nodes run on the wall clock
            tap = self.taps.get(topics.CLOCK.name)
            if tap is not None or self.clock_pub.get_subscription_count():
                c = self.clock_cls()
                c.clock.sec, c.clock.nanosec = stamp["sec"], stamp["nanosec"]
                self.clock_pub.publish(c)
                if tap is not None:
                    from rclpy.serialization import serialize_message

                    tap.write(serialize_message(c), time.time_ns(), t_ns, None)
        states = plant.node_states()
        self.sumsq += states[0] ** 2
        self.n_pub += 1
        name = topics.DISTURBANCE.name
        if name in self.taps or self.dist_pub.get_subscription_count():
            data = self.codec[name].encode({
                "header": header, "k": k, "n_elements": self.n_el, "w": self.w.reshape(-1),
                "design": digest})
            self.dist_pub.publish(data)
            self._tap(name, data, t_ns, k)
        name = topics.PLANT_STATE.name
        if self.state_pub is not None and (name in self.taps
                                           or self.state_pub.get_subscription_count()):
            x = states[self.state_rows]
            data = self.codec[name].encode({
                "header": header, "k": k, "nodes": self.state_nodes, "f": x[:, 0:3],
                "m": x[:, 3:6], "v": x[:, 6:9], "omega": x[:, 9:12], "design": digest})
            self.state_pub.publish(data)
            self._tap(name, data, t_ns, k)

    def diagnostics_stamp(self) -> Any:
        """Lockstep: the sim time of the newest step published (the plant is the clock the
        other nodes follow under ``use_sim_time``); realtime: the wall clock."""
        if self.mode != "lockstep":
            return super().diagnostics_stamp()
        from builtin_interfaces.msg import Time  # type: ignore[import-untyped]

        sec, nanosec = divmod(self.t_step_ns, 1_000_000_000)
        return Time(sec=sec, nanosec=nanosec)

    def _tap(self, topic: str, data: bytes, t_ns: int, k: int | None) -> None:
        tap = self.taps.get(topic)
        if tap is not None:
            tap.write(data, time.time_ns(), t_ns, k)

    def _advance(self, rate: np.ndarray[Any, Any], index: int) -> None:
        self.plant.advance(rate, self.w)
        self.applied_index = index
        self.applied_rate = rate
        self.k += 1
        for old in [j for j in self.cmds if j < self.k - self.d - 2]:
            del self.cmds[old]
            self.arrived.pop(old, None)
        if self.n_steps is not None and self.k >= self.n_steps:
            self._finish()

    def _finish(self) -> None:
        self.finished_at = time.monotonic()
        self.finished = True
        self.waiting = False
        # Leave the loop topics: the controller sees the plant gone (no sensor publisher) and
        # its watchdog stops deciding steps nobody applies.
        self.destroy_subscription(self.cmd_sub)
        self.destroy_publisher(self.sensor_pub)
        self._predict(self.k)
        self.publish_diagnostics()
        self.write_summary()
        self.log.info(f"finished {self.k} steps")

    # -- lockstep --------------------------------------------------------------------------
    def _pump_step(self) -> None:
        """Publish the next step (lockstep), or in open loop also advance it."""
        if self.finished or self.waiting:
            return
        if self.flow_steps and self.k and self.k % self.flow_steps == 0 and not self._acked():
            if self._retry_timer is None:
                self._retry_timer = self.create_timer(0.001, self._retry, clock=self.steady)
            return
        self._publish_step()
        if self.open_loop:
            self._advance(np.zeros(self.n_act), -1)
            if not self.finished:
                self._pump.trigger()
            return
        self.waiting = True
        self.wait_since = time.monotonic()

    def _acked(self) -> bool:
        from rclpy.duration import Duration

        zero = Duration(seconds=0)
        pubs = [self.sensor_pub, self.dist_pub, self.clock_pub, self.state_pub]
        return all(p.wait_for_all_acked(zero) for p in pubs if p is not None)

    def _retry(self) -> None:
        if self._acked() or time.monotonic() - self.wait_since > 5.0:
            assert self._retry_timer is not None
            self._retry_timer.cancel()
            self.destroy_timer(self._retry_timer)
            self._retry_timer = None
            self._pump.trigger()

    def _watch_lockstep(self) -> None:
        now = time.monotonic()
        if self.waiting and self.resend_period > 0 and now - self._sent_at > self.resend_period:
            self.sensor_pub.publish(self._last_sensor)  # not recorded again
            self._sent_at = now
            self.resent += 1
        if self.waiting and now - self.wait_since > self.step_timeout:
            rejected = dict(self.burst.counts)
            self.error = (f"no actuator command for step {self.k} within "
                          f"{self.step_timeout:g} s (are estimator and lqr running?"
                          + (f" rejected commands: {rejected}" if rejected else "") + ")")
            self.fatal = RuntimeError(self.error)
            self.log.error(self.error)
            self._finish()

    # -- commands --------------------------------------------------------------------------
    def _command_from(self, data: bytes, info: dict[str, Any]) -> tuple[int, Any, Any] | None:
        """(k, rate, message) of a command the plant can use now; None when it is rejected
        (counted) or repeats one already applied."""
        name = topics.ACTUATOR_COMMAND.name
        msg = self.admit(self.codec[name], name, data, info)
        if msg is None:
            return None
        k = int(msg.k)
        rate = self.accept_vector(name, k, msg.ua_dot, self.n_act, "ua_dot")
        if rate is None:
            return None
        if k >= self.k + (0 if self.mode == "realtime" else 1):
            self.burst.reject("future_step", f"actuator_command k={k}: the plant is at step "
                              f"{self.k}")
            return None
        if self.mode == "lockstep" and self.k - 2 <= k < self.k:
            self.repeated += 1  # answer to a re-sent step that had its command already
            return None
        if k in self.cmds or (self.mode == "lockstep" and (k != self.k or not self.waiting)):
            self.burst.reject("stale_step", f"actuator_command k={k}: already received or "
                              f"past (plant at step {self.k})")
            return None
        return k, rate, msg

    def _on_command(self, data: bytes, info: dict[str, Any]) -> None:
        if self.open_loop or self.finished:
            return
        t = int(info.get("received_timestamp") or time.time_ns())
        got = self._command_from(data, info)
        if got is None:
            return
        k, rate, msg = got
        t0 = self.t_pub.pop(k, None)
        if t0 is not None:
            self.latency.add(t - t0)
        for old in [j for j in self.t_pub if j < k - 1000]:
            del self.t_pub[old]
        self.cmds[k] = rate
        self._tap(topics.ACTUATOR_COMMAND.name, data,
                  msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, k)
        if self.mode == "realtime":
            self.arrived[k] = t
            self.newest_command = max(self.newest_command, k)
            self.command_age.add(t - self.wall0 - round(k * self.dt * 1e9))
            if k < self.k - self.d:
                self.late_commands += 1
            return
        self.waiting = False
        j = k - self.d
        self._advance(self.cmds[j] if j >= 0 else np.zeros(self.n_act), j if j >= 0 else -1)
        if not self.finished:
            self._pump_step()

    # -- realtime --------------------------------------------------------------------------
    def _tick(self) -> None:
        """Run the steps the wall clock asks for: step k is due at t0 + k dt. A tick that
        finds more than one step due (the plant itself fell behind) runs them back to back,
        up to `_CATCH_UP`; beyond that the time grid is moved (both counted)."""
        if self.finished:
            return
        now = time.monotonic()
        if self.t0 is None:
            # The time grid is the timer's own: this tick's nominal time is the next call's
            # minus one period (the first callback may come late; a grid started at the
            # callback would put every later tick early or late by that much, and the
            # deadlines with it).
            until = self._tick_timer.time_until_next_call()
            self.t0 = now + (until or 0) * 1e-9 - self.dt
            self.t0 = min(self.t0, now)
            self.wall0 = time.time_ns() - round((now - self.t0) * 1e9)
        due = int((now - self.t0) / self.dt) + 1 - self.k
        if due > _CATCH_UP:
            self.skipped_periods += due - _CATCH_UP
            self.t0 += (due - _CATCH_UP) * self.dt
            self.wall0 += round((due - _CATCH_UP) * self.dt * 1e9)
            due = _CATCH_UP
        if due > 1:
            self.tick_overruns += due - 1
        for _ in range(due):
            self._realtime_step()
            if self.finished:
                self._tick_timer.cancel()
                return

    def _realtime_step(self) -> None:
        k = self.k
        assert self.t0 is not None
        self.tick_late.add(round((time.monotonic() - self.t0 - k * self.dt) * 1e9))
        if self.open_loop:
            rate, index = np.zeros(self.n_act), -1
        else:
            # A command that arrived before this step's deadline is on time even when the
            # executor has not handed it over yet (a tick and a command in the same wake-up:
            # timers run first; catch-up steps run back to back inside one tick); one that
            # arrived after it is applied if it is the one due, but counted as a miss (its
            # receive timestamp, from the middleware, against the deadline t0 + k dt).
            take_queued(self.cmd_sub)
            due = k - self.d
            if due >= 0:
                self.due_steps += 1
            if due in self.cmds:
                rate, index = self.cmds[due], due
                deadline = self.wall0 + round(k * self.dt * 1e9)
                if self.arrived.get(due, 0) > deadline:
                    self.deadline_misses += 1
                    self.late_applied += 1
            else:
                older = [j for j in self.cmds if j < due]
                if due >= 0:
                    self.deadline_misses += 1
                index = max(older) if older else -1
                rate = self.cmds[index] if older else np.zeros(self.n_act)
            rate = self._safe_state(due, index, rate)
        self._publish_step()
        self._advance(rate, index)

    def _safe_state(self, due: int, index: int, rate: np.ndarray[Any, Any]
                    ) -> np.ndarray[Any, Any]:
        """Realtime: the rate to apply for the command ``due`` when the newest command at hand
        is ``index`` — ``rate``, unless no fresh command came for ``command_timeout_periods``
        periods (a dead controller or a cut link): then the plant's own safe state (zero
        rate, hold ua, then decay to 0 V; trips counted, recovery when commands return).
        Before the first command the plant applies zero rate anyway. ``index`` is -1 once the
        commands at hand have aged out (`_advance` keeps the last few): the newest command
        ever received is the reference then."""
        index = max(index, self.newest_command)
        if index < 0 or due < 0:
            return rate
        was = self.safe.tripped
        if not self.safe.check(due, index):
            if was:
                self.log.info(f"commands are back at step {self.k}: safe state left")
            return rate
        if not was:
            self.log.warning(f"no fresh command since command {index} (> "
                             f"{self.safe.periods} periods) at step {self.k}: safe state (zero "
                             f"rate, hold ua {self.safe.hold_periods} periods, then decay at "
                             f"{self.safe.decay_rate:g} V/s)")
            self.publish_diagnostics()
        self.safe_steps += 1
        return safe_rate(self.plant.ua, self.safe.since_trip, self.safe, self.dt)

    # -- reporting -------------------------------------------------------------------------
    def rms(self) -> dict[str, list[float]]:
        """RMS over the steps run of the rms_node's F, M, V, Ω perturbation (3-vectors)."""
        r = np.sqrt(self.sumsq / max(self.n_pub, 1))
        return {"F": r[0:3].tolist(), "M": r[3:6].tolist(), "V": r[6:9].tolist(),
                "Omega": r[9:12].tolist()}

    def _predict(self, steps: int) -> None:
        """Set the prediction for the ``steps`` run, at its end.

        Not in a thread at start-up: that thread shared the plant's lazily built model with
        the next node's construction, and a test run hung in both, spinning.
        """
        if steps:
            self._predicted, self._predicted_dither = self._predicted_rms(steps)

    def _predicted_rms(self, steps: int) -> tuple[dict[str, dict[str, list[float]]],
                                                  dict[str, dict[str, list[float]]] | None]:
        """The RMS the linear analysis predicts for this run's noise and ``steps``, closed
        (the design's controller; not in open loop) and open loop, at ``rms_node``
        (:func:`blade_model.sampled_loop.predicted_rms`; the nonlinear plant's
        linearization); about half a second. With the LQR's dither (``dither_*``) the closed
        loop's is the total ``sqrt(noise² + dither²)`` and the dither's own part
        (:func:`blade_model.sampled_loop.dither_rms`: the same multisine as the LQR's, over
        this run from rest like the noise's — not the periodic steady state, which a lightly
        damped loop is far from reaching in a run) is the second value; about 2 s more."""
        kind = "linear" if self.kind == "nonlinear" else self.kind
        df = self.design.file
        out = {}
        part = None
        for name, ctl in (("open", None), ("closed", None if self.open_loop else df)):
            if name == "closed" and ctl is None:
                continue
            r = predicted_rms(ctl, self.linear_plant, kind, self.zs, df.filter, self.noise,
                              steps, self.dt, df.params.modes, self.rms_node)
            if name == "closed" and self.dither is not None:
                dr = dither_rms(ctl, self.linear_plant, kind, self.zs, df.filter,
                                Dither(self.dither, self.n_act, self.dt), self.dt,
                                df.params.modes, self.rms_node, steps=steps)
                r = combined_rms(r, dr)
                part = {"closed": {key: val.tolist() for key, val in dr.items()}}
            out[name] = {key: val.tolist() for key, val in r.items()}
        return out, part

    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        wall = None
        if self.started_at is not None:
            wall = (self.finished_at or time.monotonic()) - self.started_at
        on_time = (1.0 - self.deadline_misses / self.due_steps) if self.due_steps else None
        return {
            "node": "blade_sim", "mode": self.mode, "design": self.design.digest,
            "steps": self.k, "requested_steps": self.n_steps,
            "open_loop": self.open_loop, "seed": int(self.values["seed"]),
            "delay_steps": self.d, "deadline_misses": self.deadline_misses,
            "due_steps": self.due_steps, "on_time_fraction": on_time,
            "late_commands": self.late_commands, "late_applied": self.late_applied,
            "tick_overruns": self.tick_overruns,
            "resent_sensor_messages": self.resent, "repeated_commands": self.repeated,
            "skipped_periods": self.skipped_periods,
            "realtime_factor": (self.k * self.dt / wall) if wall else None,
            "latency_us": self.latency.summary_us(), "latency_samples": self.latency.n,
            "tick_lateness_us": self.tick_late.summary_us(),
            "command_age_us": self.command_age.summary_us(),
            "on_time_by_delay": {str(d): self.command_age.fraction_below(d * self.dt * 1e9)
                                 for d in range(1, MAX_DELAY_STEPS + 1)
                                 } if self.command_age.n else None,
            "clamp_count": self.plant.clamp_count, "slew_count": self.plant.slew_count,
            "safe_trips": self.safe.trips, "safe_steps": self.safe_steps,
            "safe_tripped": self.safe.tripped, "rms_node": self.rms_node,
            "rms": self.rms(), "rejected": dict(self.burst.counts),
            "wall_time_s": wall, "steps_per_s": (self.k / wall) if wall else None,
            "error": self.error, "plant": self.kind, "structural_damping": self.zs,
            "stability": None if self.stability is None else self.stability.as_dict(),
            "predicted_rms": self._predicted,
            "predicted_rms_dither": self._predicted_dither,
            "predicted_dither": None if self.dither is None else self.dither.describe(),
            "recorded": None if self.recorder is None else self.recorder.counter_summary(),
            **self.security_counters(), **self.runtime_counters(),
        }

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message): ERROR on a run error, hostile inputs
        (unauthenticated, foreign writer or design) or in the safe state; WARN on other
        rejected commands and deadline misses."""
        if self.error:
            return 2, self.error
        hostile = self.security_status()
        if hostile is not None:
            return hostile[0], f"step {self.k}; {hostile[1]}"
        if self.safe.tripped:
            return 2, (f"SAFE STATE since step {self.k - self.safe.since_trip}: no fresh "
                       f"command for > {self.safe.periods} periods")
        if self.started_at is None:
            return 0, f"waiting for {self.expected} subscribers / the lqr"
        warnings = [f"{n} {what}" for n, what in ((self.burst.total, "rejected commands"),
                                                   (self.deadline_misses, "deadline misses"))
                    if n]
        return (1 if warnings else 0), "; ".join([f"step {self.k}", *warnings])

"""`LoopNode`: the base class of the three loop nodes (plant, estimator, LQR).

It declares the design parameters and the node's own (:class:`blade_ros.params.ParamSpec`),
loads the design (:mod:`blade_node_base.design`), publishes ``diagnostics``, writes the
summary file, admits incoming messages (authentication, the pinned writer, the design digest)
and makes the order check of each input topic (:class:`blade_loop.sequence.StepSequence`).
Nothing here computes physics or decides a step: designs come from
:mod:`blade_model.designfile` / :func:`blade_model.control.design`, the loop's semantics from
the loop layer (:mod:`blade_loop`).
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

from rclpy.node import Node

from blade_loop.checks import Rejections
from blade_loop.sequence import StepSequence
from blade_loop.verdict import node_summary
from blade_model.jsonsafe import strict
from blade_ros.errors import ParameterError
from blade_ros.params import ParamSpec, declare

from .auth import (
    HOSTILE_REASONS,
    KEY_ENV,
    RUN_BYTES,
    Authenticator,
    WriterPin,
    parse_run,
    read_key,
)
from .design import DESIGN_PARAMETERS, MODES, NodeDesign, load_node_design
from .errors import NodeConfigError
from .wire import FlatCodec, RunIdentity, pub_options

__all__ = ["LoopNode", "write_atomic"]


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it (a reader never sees a
    partial file).

    Raises:
        OSError: the file cannot be written.
    """
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


class LoopNode(Node):
    """Base of the loop nodes: subclasses pass their parameter specs to ``__init__`` and
    implement :meth:`counters` and :meth:`status`.

    Attributes:
        values: every declared parameter's value.
        design: the design the node runs on.
        mode: ``lockstep`` | ``realtime``.
        rejections: rejected messages, counted per reason.
        finished: the node has done its job (the process may stop unless ``linger``).
        fatal: an error that ends the node's process (reported with its exit code).
        companions: objects with a ``node`` to spin on the same executor and a
            ``finish(executor)`` to call at the end (the plant's composed recorder).
    """

    finished: bool = False
    linger: bool = False
    fatal: BaseException | None = None
    #: the time (ns) of the loop's clock when this node is its source (the plant in lockstep)
    clock_ns: int | None = None
    #: this node draws the run's identity when no ``run_nonce`` is given (the plant)
    RUN_SOURCE = False

    def __init__(self, name: str, parameters: Mapping[str, ParamSpec], *,
                 context: Any = None, **kwargs: Any) -> None:
        super().__init__(name, context=context, **kwargs)
        self.companions: list[Any] = []
        try:
            self.values: dict[str, Any] = declare(self, {**DESIGN_PARAMETERS, **parameters},
                                                  read_only=True)
        except ParameterError as exc:
            raise NodeConfigError(str(exc)) from None
        mode = str(self.values["mode"])
        if mode not in MODES:
            msg = f"parameter mode={mode!r}: expected one of {', '.join(MODES)}"
            raise NodeConfigError(msg)
        self.mode = mode
        self.log: Any = self.get_logger()  # type: ignore[no-untyped-call]
        self.design: NodeDesign = load_node_design(self.values, self.log.info)
        self.rejections = Rejections(self.log.warning, float(self.values["burst_quiet"]))
        self.key = self._load_key()
        nonce = str(self.values["run_nonce"])
        run = None
        if nonce:
            run = parse_run(nonce)
        elif self.RUN_SOURCE:
            run = secrets.token_bytes(RUN_BYTES)
        self.run = RunIdentity(run)
        self.pins: dict[str, WriterPin] = {}
        self.own_writers: dict[str, str] = {}  # topic -> the GID (hex) of this node's writer
        self.sequences: list[StepSequence] = []
        self.unpinned = 0  # inputs without a publisher GID (rclpy's executors)
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType

        from blade_ros import topics

        self._diag_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, topics.qos_profile(topics.DIAGNOSTICS.qos),
            **pub_options())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = float(self.values["diagnostics_period"])
        if period > 0:
            self.create_timer(period, self.publish_diagnostics, clock=self.steady)
        if self.mode == "lockstep" and not self.RUN_SOURCE:  # the plant's /clock is the time
            from rclpy.parameter import Parameter

            self.set_parameters([Parameter("use_sim_time", value=True)])  # type: ignore[no-untyped-call]
        if not self.RUN_SOURCE and not bool(self.values["persist"]):
            self._plant_seen, self._plant_gone = False, 0
            self.create_timer(0.5, self._watch_plant, clock=self.steady)
        # Read-only once running: a set (any peer can call the parameter services) is refused
        # and counted as hostile; get / list / describe keep working.
        self.add_pre_set_parameters_callback(self._count_parameter_set)
        self.add_on_set_parameters_callback(self._refuse_parameter_set)
        self.log.info(f"{self.mode} mode, {self.design.describe()}")

    def _watch_plant(self) -> None:
        """Finish once the plant has been in the graph and left it (its ``sensor_voltages``
        publisher gone for two checks): a node started by hand stops with its loop."""
        from blade_ros import topics

        if self.count_publishers(topics.SENSOR_VOLTAGES.name) > 0:
            self._plant_seen, self._plant_gone = True, 0
            return
        self._plant_gone += self._plant_seen
        if self._plant_gone >= 2 and not self.finished:
            self.finish_run()

    def finish_run(self) -> None:
        """The node's part of the run is done: write its summary, say what it did (one
        paragraph, `blade_loop.verdict.node_summary`), and let its process end."""
        self.finished = True
        self.publish_diagnostics()
        self.write_summary()
        self.log.info(node_summary(self.counters()))

    def _count_parameter_set(self, params: list[Any]) -> list[Any]:
        for p in params:
            self.rejections.reject("parameter_set", f"set_parameters {p.name}={p.value!r} "
                                   "refused: the parameters of a running loop node are "
                                   "read-only (re-arm a tripped monitor with `blade rearm`)")
        return params

    def _refuse_parameter_set(self, params: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]

        del params
        return SetParametersResult(successful=False, reason="the parameters of a running loop "
                                   "node are read-only")

    def _load_key(self) -> bytes | None:
        """The run key (None: ``authenticate`` false), from ``auth_key_file`` or `KEY_ENV`."""
        if not bool(self.values["authenticate"]):
            self.get_logger().warning(  # type: ignore[no-untyped-call]
                "authenticate:=false: loop messages are neither signed nor checked; any "
                "participant of the domain can feed this node")
            return None
        path = str(self.values["auth_key_file"]) or os.environ.get(KEY_ENV, "")
        if not path:
            msg = ("no loop key: parameter auth_key_file (or $" + KEY_ENV + ") must name the "
                   "run's key file (`blade keygen FILE`; `blade loop` makes one per run), or "
                   "set authenticate:=false to run without message authentication")
            raise NodeConfigError(msg)
        return read_key(path)

    def make_codec(self, spec: Any, publisher: Any = None) -> FlatCodec:
        """The flat codec of loop topic ``spec`` (a `blade_ros.topics.TopicSpec`), signing and
        checking with the run key for this node's run; ``publisher``: this node's publisher of
        the topic, whose GID its tags carry (see `blade_node_base.auth`)."""
        from blade_ros.rcl_compat import publisher_gid

        auth = None if self.key is None else Authenticator(self.key, spec.name)
        codec = FlatCodec(spec.type_name, auth, self.run)
        if publisher is not None and auth is not None:
            try:
                codec.writer = publisher_gid(publisher)
            except OSError as exc:
                msg = f"{spec.name}: the tags need this publisher's GID: {exc}"
                raise NodeConfigError(msg) from None
            self.own_writers[spec.name] = codec.writer.hex()
        return codec

    def subscribe_pinned(self, spec: Any, callback: Any, *, poll_only: bool = False,
                         pinned: bool = True) -> Any:
        """A raw subscription of loop topic ``spec`` whose ``callback(data, info)`` gets the
        publisher's GID (`blade_ros.rcl_compat`); its writer is pinned by `admit` and
        `accepted` (``pinned`` false: any authentic writer, e.g. an operator's requests).
        ``poll_only``: not waited on by the executor (the node takes its messages itself).
        A message larger than any of this design (`blade_ros.topics.max_message_bytes`) is
        dropped before it is copied into Python (`_oversized`): ``callback`` never sees it."""
        from blade_ros import topics
        from blade_ros.executor import mark_subscription
        from blade_ros.rcl_compat import gid_take_unavailable_reason

        from .wire import sub_options

        why = gid_take_unavailable_reason()
        if why and not self.pins:
            self.log.warning(f"publisher GIDs unavailable ({why}): inputs cannot be pinned to "
                             "their writer (counted as unpinned); authentication still holds")

        des = self.design
        limit = topics.max_message_bytes(spec, {
            "n_sensors": des.array("C").shape[0], "n_actuators": des.array("Bd").shape[1],
            "n_x": des.array("Ad").shape[0]})

        def take(data: bytes, info: dict[str, Any]) -> None:
            if "oversized" in info:
                self._oversized(spec.name, limit, info)
            else:
                callback(data, info)

        sub = self.create_subscription(
            topics.message_class(spec.type_name), spec.name, cast(Any, take),
            topics.loop_qos(spec, self.mode), raw=True, **sub_options())
        mark_subscription(sub, with_source=True, poll_only=poll_only, max_bytes=limit)
        if pinned:
            self.pins[spec.name] = WriterPin(lambda: self._writers(spec.name))
        return sub

    def _oversized(self, topic: str, limit: int, info: Mapping[str, Any]) -> None:
        """A message above the largest of this design (``limit`` bytes) was dropped before it
        was copied into Python: rejected (``oversized``, hostile) and its writer banned."""
        gid = info.get("publisher_gid")
        self.rejections.reject("oversized", (
            f"{topic}: a message of {info['oversized']} bytes from writer "
            f"{(gid or b'').hex() or '(unknown)'}, more than the {limit} bytes any message of "
            "this design has; dropped unread, its writer banned"))
        if topic in self.pins:
            self.pins[topic].ban(gid)

    def sequence(self, topic: str) -> StepSequence:
        """The order check of input ``topic`` (rejections counted in `rejections`)."""
        seq = StepSequence(topic, self.mode, self.design.dt, int(self.values["max_step_jump"]),
                           self.rejections, self.log)
        self.sequences.append(seq)
        return seq

    def make_watchdog(self, periods: str, hold: str, decay: str) -> Any:
        """A `blade_model.feedback.Watchdog` from the parameters named ``periods`` (>= 1),
        ``hold`` (periods) and ``decay`` (V/s)."""
        from blade_model.feedback import Watchdog

        n = int(self.values[periods])
        if n < 1:
            msg = f"parameter {periods}={n}: must be >= 1"
            raise NodeConfigError(msg)
        return Watchdog(n, int(self.values[hold]), float(self.values[decay]))

    def _writers(self, topic: str) -> set[bytes]:
        return {bytes(e.endpoint_gid) for e in self.get_publishers_info_by_topic(topic)}

    def admit(self, codec: FlatCodec, topic: str, data: bytes, info: Mapping[str, Any]
              ) -> Any:
        """The message in ``data`` if it may enter the loop, else None (rejected, counted per
        reason, logged once per burst): in this order — a banned writer (dropped before
        decoding), undecodable bytes or a missing or wrong authentication tag for the writer
        it came from (the writer is banned, unless it is the pinned one), another run's
        message (banned too), another writer than the pinned one, another design. The writer
        is pinned only once the loop layer accepted its message too (`accepted`)."""
        gid = info.get("publisher_gid")
        pin = self.pins[topic]
        if gid is not None and gid in pin.banned:
            self.rejections.reject("banned_writer", f"{topic}: writer {gid.hex()} is banned (it "
                                   "sent unauthenticated messages)")
            return None
        msg = self._authentic(codec, topic, data, gid)
        if msg is None:
            pin.ban(gid)
            return None
        if gid is None:
            self.unpinned += 1
        elif pin.check(gid) == "foreign_writer":
            self.rejections.reject("foreign_writer", f"{topic} k={msg.k}: authenticated but "
                                   f"from writer {gid.hex()}, not the pinned "
                                   f"{(pin.pinned or b'').hex()} (a second node with the run "
                                   "key)")
            return None
        if msg.design != self.design.digest:
            self.rejections.reject("foreign_design", (
                f"{topic} k={msg.k}: a message of design {msg.design[:12] or '(none)'}: this "
                f"node runs {self.design.describe()}; all loop nodes must load the same design "
                "(same blade, rate, structural damping, delay, modes and weights)"))
            return None
        return msg

    def _authentic(self, codec: FlatCodec, topic: str, data: bytes, gid: bytes | None) -> Any:
        """The decoded message if its tag is valid for writer ``gid`` and of this run (the
        first one gives a node without a run its run), else None (rejected, counted)."""
        msg = self.decode(codec, topic, data)
        if msg is None:
            return None
        run = codec.verify(data, msg, gid)
        writer = (gid or b"").hex() or "(unknown)"
        if run is None:
            self.rejections.reject("unauthenticated", (
                f"{topic} k={msg.k}: no valid authentication tag for writer {writer} (another "
                "participant publishes or relays on the loop topics, or a node has another run "
                "key); its writer is banned"
                + ("" if gid is not None else
                   " — this executor gives no publisher GID, which the tags need")))
            return None
        if self.key is not None and self.run.value is None:
            self.run.value = run  # the plant's run, from its first authentic message
            self.log.info(f"{topic}: joined run {run.hex()} (writer {writer})")
        elif self.key is not None and run != self.run.value:
            self.rejections.reject("foreign_run", f"{topic} k={msg.k}: authentic, but of run "
                                   f"{run.hex()}, not this run {(self.run.value or b'').hex()} "
                                   f"(a replay of another run, from writer {writer}); its "
                                   "writer is banned")
            return None
        return msg

    def accepted(self, topic: str, info: Mapping[str, Any]) -> None:
        """The loop layer accepted the message admitted from ``info``'s writer: pin it (or move
        the pin to it when the pinned writer has left the graph, said and counted)."""
        gid = info.get("publisher_gid")
        if gid is not None and self.pins[topic].confirm(gid):
            self.log.warning(f"{topic}: the pinned writer left the graph; pinned the new "
                             f"writer {gid.hex()} (a restarted node)")

    # to implement
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        raise NotImplementedError

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message)."""
        raise NotImplementedError

    def runtime_counters(self) -> dict[str, Any]:
        """Whether the node follows /clock, its clock's time now (ns), the SCHED_FIFO
        priority of the thread spinning it (0: the default scheduler) and the process's
        resident memory now and at its peak (`blade_ros.memory.resident_mb`)."""
        from blade_ros.memory import resident_mb
        from blade_ros.rtsched import current_priority

        return {"use_sim_time": bool(self.get_parameter("use_sim_time").value),
                "node_time_ns": int(self.get_clock().now().nanoseconds),
                "rt_priority": current_priority(), **resident_mb()}

    def decode(self, codec: Any, topic: str, data: bytes) -> Any:
        """The message in ``data`` (:class:`blade_node_base.wire.FlatCodec`), or None when the
        bytes are not one (rejected as ``undecodable``, counted, logged once per burst)."""
        try:
            return codec.decode(data)
        except ValueError as exc:  # blade_ros.cdr.CdrError
            self.rejections.reject("undecodable", f"{topic}: {exc}")
            return None

    def security_counters(self) -> dict[str, Any]:
        """Pinned writers, re-pins, banned writers, resynchronisations, unpinned inputs."""
        return {"run": (self.run.value or b"").hex(), "writers": self.own_writers,
                "pinned_writers": {t: (p.pinned or b"").hex() for t, p in self.pins.items()},
                "repins": sum(p.repins for p in self.pins.values()),
                "banned_writers": sorted(g.hex() for p in self.pins.values()
                                         for g in p.banned)[:20],
                "resyncs": sum(s.resyncs for s in self.sequences), "unpinned": self.unpinned,
                "authenticated": self.key is not None}

    def security_status(self) -> tuple[int, str] | None:
        """ERROR while messages of another design or unauthenticated ones arrive (the loop is
        misconfigured or attacked), None otherwise."""
        c = self.rejections.counts
        bad = {r: c[r] for r in HOSTILE_REASONS if c.get(r)}
        if not bad:
            return None
        return 2, "rejected " + ", ".join(f"{n} {r}" for r, n in bad.items())

    def publish_diagnostics(self) -> None:
        """Publish this node's status and counters on ``diagnostics``."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message = self.status()
        st = DiagnosticStatus()
        st.level = bytes([level])
        st.name = f"{self.get_name()}: {self.get_fully_qualified_name()}"
        st.message = message
        st.hardware_id = self.design.digest
        st.values = [KeyValue(key=k, value=v if isinstance(v, str)
                              else json.dumps(strict(v), allow_nan=False))
                     for k, v in self.counters().items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.diagnostics_stamp()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def diagnostics_stamp(self) -> Any:
        """Stamp of this node's diagnostics: its own `clock_ns` when it is the loop's clock
        (the plant in lockstep), else its ROS clock (sim time under ``use_sim_time``, which
        the bringup sets in lockstep: one clock per recording)."""
        if self.clock_ns is None:
            return self.get_clock().now().to_msg()
        from builtin_interfaces.msg import Time  # type: ignore[import-untyped]

        sec, nanosec = divmod(self.clock_ns, 1_000_000_000)
        return Time(sec=sec, nanosec=nanosec)

    def write_summary(self) -> None:
        """Write :meth:`counters` to ``summary_file`` (atomically) if one is set."""
        path = str(self.values.get("summary_file", ""))
        if not path:
            return
        write_atomic(Path(path), json.dumps(strict(self.counters()), indent=1, allow_nan=False))

    def close(self) -> None:
        """At the end of the run (before the node is destroyed): write the summary."""
        self.write_summary()

    def finish_companions(self, executor: Any) -> None:
        """Finish every companion on ``executor`` (which spins their nodes), then destroy
        their nodes; a companion's error becomes :attr:`fatal` (the first one is kept)."""
        from blade_ros.errors import BladeRosError

        for c in self.companions:
            try:
                c.finish(executor)
            except BladeRosError as exc:
                self.log.error(str(exc))
                if self.fatal is None:
                    self.fatal = exc
            executor.remove_node(c.node)
            c.node.destroy_node()
        self.companions.clear()


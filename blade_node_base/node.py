"""`LoopNode`: the base class of the three loop nodes (plant, estimator, LQR).

It declares the design parameters and the node's own (:class:`blade_ros.params.ParamSpec`),
loads the design (:mod:`blade_node_base.design`), publishes ``diagnostics``, writes the
summary file, checks the design digest and the step order of incoming messages. Nothing here
computes physics: designs come from :mod:`blade_model.designfile` /
:func:`blade_model.control.design`, the loop's numerics from :mod:`blade_model.closed_loop`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rclpy.node import Node

from blade_model.jsonsafe import strict
from blade_ros.errors import ParameterError
from blade_ros.params import ParamSpec, declare

from .auth import HOSTILE_REASONS, KEY_ENV, Authenticator, WriterPin, read_key
from .checks import BurstLog, FloatArray, check_vector
from .design import DESIGN_PARAMETERS, MODES, NodeDesign, load_node_design
from .errors import NodeConfigError
from .wire import FlatCodec, pub_options

__all__ = ["HELD_MAX", "LoopNode"]

#: Most outgoing messages a node holds before its expected subscribers have matched (older
#: ones are dropped and counted: a subscriber that never matches must not grow the node).
HELD_MAX = 1000

#: Realtime: how far a step index may run ahead of its stamps (ns) before it is poisoned.
_STAMP_SLACK_NS = 50_000_000


class LoopNode(Node):
    """Base of the loop nodes: subclasses pass their parameter specs to ``__init__`` and
    implement :meth:`counters` and :meth:`status`.

    Attributes:
        values: every declared parameter's value.
        design: the design the node runs on.
        mode: ``lockstep`` | ``realtime``.
        burst: rejected messages, counted per reason.
        finished: the node has done its job (the process may stop unless ``linger``).
        fatal: an error that ends the node's process (reported with its exit code).
        companions: objects with a ``node`` to spin on the same executor and a
            ``finish(executor)`` to call at the end (the plant's composed recorder).
    """

    finished: bool = False
    linger: bool = False
    fatal: BaseException | None = None

    def __init__(self, name: str, parameters: Mapping[str, ParamSpec], *,
                 context: Any = None, **kwargs: Any) -> None:
        super().__init__(name, context=context, **kwargs)
        self.companions: list[Any] = []
        try:
            self.values: dict[str, Any] = declare(self, {**DESIGN_PARAMETERS, **parameters})
        except ParameterError as exc:
            raise NodeConfigError(str(exc)) from None
        mode = str(self.values["mode"])
        if mode not in MODES:
            msg = f"parameter mode={mode!r}: expected one of {', '.join(MODES)}"
            raise NodeConfigError(msg)
        self.mode = mode
        self.design: NodeDesign = load_node_design(self.values)
        self.log: Any = self.get_logger()  # type: ignore[no-untyped-call]
        self.burst = BurstLog(self.log.warning, float(self.values["burst_quiet"]))
        self.max_jump = int(self.values["max_step_jump"])
        self.key = self._load_key()
        self.pins: dict[str, WriterPin] = {}
        self.resyncs = 0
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
        self.log.info(f"{self.mode} mode, {self.design.describe()}")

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

    def make_codec(self, spec: Any) -> FlatCodec:
        """The flat codec of loop topic ``spec`` (a `blade_ros.topics.TopicSpec`), signing and
        checking with the run key."""
        auth = None if self.key is None else Authenticator(self.key, spec.name)
        return FlatCodec(spec.type_name, auth)

    def input(self, spec: Any, callback: Any, *, poll_only: bool = False) -> Any:
        """A raw subscription of loop topic ``spec`` whose ``callback(data, info)`` gets the
        publisher's GID (`blade_ros.rcl_compat`); its writer is pinned by `admit`."""
        from blade_ros import topics
        from blade_ros.executor import mark_subscription
        from blade_ros.rcl_compat import gid_take_unavailable_reason

        from .wire import sub_options

        why = gid_take_unavailable_reason()
        if why and not self.pins:
            self.log.warning(f"publisher GIDs unavailable ({why}): inputs cannot be pinned to "
                             "their writer (counted as unpinned); authentication still holds")

        sub = self.create_subscription(
            topics.message_class(spec.type_name), spec.name, callback,
            topics.loop_qos(spec, self.mode), raw=True, **sub_options())
        mark_subscription(sub, with_source=True, poll_only=poll_only)
        self.pins[spec.name] = WriterPin(lambda: self._writers(spec.name))
        return sub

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
        decoding), undecodable bytes or a missing or wrong authentication tag (the writer is
        banned, unless it is the pinned one), another writer than the pinned one, another
        design."""
        gid = info.get("publisher_gid")
        pin = self.pins[topic]
        if gid is not None and gid in pin.banned:
            self.burst.reject("banned_writer", f"{topic}: writer {gid.hex()} is banned (it "
                              "sent unauthenticated messages)")
            return None
        msg = self.decode(codec, topic, data)
        if msg is None:
            pin.ban(gid)
            return None
        if not codec.authentic(data, msg):
            self.burst.reject("unauthenticated", f"{topic} k={msg.k}: no valid "
                              "authentication tag (another participant publishes on the loop "
                              "topics, or a node has another run key); its writer is banned")
            pin.ban(gid)
            return None
        if gid is None:
            self.unpinned += 1
        else:
            verdict = pin.admit(gid)
            if verdict == "foreign_writer":
                self.burst.reject("foreign_writer", f"{topic} k={msg.k}: authenticated but "
                                  f"from writer {gid.hex()}, not the pinned "
                                  f"{(pin.pinned or b'').hex()} (a replay, or a second node "
                                  "with the run key)")
                return None
            if verdict == "repinned":
                self.log.warning(f"{topic}: the pinned writer left the graph; pinned the new "
                                 f"writer {gid.hex()} (a restarted node)")
        if msg.design != self.design.digest:
            self.burst.reject("foreign_design", (
                f"{topic} k={msg.k}: a message of design {msg.design[:12] or '(none)'}: this "
                f"node runs {self.design.describe()}; all loop nodes must load the same design "
                "(same blade, rate, structural damping, delay, modes and weights)"))
            return None
        return msg

    # to implement
    def counters(self) -> dict[str, Any]:
        """The node's counters (diagnostics values and the summary file)."""
        raise NotImplementedError

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message)."""
        raise NotImplementedError

    def runtime_counters(self) -> dict[str, Any]:
        """Whether the node follows /clock, its clock's time now (ns), and the SCHED_FIFO
        priority of the thread spinning it (0: the default scheduler)."""
        from blade_ros.rtsched import current_priority

        return {"use_sim_time": bool(self.get_parameter("use_sim_time").value),
                "node_time_ns": int(self.get_clock().now().nanoseconds),
                "rt_priority": current_priority()}

    def step_in_order(self, topic: str, msg: Any, last: int | None, last_stamp: int
                      ) -> str:
        """Whether the step of admitted ``msg`` may follow step ``last`` (stamped
        ``last_stamp`` ns): ``"next"`` (in order, a gap up to ``max_step_jump`` included),
        ``"resync"`` (a larger jump whose stamps agree: the writer went on while this node
        heard nothing, e.g. a cut link — the caller restarts its filter), or ``""``
        (rejected, counted, logged once per burst).

        Checked against the stamps: in lockstep the stamp is the step's sim time k dt
        exactly (``stamp_mismatch`` otherwise); in realtime the step may not advance faster
        than the stamps (``step_jump``: a poisoned index). A step not after ``last`` is
        ``stale_step``."""
        k = int(msg.k)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.mode == "lockstep" and stamp != round(k * self.design.dt * 1e9):
            self.burst.reject("stamp_mismatch", f"{topic} k={k}: stamp {stamp} ns is not the "
                              f"step's sim time {round(k * self.design.dt * 1e9)} ns")
            return ""
        if last is None:
            return "next"
        if k <= last:
            self.burst.reject("stale_step", f"{topic} k={k}: not after step {last}")
            return ""
        ahead = (k - last) * self.design.dt * 1e9 - (stamp - last_stamp)
        if self.mode == "realtime" and ahead > _STAMP_SLACK_NS:
            self.burst.reject("step_jump", f"{topic} k={k}: {k - last} steps after {last} in "
                              f"{(stamp - last_stamp) * 1e-9:.3f} s of stamps")
            return ""
        if k - last > self.max_jump:
            self.resyncs += 1
            self.log.warning(f"{topic}: resynchronised at step {k} after a gap of {k - last} "
                             f"steps (> max_step_jump {self.max_jump})")
            return "resync"
        return "next"

    def decode(self, codec: Any, topic: str, data: bytes) -> Any:
        """The message in ``data`` (:class:`blade_node_base.wire.FlatCodec`), or None when the
        bytes are not one (rejected as ``undecodable``, counted, logged once per burst)."""
        try:
            return codec.decode(data)
        except ValueError as exc:  # blade_ros.cdr.CdrError
            self.burst.reject("undecodable", f"{topic}: {exc}")
            return None

    def accept_vector(self, topic: str, k: int, values: Any, length: int, field: str
                      ) -> FloatArray | None:
        """The ``field`` vector of message ``k`` on ``topic``; None when it is not a finite
        vector of ``length`` (the rejection is counted and logged once per burst)."""
        arr, reason, detail = check_vector(values, length, field)
        if arr is None:
            self.burst.reject(reason, f"{topic} k={k}: {detail}")
        return arr

    def security_counters(self) -> dict[str, Any]:
        """Pinned writers, re-pins, banned writers, resynchronisations, unpinned inputs."""
        return {"pinned_writers": {t: (p.pinned or b"").hex() for t, p in self.pins.items()},
                "repins": sum(p.repins for p in self.pins.values()),
                "banned_writers": sum(len(p.banned) for p in self.pins.values()),
                "resyncs": self.resyncs, "unpinned": self.unpinned,
                "authenticated": self.key is not None}

    def security_status(self) -> tuple[int, str] | None:
        """ERROR while messages of another design or unauthenticated ones arrive (the loop is
        misconfigured or attacked), None otherwise."""
        c = self.burst.counts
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
        """Stamp of this node's diagnostics: the node's ROS clock (sim time under
        ``use_sim_time``, which the bringup sets in lockstep: one clock per recording)."""
        return self.get_clock().now().to_msg()

    def write_summary(self) -> None:
        """Write :meth:`counters` to ``summary_file`` (atomically) if one is set."""
        path = str(self.values.get("summary_file", ""))
        if not path:
            return
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(strict(self.counters()), indent=1, allow_nan=False))
        tmp.replace(out)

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


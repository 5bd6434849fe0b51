"""`LoopNode`: the base class of the three loop nodes (plant, estimator, LQR).

It declares the design parameters and the node's own (:class:`blade_ros.params.ParamSpec`),
loads the design (:mod:`blade_node_base.design`), publishes ``diagnostics``, writes the
summary file, checks the design digest and the step order of incoming messages. Nothing here
computes physics: designs come from :mod:`blade_model.designfile` /
:func:`blade_model.control.design`, the loop's numerics from :mod:`blade_model.closed_loop`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node

from blade_ros.errors import ParameterError
from blade_ros.params import ParamSpec, declare

from .checks import BurstLog, FloatArray, check_vector
from .design import DESIGN_PARAMETERS, MODES, NodeDesign, load_node_design
from .errors import DesignMismatchError, NodeConfigError
from .wire import pub_options

__all__ = ["HELD_MAX", "LoopNode"]

#: Most outgoing messages a node holds before its expected subscribers have matched (older
#: ones are dropped and counted: a subscriber that never matches must not grow the node).
HELD_MAX = 1000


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

    def step_in_order(self, topic: str, k: int, last: int | None) -> bool:
        """Whether step ``k`` on ``topic`` may follow ``last``: a step not after ``last`` is
        rejected as ``stale_step``, a jump beyond ``max_step_jump`` as ``step_jump`` (both
        counted and logged once per burst)."""
        if last is None:
            return True
        if k <= last:
            self.burst.reject("stale_step", f"{topic} k={k}: not after step {last}")
            return False
        if k - last > self.max_jump:
            self.burst.reject("step_jump", f"{topic} k={k}: jumps {k - last} steps after {last}")
            return False
        return True

    def decode(self, codec: Any, topic: str, data: bytes) -> Any:
        """The message in ``data`` (:class:`blade_node_base.wire.FlatCodec`), or None when the
        bytes are not one (rejected as ``undecodable``, counted, logged once per burst)."""
        try:
            return codec.decode(data)
        except ValueError as exc:  # blade_ros.cdr.CdrError
            self.burst.reject("undecodable", f"{topic}: {exc}")
            return None

    def accept_vector(self, topic: str, digest: str, k: int, values: Any, length: int,
                      field: str) -> FloatArray | None:
        """The ``field`` vector of message ``k`` on ``topic``, after the design check
        (:meth:`check_digest`); None when it is not a finite vector of ``length`` (the
        rejection is counted and logged once per burst)."""
        self.check_digest(digest, topic)
        arr, reason, detail = check_vector(values, length, field)
        if arr is None:
            self.burst.reject(reason, f"{topic} k={k}: {detail}")
        return arr

    def check_digest(self, frame_digest: str, topic: str) -> None:
        """Refuse a message of another design: raises :class:`DesignMismatchError`."""
        if frame_digest == self.design.digest:
            return
        msg = (f"{self.get_fully_qualified_name()}: refusing {topic} messages of design "
               f"{frame_digest[:12] or '(none)'}: this node runs {self.design.describe()}; "
               "all loop nodes must load the same design (same blade, rate, structural "
               "damping, delay, modes and weights)")
        err = DesignMismatchError(msg)
        self.fatal = err
        raise err

    def publish_diagnostics(self) -> None:
        """Publish this node's status and counters on ``diagnostics``."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message = self.status()
        st = DiagnosticStatus()
        st.level = bytes([level])
        st.name = f"{self.get_name()}: {self.get_fully_qualified_name()}"
        st.message = message
        st.hardware_id = self.design.digest
        st.values = [KeyValue(key=k, value=json.dumps(v) if not isinstance(v, str) else v)
                     for k, v in self.counters().items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def write_summary(self) -> None:
        """Write :meth:`counters` to ``summary_file`` (atomically) if one is set."""
        path = str(self.values.get("summary_file", ""))
        if not path:
            return
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(self.counters(), indent=1, default=_json_default))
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


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    msg = f"not JSON serializable: {type(obj).__name__}"
    raise TypeError(msg)

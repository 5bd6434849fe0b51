"""The single table of the loop's topics: name, message type, QoS, units and array layout.

Nodes, the recorder, replay, the offline analysis and the docs all read `TOPICS`. Names are
*relative* (no leading ``/``) so that ``--ros-args -r __ns:=/blade`` or ``-r name:=other``
remapping works; ``/clock`` is absolute because rclpy's time source subscribes to exactly that
name.

Time-series convention (project-wide): a topic's messages ordered by the control step index
``k`` (0-based, one per control period ``dt``) form its time series; ``header.stamp`` is the time
of step k (sim time in lockstep mode, wall time in real-time mode). Array fields are flat,
row-major; `TopicSpec.layout` gives each array's shape.

This module imports no ROS package at import time; `qos_profile` and `message_class` import
rclpy / the generated message modules lazily.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = [
    "ACTUATOR_COMMAND",
    "CLOCK",
    "DIAGNOSTICS",
    "DIMENSIONS",
    "DISTURBANCE",
    "DITHER",
    "LOOP_TOPICS",
    "MODAL_ESTIMATE",
    "OPERATOR_REQUEST",
    "PLANT_STATE",
    "SENSOR_VOLTAGES",
    "STRING_BYTES",
    "TOPICS",
    "QosKind",
    "TopicSpec",
    "by_name",
    "by_resolved_name",
    "loop_qos",
    "loop_qos_kind",
    "markdown_table",
    "max_message_bytes",
    "message_class",
    "qos_profile",
    "qos_settings",
    "resolve",
]


class QosKind(Enum):
    """The QoS profiles the loop uses (see `qos_settings` for the exact values)."""

    #: Loop data: RELIABLE, KEEP_LAST 1000, VOLATILE (deep history: see `_QOS`).
    LOOP = "loop"
    #: Loop data in realtime mode (`loop_qos`): BEST_EFFORT, KEEP_LAST 4, VOLATILE.
    LOOP_REALTIME = "loop_realtime"
    #: ``/clock``: published RELIABLE, KEEP_LAST 1000, VOLATILE, so the recorder gets every
    #: tick; rclpy's time source subscribes BEST_EFFORT depth 1, which a reliable writer serves.
    CLOCK = "clock"
    #: ``diagnostics``: RELIABLE, KEEP_LAST 10, VOLATILE.
    DIAGNOSTICS = "diagnostics"


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the loop.

    Attributes:
        name: Topic name, relative unless it must be absolute (``/clock``).
        type_name: ROS type, ``pkg/msg/Type``.
        qos: QoS profile kind.
        publisher: The node (package) that publishes it.
        description: What the topic carries.
        units: Unit of each numeric field (field name -> unit).
        layout: Shape of each array field (field name -> shape in words, row-major).
        steps: Its ``k`` is the control step (one message per step: gaps are losses).
        bounds: Length of each array field in the design's dimensions (field name ->
            ``"n"`` or ``"c*n"``, ``n`` one of `DIMENSIONS`): what `max_message_bytes`
            bounds a message by.
    """

    name: str
    type_name: str
    qos: QosKind
    publisher: str
    description: str
    units: dict[str, str] = field(default_factory=dict)
    layout: dict[str, str] = field(default_factory=dict)
    steps: bool = True
    bounds: dict[str, str] = field(default_factory=dict)

    @property
    def has_step_index(self) -> bool:
        """True when the message starts with ``std_msgs/Header header`` + ``uint64 k`` and
        ``k`` is the control step."""
        return self.steps and self.type_name.startswith("msgs_schema/msg/")


SENSOR_VOLTAGES = TopicSpec(
    name="sensor_voltages",
    type_name="msgs_schema/msg/SensorVoltages",
    qos=QosKind.LOOP,
    publisher="blade_sim_node",
    description="Noisy sensor output voltages us_k of control step k.",
    units={"us": "V", "applied_ua_dot": "V/s"},
    layout={"us": "(n_sensors,): one entry per sensor channel",
            "applied_ua_dot": "(n_actuators,) the rate applied over [k-1, k) for command "
            "applied_k (zeros when applied_k = -1)"},
    bounds={"us": "n_sensors", "applied_ua_dot": "n_actuators"},
)
DISTURBANCE = TopicSpec(
    name="disturbance",
    type_name="msgs_schema/msg/Disturbance",
    qos=QosKind.LOOP,
    publisher="blade_sim_node",
    description="External loads w_k applied during step k (paper's w, Fig. 3).",
    units={"w": "N (f1 f2 f3), N*m (m1 m2 m3)"},
    layout={
        "w": "(n_elements, 6): row n = [f1 f2 f3 m1 m2 m3] of element n+1, resultant force "
        "and moment applied uniformly along the element, b frame"
    },
    bounds={"w": "6*n_elements"},
)
ACTUATOR_COMMAND = TopicSpec(
    name="actuator_command",
    type_name="msgs_schema/msg/ActuatorCommand",
    qos=QosKind.LOOP,
    publisher="lqr_node",
    description="Actuator voltage rate ua_dot_k = -K x_hat_k (saturated) and voltage ua.",
    units={"ua_dot": "V/s", "ua": "V"},
    layout={
        "ua_dot": "(n_actuators,): blade_model's actuator order (ATR: 24 = 6 stations x 4 AFCs)",
        "ua": "(n_actuators,): same layout as ua_dot",
    },
    bounds={"ua_dot": "n_actuators", "ua": "n_actuators"},
)
DITHER = TopicSpec(
    name="dither",
    type_name="msgs_schema/msg/ActuatorCommand",
    qos=QosKind.LOOP,
    publisher="lqr_node (when its dither is on)",
    description="The dither the LQR node added to command k (blade_model.dither): the "
    "identification input; zeros in the safe state.",
    units={"ua_dot": "V/s", "ua": "V"},
    layout={
        "ua_dot": "(n_actuators,): the dither rate added to actuator_command's ua_dot",
        "ua": "(n_actuators,): the dither voltage d_k added to the actuators (the "
        "identification input)",
    },
    bounds={"ua_dot": "n_actuators", "ua": "n_actuators"},
)
MODAL_ESTIMATE = TopicSpec(
    name="modal_estimate",
    type_name="msgs_schema/msg/ModalEstimate",
    qos=QosKind.LOOP,
    publisher="estimator_node (fused: lqr_node, when subscribed)",
    description="Kalman estimate x_hat_k of the reduced design model's modal state.",
    units={
        "x_hat": "modal coordinates of the design model",
        "innovation_norm": "V",
        "covariance_trace": "(units of x_hat)^2",
    },
    layout={"x_hat": "(n_x,): design-model state order"},
    bounds={"x_hat": "n_x"},
)
PLANT_STATE = TopicSpec(
    name="plant_state",
    type_name="msgs_schema/msg/PlantState",
    qos=QosKind.LOOP,
    publisher="blade_sim_node",
    description="Optional true plant state at selected FE nodes (paper's Fig. 10).",
    units={"f": "N", "m": "N*m", "v": "m/s", "omega": "rad/s", "nodes": "1-based node number"},
    layout={
        "nodes": "(n_sel,)",
        "f": "(n_sel, 3), B frame",
        "m": "(n_sel, 3), B frame",
        "v": "(n_sel, 3), B frame",
        "omega": "(n_sel, 3), B frame",
    },
    bounds={"nodes": "n_state_nodes", "f": "3*n_state_nodes", "m": "3*n_state_nodes",
            "v": "3*n_state_nodes", "omega": "3*n_state_nodes"},
)
OPERATOR_REQUEST = TopicSpec(
    name="operator_request",
    type_name="msgs_schema/msg/OperatorRequest",
    qos=QosKind.DIAGNOSTICS,
    publisher="blade rearm (an operator)",
    description="An operator's authenticated request to a node (re-arm the stability "
    "monitor); each one acted on once, logged and counted.",
    units={"k": "the sender's wall clock (us): a sequence number"},
    steps=False,
)
DIAGNOSTICS = TopicSpec(
    name="/diagnostics",  # absolute, as REP-107 tools expect, whatever the node's namespace
    type_name="diagnostic_msgs/msg/DiagnosticArray",
    qos=QosKind.DIAGNOSTICS,
    publisher="every node",
    description="Health: one DiagnosticStatus per node/concern (counters as key/values).",
)
CLOCK = TopicSpec(
    name="/clock",
    type_name="rosgraph_msgs/msg/Clock",
    qos=QosKind.CLOCK,
    publisher="blade_sim_node (lockstep), or replay --clock",
    description="Simulation time; nodes with use_sim_time:=true follow it.",
    units={"clock": "s + ns"},
)

#: Every topic of the loop, in documentation order.
TOPICS: tuple[TopicSpec, ...] = (
    SENSOR_VOLTAGES,
    DISTURBANCE,
    MODAL_ESTIMATE,
    ACTUATOR_COMMAND,
    DITHER,
    PLANT_STATE,
    OPERATOR_REQUEST,
    DIAGNOSTICS,
    CLOCK,
)
#: The topics published once per control step (the recorder benchmark's topic set).
LOOP_TOPICS: tuple[TopicSpec, ...] = (
    SENSOR_VOLTAGES,
    DISTURBANCE,
    MODAL_ESTIMATE,
    ACTUATOR_COMMAND,
    PLANT_STATE,
    CLOCK,
)


def resolve(name: str, namespace: str = "/") -> str:
    """Fully qualified name of a topic name in a namespace (no remapping).

    Args:
        name: Relative or absolute topic name.
        namespace: Node namespace, absolute.

    Returns:
        The absolute name, e.g. ``resolve("sensor_voltages") == "/sensor_voltages"``.
    """
    if name.startswith("/"):
        return name
    if not namespace.startswith("/"):
        msg = f"namespace {namespace!r} must be absolute"
        raise ValueError(msg)
    return namespace.rstrip("/") + "/" + name


def by_name(name: str) -> TopicSpec:
    """The spec of a topic given its table name (``sensor_voltages``, ``/clock``).

    Raises:
        KeyError: Not a topic of the table; the message lists the known names.
    """
    for spec in TOPICS:  # with or without the leading slash at the root namespace
        if name.lstrip("/") == spec.name.lstrip("/"):
            return spec
    known = ", ".join(spec.name for spec in TOPICS)
    msg = f"unknown topic {name!r}; the loop's topics are: {known}"
    raise KeyError(msg)


def by_resolved_name(name: str, namespace: str = "/") -> TopicSpec | None:
    """The spec whose name resolves to ``name`` in ``namespace``, or None."""
    for spec in TOPICS:
        if resolve(spec.name, namespace) == name:
            return spec
    return None


# Loop publishers keep 1000 samples: a reliable writer can only repair (re-send) what is still
# in its history, so this is the longest stall of a subscriber (e.g. the recorder on a busy
# machine) that loses nothing at 1 kHz — 1 s. Subscribers choose their own depth (a node that
# only wants the latest message may subscribe with depth 1).
_QOS: dict[QosKind, dict[str, Any]] = {
    QosKind.LOOP: {"history": "keep_last", "depth": 1000, "reliability": "reliable",
                   "durability": "volatile"},
    QosKind.LOOP_REALTIME: {"history": "keep_last", "depth": 4, "reliability": "best_effort",
                            "durability": "volatile"},
    QosKind.CLOCK: {"history": "keep_last", "depth": 1000, "reliability": "reliable",
                    "durability": "volatile"},
    QosKind.DIAGNOSTICS: {"history": "keep_last", "depth": 10, "reliability": "reliable",
                          "durability": "volatile"},
}


def qos_settings(kind: QosKind) -> dict[str, Any]:
    """The QoS of a profile kind as plain values (history, depth, reliability, durability)."""
    return dict(_QOS[kind])


def qos_profile(kind: QosKind, depth: int | None = None) -> QoSProfile:
    """The rclpy QoSProfile of a profile kind.

    Args:
        kind: Profile kind.
        depth: Override the history depth (the recorder subscribes deeper than publishers).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    s = _QOS[kind]
    return QoSProfile(  # type: ignore[no-untyped-call]
        history=HistoryPolicy.KEEP_LAST,
        depth=s["depth"] if depth is None else depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if s["reliability"] == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=DurabilityPolicy.VOLATILE,
    )


def loop_qos(spec: TopicSpec, mode: str, depth: int | None = None) -> QoSProfile:
    """The QoS of a loop endpoint in ``mode`` (publishers and subscribers alike).

    lockstep: the table's (reliable, lossless). realtime: the loop data topics best-effort
    with a short history — a reliable writer's repairs only delay the newest sample of a
    1 kHz loop (the audit measured x1.17 on the loop rate); losses show as step gaps, which
    every node counts. The history is 4, not 1: with 1, a reader that stalls for one period
    drops a step whose command would still have made its deadline of d periods (the
    estimator bridges the lost step, the plant misses its command). Other topics keep the
    table's QoS. ``depth`` overrides the history depth (the recorder keeps a deep history on
    a best-effort subscription).
    """
    return qos_profile(loop_qos_kind(spec, mode), depth=depth)


def loop_qos_kind(spec: TopicSpec, mode: str) -> QosKind:
    """The QoS profile kind of a loop endpoint in ``mode`` (see `loop_qos`)."""
    if mode == "realtime" and spec.qos is QosKind.LOOP:
        return QosKind.LOOP_REALTIME
    return spec.qos


#: The design dimensions `TopicSpec.bounds` are written in.
DIMENSIONS = ("n_sensors", "n_actuators", "n_x", "n_elements", "n_state_nodes")
#: Most bytes (NUL included) of any string of a loop message: ``header.frame_id`` (empty),
#: ``design`` (64 hex digits), ``auth`` (the run, ``.``, the tag: 97 characters),
#: OperatorRequest's ``request`` and ``node``.
STRING_BYTES = 256


def max_message_bytes(spec: TopicSpec, dims: dict[str, int]) -> int:
    """The most serialized bytes a message of loop topic ``spec`` can have for a design of
    dimensions ``dims`` (`DIMENSIONS` -> value; only those the topic's `TopicSpec.bounds`
    use are needed): its arrays at their lengths, every string at `STRING_BYTES`, every
    alignment at its worst (`blade_ros.cdr.flat_max_size`). A message above it is no
    message of this design: the nodes drop it before it is copied into Python
    (`blade_ros.rcl_compat.take_with_source`). Within it, a message can still have arrays of
    the wrong length (a few elements more fit in the strings' margin): the loop layer
    rejects those (``wrong_length``).

    Raises:
        KeyError: a dimension the topic needs is not in ``dims``.
        ValueError: not a flat-layout msgs_schema topic, or a bound that is not ``n`` or
            ``c*n``.
    """
    from .cdr import flat_max_size
    from .msgdefs import full_definition

    lengths = {}
    for name, expr in spec.bounds.items():
        factor, _, dim = expr.rpartition("*")
        if dim not in DIMENSIONS or not (factor == "" or factor.isdigit()):
            msg = f"{spec.name}: bound {name}={expr!r}: expected 'n' or 'c*n', n in {DIMENSIONS}"
            raise ValueError(msg)
        lengths[name] = int(factor or 1) * int(dims[dim])
    size = flat_max_size(full_definition(spec.type_name), lengths, STRING_BYTES)
    if size is None:
        msg = f"{spec.name}: {spec.type_name} is not a flat-layout message"
        raise ValueError(msg)
    return size


def message_class(type_name: str) -> Any:
    """Import the generated Python class of a ROS type ``pkg/msg/Type``.

    Raises:
        ValueError: ``type_name`` is not of the form ``pkg/msg/Type``.
        ImportError: The interface package is not installed (run tools/setup_ros.sh).
    """
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        msg = f"ROS type {type_name!r} is not of the form 'pkg/msg/Type'"
        raise ValueError(msg)
    pkg, _, cls = parts
    try:
        module = importlib.import_module(f"{pkg}.msg")
    except ImportError as exc:
        msg = (
            f"cannot import the message package {pkg!r} for {type_name} ({exc}); "
            "build the interfaces with tools/setup_ros.sh VENV"
        )
        raise ImportError(msg) from None
    try:
        return getattr(module, cls)
    except AttributeError:
        msg = f"package {pkg!r} has no message {cls!r}"
        raise ImportError(msg) from None


def _qos_text(q: dict[str, Any]) -> str:
    return f"{q['reliability']}, {q['history']} {q['depth']}, {q['durability']}"


def markdown_table() -> str:
    """The topic table as Markdown (msgs_schema/README.md embeds it; a test keeps it equal)."""
    lines = [
        "| topic | type | QoS | publisher | units | array layout |",
        "|---|---|---|---|---|---|",
    ]
    for s in TOPICS:
        qos = _qos_text(_QOS[s.qos])
        if s.qos is QosKind.LOOP:
            qos = f"lockstep: {qos}; realtime: {_qos_text(_QOS[QosKind.LOOP_REALTIME])}"
        units = "; ".join(f"`{k}`: {v}" for k, v in s.units.items()) or "—"
        layout = "; ".join(f"`{k}`: {v}" for k, v in s.layout.items()) or "—"
        lines.append(
            f"| `{s.name}` | `{s.type_name}` | {qos} | {s.publisher} | {units} | {layout} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown_table(), end="")

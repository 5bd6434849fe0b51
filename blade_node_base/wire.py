"""The loop messages on the wire: the design digest in ``header.frame_id``, a raw header peek,
float arrays for message fields, and the endpoint options and QoS of the loop topics.

**Design digest on the wire.** Every loop message a node publishes carries the SHA-256 digest
of the design it runs (:func:`blade_model.control.digest`: blade content + design parameters)
as ``header.frame_id``. The plant's ``sensor_voltages`` add the step index of the command it
applied over the previous period: ``"<digest> applied=<j>"`` (``j = -1``: none, zero rate).
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np

__all__ = [
    "f64",
    "format_frame",
    "parse_frame",
    "peek_header",
    "pub_options",
    "sub_options",
    "sub_qos",
]


def f64(values: Any) -> array.array[float]:
    """A float64 ``array.array`` of ``values`` (what rclpy takes fastest for ``float64[]``)."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def format_frame(digest: str, applied: int | None = None) -> str:
    """``header.frame_id`` of a loop message (see the module docstring)."""
    return digest if applied is None else f"{digest} applied={applied}"


def parse_frame(frame_id: str) -> tuple[str, int | None]:
    """(digest, applied step or None) from ``header.frame_id``.

    Raises:
        ValueError: an ``applied=`` field that is not an integer.
    """
    digest, _, rest = frame_id.partition(" ")
    if not rest:
        return digest, None
    key, _, value = rest.partition("=")
    if key != "applied":
        msg = f"unknown frame_id field {key!r}"
        raise ValueError(msg)
    return digest, int(value)


def peek_header(data: bytes) -> tuple[int, str, int]:
    """(stamp ns, frame_id, k) of a serialized msgs_schema message (plain CDR, see
    :mod:`blade_ros.cdr`) without deserializing it.

    Raises:
        ValueError: not a CDR message starting with a Header and a step index.
    """
    from blade_ros.cdr import stamp_and_step

    stamp, k = stamp_and_step(data)
    little = data[1] == 1
    n = int.from_bytes(data[12:16], "little" if little else "big")
    frame = data[16:16 + max(n - 1, 0)].decode("utf-8", errors="replace")
    return stamp, frame, k


def pub_options() -> dict[str, Any]:
    """Keyword arguments of ``create_publisher`` for the loop topics: no QoS event handlers.

    rclpy adds two event waitables (incompatible QoS / type) per endpoint by default; every
    waitable costs executor time at each wake-up, and every QoS of the loop comes from the one
    table (:mod:`blade_ros.topics`), so they are left out.
    """
    from rclpy.event_handler import PublisherEventCallbacks

    return {"event_callbacks": PublisherEventCallbacks(use_default_callbacks=False)}


def sub_options() -> dict[str, Any]:
    """Keyword arguments of ``create_subscription`` (see :func:`pub_options`)."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return {"event_callbacks": SubscriptionEventCallbacks(use_default_callbacks=False)}


def sub_qos(spec: Any, mode: str, realtime_depth: int) -> Any:
    """QoS of a loop subscription: the table's; in realtime mode with a shallow history, so a
    node that fell behind takes the newest messages instead of working through a backlog
    (the estimator bridges dropped sensor steps by predict-only steps, counted)."""
    from blade_ros import topics

    return topics.qos_profile(spec.qos, depth=realtime_depth if mode == "realtime" else None)

"""The loop messages on the wire: the flat codec the nodes publish and read them with, header
helpers, float arrays for rclpy message fields, and the endpoint options (the QoS of each
topic and mode is :func:`blade_ros.topics.loop_qos`).

**Design digest on the wire.** Every loop message a node publishes carries the SHA-256 digest
of the design it runs (:func:`blade_model.control.digest`: blade content + design parameters)
in its ``design`` field; the plant's ``sensor_voltages`` also carry the command it applied
over the previous period (``applied_k``, ``applied_ua_dot``). ``header.frame_id`` is empty.
Recordings made before these fields existed (digest and ``applied=j`` in ``frame_id``) stay
readable: readers decode by the definition stored in the file.
"""

from __future__ import annotations

import array
import struct
from typing import TYPE_CHECKING, Any

import numpy as np

from .auth import RUN_BYTES

if TYPE_CHECKING:
    from .auth import Authenticator

__all__ = [
    "FlatCodec",
    "RunIdentity",
    "f64",
    "header_at",
    "header_with",
    "pub_options",
    "stamp_fields",
    "stamp_ns",
    "sub_options",
]


def f64(values: Any) -> array.array[float]:
    """A float64 ``array.array`` of ``values`` (what rclpy takes fastest for ``float64[]``)."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


class FlatCodec:
    """Encode / decode one loop message type as plain CDR bytes without rclpy message objects
    (:func:`blade_ros.cdr.flat_encoder` / :func:`blade_ros.cdr.flat_decoder` of the installed
    definition). The plant publishes these bytes (``publish(bytes)``) and hands the same
    bytes to a recorder in its process; it reads commands from raw subscriptions.

    ``bench/bench_codec.py`` prints the per-message cost against rclpy's message objects +
    (de)serialization (here about 2.5x less each way); and the bytes come for free for
    recording.
    """

    def __init__(self, type_name: str, auth: Authenticator | None = None,
                 run: RunIdentity | None = None) -> None:
        from blade_ros.cdr import flat_decoder, flat_encoder, flat_fields
        from blade_ros.msgdefs import full_definition

        definition = full_definition(type_name)
        enc, dec = flat_encoder(definition), flat_decoder(definition, tail=True)
        if enc is None or dec is None:
            msg = f"{type_name}: not a flat-layout message"
            raise ValueError(msg)
        self.signed = (flat_fields(definition) or [("", "")])[-1] == ("string", "auth")
        #: ``decode(bytes)``: the message (attribute access, arrays as numpy views); raises
        #: `blade_ros.cdr.CdrError` (a ValueError) for bytes that are not plain CDR of it.
        self.decode = dec
        self._encode = enc
        self.type_name = type_name
        self.auth = auth if self.signed else None
        self.run = RunIdentity() if run is None else run
        #: the GID of the writer that publishes this codec's messages (`bind_writer`)
        self.writer = b""

    def encode(self, fields: dict[str, Any]) -> bytes:
        """The bytes of the message ``fields`` (every field but ``auth``, which is the run and
        the tag under the run key, `blade_node_base.auth`, or empty when authentication is
        off)."""
        if not self.signed:
            return self._encode(fields)
        data = self._encode({**fields, "auth": ""})
        if self.auth is None:
            return data
        run = self.run.value
        if run is None or not self.writer:
            msg = f"{self.type_name}: no run identity or writer GID to sign with yet"
            raise RuntimeError(msg)
        signed = data[:-5]  # the empty auth string: uint32 length 1 + its NUL
        auth = f"{run.hex()}.{self.auth.tag(signed, run, self.writer)}".encode() + b"\0"
        return signed + struct.pack("<I", len(auth)) + auth

    def verify(self, data: bytes, msg: Any, writer: bytes | None) -> bytes | None:
        """The run of decoded ``msg`` (of bytes ``data``) when its tag is valid for the
        ``writer`` it came from, else None; ``b""`` when this codec has no key
        (authentication off)."""
        if self.auth is None:
            return b""
        run_hex, _, tag = str(msg.auth).partition(".")
        try:
            run = bytes.fromhex(run_hex)
        except ValueError:
            return None
        if writer is None or len(run) != RUN_BYTES:
            return None
        return run if self.auth.valid(data[:msg._tail], tag, run, writer) else None


class RunIdentity:
    """The run a node's messages belong to (shared by its codecs): ``value``, the run's
    identity (`blade_node_base.auth.RUN_BYTES` bytes), None until it is known."""

    def __init__(self, value: bytes | None = None) -> None:
        self.value = value


def stamp_fields(t_ns: int) -> dict[str, int]:
    """``{"sec", "nanosec"}`` of a time in ns (a header stamp for :class:`FlatCodec`)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def stamp_ns(stamp: Any) -> int:
    """A header stamp (any object with ``sec`` and ``nanosec``) in ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_at(t_ns: int) -> dict[str, Any]:
    """The header of an outgoing loop message (for :class:`FlatCodec`) stamped ``t_ns``;
    ``frame_id`` empty."""
    return {"stamp": stamp_fields(t_ns), "frame_id": ""}


def header_with(stamp: Any) -> dict[str, Any]:
    """The header of an outgoing loop message (for :class:`FlatCodec`) with the stamp of a
    received one (any object with ``sec`` and ``nanosec``); ``frame_id`` empty."""
    return {"stamp": {"sec": int(stamp.sec), "nanosec": int(stamp.nanosec)}, "frame_id": ""}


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

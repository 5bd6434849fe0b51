"""CDR of the loop messages: the step index without decoding, and the flat-layout codec.

Every ``msgs_schema`` message starts with ``std_msgs/Header header`` and ``uint64 k``. In plain
CDR (XCDR1, the ROS 2 wire format) that is: 4-byte encapsulation header, ``int32 sec``,
``uint32 nanosec``, ``uint32`` string length L (including the NUL) and L bytes of frame_id, then
``uint64 k`` aligned to 8 bytes relative to the end of the encapsulation header.

The loop messages continue with scalars and arrays of numbers only (the *flat layout*);
`flat_decoder` and `flat_encoder` build a codec for such a root message from its ``ros2msg``
schema text (the definition a recording stores). Any other type goes through mcap_ros2 (reading,
`blade_ros.bag_reader`) or rclpy (publishing). This module is the project's only struct-level
CDR code.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from blade_ros.errors import BladeRosError

__all__ = ["CdrError", "flat_decoder", "flat_encoder", "flat_fields", "flat_max_size",
           "leading_stamp", "stamp_and_step"]

_LE = struct.Struct("<iII")
_BE = struct.Struct(">iII")
_U64_LE = struct.Struct("<Q")
_U64_BE = struct.Struct(">Q")

#: Scalar field types of the flat layout: struct format (little-endian) and size.
_SCALAR = {"uint32": ("<I", 4), "float64": ("<d", 8), "uint64": ("<Q", 8), "int32": ("<i", 4),
           "int64": ("<q", 8)}
#: Array (sequence) field types of the flat layout: numpy dtype and element size.
_ARRAY = {"float64[]": ("<f8", 8), "uint32[]": ("<u4", 4)}
_HEAD = [("std_msgs/Header", "header"), ("uint64", "k")]


class CdrError(BladeRosError, ValueError):
    """The bytes are not a CDR message starting with a Header and a uint64 step index."""


def leading_stamp(data: bytes) -> int:
    """The ``builtin_interfaces/Time`` a serialized message starts with (ns): the header stamp
    of a message whose first field is ``std_msgs/Header`` (the loop messages,
    ``diagnostic_msgs/DiagnosticArray``), the time of a ``rosgraph_msgs/Clock``.

    Raises:
        CdrError: Shorter than encapsulation + Time, or an unknown encapsulation.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        msg = (f"CDR message of {len(data)} bytes does not start with an XCDR1 "
               f"encapsulation and a Time")
        raise CdrError(msg)
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def stamp_and_step(data: bytes) -> tuple[int, int]:
    """Header stamp (ns) and step index ``k`` of a serialized msgs_schema message.

    Args:
        data: CDR bytes including the 4-byte encapsulation header.

    Returns:
        ``(stamp_ns, k)``.

    Raises:
        CdrError: Too short, or an unknown encapsulation.
    """
    if len(data) < 16:
        msg = f"CDR message of {len(data)} bytes is too short for a Header"
        raise CdrError(msg)
    kind = data[1]
    if data[0] != 0 or kind not in (0, 1):
        msg = f"unsupported CDR encapsulation {data[:2].hex()} (expected 0000 or 0001, XCDR1)"
        raise CdrError(msg)
    head, u64 = (_LE, _U64_LE) if kind == 1 else (_BE, _U64_BE)
    sec, nanosec, str_len = head.unpack_from(data, 4)
    pos = 16 + str_len
    pos = 4 + ((pos - 4 + 7) & ~7)
    if pos + 8 > len(data):
        msg = f"CDR message of {len(data)} bytes ends before the step index k"
        raise CdrError(msg)
    (k,) = u64.unpack_from(data, pos)
    return sec * 1_000_000_000 + nanosec, int(k)


def _root_fields(definition: str) -> list[tuple[str, str]]:
    """(type, name) of the root message's fields (constants and comments skipped)."""
    out = []
    for line in definition.split("\n" + "=" * 80, maxsplit=1)[0].splitlines():
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.split()
        if len(parts) >= 2 and "=" not in parts[1]:
            out.append((parts[0], parts[1]))
    return out


def flat_fields(definition: str) -> list[tuple[str, str]] | None:
    """The fields after ``header`` and ``k`` of a flat-layout root message, else None.

    Flat layout: ``std_msgs/Header header``, ``uint64 k``, then scalars (uint32, int32,
    uint64, int64, float64), strings and arrays (float64[], uint32[]) only — every
    msgs_schema type, before and after the ``design`` / ``applied_*`` fields were added.

    Args:
        definition: The ``ros2msg`` schema text (root definition first).

    Returns:
        ``[(type, name), ...]`` in wire order, or None for any other layout.
    """
    fields = _root_fields(definition)
    if fields[:2] != _HEAD or not all(t in _SCALAR or t in _ARRAY or t == "string"
                                      for t, _ in fields[2:]):
        return None
    return fields[2:]


def _align(pos: int, n: int) -> int:
    return 4 + ((pos - 4 + n - 1) & ~(n - 1))


def flat_decoder(definition: str, *, tail: bool = False
                 ) -> Callable[[bytes], SimpleNamespace] | None:
    """A vectorized decoder of a flat-layout message (see `flat_fields`), else None.

    The decoded value has attribute access like mcap_ros2's (``msg.header.stamp.sec``,
    ``msg.k``, ``msg.us``); arrays are read-only numpy views of the bytes. With ``tail``,
    ``msg._tail`` is the offset of the last field (its alignment included in what precedes
    it: the bytes a trailing ``auth`` tag covers, `blade_node_base.auth`). The decoder
    raises `CdrError` (a ValueError) for bytes that are not little-endian plain CDR of the
    layout (truncated, corrupt, another type) — a reader then falls back to mcap_ros2, a
    node rejects the message.
    """
    # bench/bench_decode.py: read_recording 0.27 s vs 0.63-0.77 s with mcap_ros2 (5 s loop run)
    rest = flat_fields(definition)
    if rest is None:
        return None
    keep_tail = tail

    def decode(data: bytes) -> SimpleNamespace:
        try:
            return _decode(data)
        except (ValueError, IndexError, struct.error) as exc:  # UnicodeDecodeError: ValueError
            raise CdrError(f"undecodable message: {exc}") from None

    def _decode(data: bytes) -> SimpleNamespace:
        if data[:2] != b"\x00\x01":
            msg = "not little-endian plain CDR"
            raise ValueError(msg)
        sec, nanosec, slen = struct.unpack_from("<iII", data, 4)
        pos = _align(16 + slen, 8)
        (k,) = struct.unpack_from("<Q", data, pos)
        pos += 8
        vals: dict[str, Any] = {}
        last = pos
        for typ, name in rest:
            if typ in _SCALAR:
                fmt, size = _SCALAR[typ]
                pos = last = _align(pos, size)
                (vals[name],) = struct.unpack_from(fmt, data, pos)
                pos += size
            elif typ == "string":
                pos = last = _align(pos, 4)
                (n,) = struct.unpack_from("<I", data, pos)
                if n < 1 or pos + 4 + n > len(data):
                    msg = f"string field {name}: length {n} does not fit the message"
                    raise ValueError(msg)
                vals[name] = data[pos + 4:pos + 3 + n].decode()
                pos += 4 + n
            else:
                dtype, size = _ARRAY[typ]
                pos = last = _align(pos, 4)
                (count,) = struct.unpack_from("<I", data, pos)
                pos += 4
                if count:
                    pos = _align(pos, size)
                vals[name] = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
                pos += size * count
        stamp = SimpleNamespace(sec=sec, nanosec=nanosec)
        frame = data[16:15 + slen].decode() if slen else ""
        if keep_tail:
            vals["_tail"] = last
        return SimpleNamespace(header=SimpleNamespace(stamp=stamp, frame_id=frame), k=k,
                               **vals)

    return decode


def flat_encoder(definition: str) -> Callable[[Mapping[str, Any]], bytes] | None:
    """An encoder of a flat-layout message (see `flat_fields`) into little-endian plain CDR,
    else None.

    The message is a mapping: ``header`` = ``{"stamp": {"sec", "nanosec"}, "frame_id"}``,
    ``k``, and every other field (scalars; arrays as sequences or numpy arrays). Padding
    bytes are zero, so equal messages give equal bytes (the bytes mcap_ros2's writer gives;
    rclpy's serialization leaves its padding bytes uninitialised).

    Raises (from the encoder): KeyError for a missing field, ValueError / struct.error for a
    value that does not fit its type.
    """
    rest = flat_fields(definition)
    if rest is None:
        return None

    def encode(msg: Mapping[str, Any]) -> bytes:
        header = msg["header"]
        stamp = header["stamp"]
        frame = str(header.get("frame_id", "")).encode() + b"\0"
        buf = bytearray(b"\x00\x01\x00\x00")
        buf += struct.pack("<iII", int(stamp["sec"]), int(stamp["nanosec"]), len(frame))
        buf += frame

        def pad(n: int) -> None:
            buf.extend(bytes(_align(len(buf), n) - len(buf)))

        pad(8)
        buf += struct.pack("<Q", int(msg["k"]))
        for typ, name in rest:
            if typ in _SCALAR:
                fmt, size = _SCALAR[typ]
                pad(size)
                value = msg[name]
                buf += struct.pack(fmt, float(value) if fmt == "<d" else int(value))
            elif typ == "string":
                text = str(msg[name]).encode() + b"\0"
                pad(4)
                buf += struct.pack("<I", len(text)) + text
            else:
                dtype, size = _ARRAY[typ]
                arr = np.ascontiguousarray(msg[name], dtype=dtype).ravel()
                pad(4)
                buf += struct.pack("<I", arr.size)
                if arr.size:
                    pad(size)
                    buf += arr.tobytes()
        return bytes(buf)

    return encode


def flat_max_size(definition: str, lengths: Mapping[str, int], string_bytes: int) -> int | None:
    """An upper bound of the plain-CDR size (bytes, encapsulation included) of a flat-layout
    message (see `flat_fields`) whose array fields have at most ``lengths[name]`` elements
    and whose strings (``header.frame_id`` included) at most ``string_bytes`` bytes with
    their NUL; None for another layout.

    Every alignment is counted at its worst (padding of the field's size - 1), so the bound
    holds whatever the strings' lengths; it exceeds the largest such message by at most a few
    bytes per field.

    Raises:
        KeyError: an array field of the message has no entry in ``lengths``.
    """
    rest = flat_fields(definition)
    if rest is None:
        return None
    size = 4 + 8 + 4 + string_bytes  # encapsulation, stamp, frame_id (length + bytes)
    size += 7 + 8  # k, aligned to 8
    for typ, name in rest:
        if typ in _SCALAR:
            n = _SCALAR[typ][1]
            size += n - 1 + n
        elif typ == "string":
            size += 3 + 4 + string_bytes
        else:
            n = _ARRAY[typ][1]
            size += 3 + 4 + n - 1 + n * int(lengths[name])
    return size


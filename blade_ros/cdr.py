"""Read the header stamp and step index of a serialized loop message without decoding it.

Every ``msgs_schema`` message starts with ``std_msgs/Header header`` and ``uint64 k``. In plain
CDR (XCDR1, the ROS 2 wire format) that is: 4-byte encapsulation header, ``int32 sec``,
``uint32 nanosec``, ``uint32`` string length L (including the NUL) and L bytes of frame_id, then
``uint64 k`` aligned to 8 bytes relative to the end of the encapsulation header.
"""

from __future__ import annotations

import struct

__all__ = ["CdrError", "stamp_and_step"]

_LE = struct.Struct("<iII")
_BE = struct.Struct(">iII")
_U64_LE = struct.Struct("<Q")
_U64_BE = struct.Struct(">Q")


class CdrError(ValueError):
    """The bytes are not a CDR message starting with a Header and a uint64 step index."""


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

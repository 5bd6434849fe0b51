"""Loop message authentication (`blade_node_base.auth`): key files, tags against an
independent HMAC computation, tampering, the writer pin."""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
from pathlib import Path

import pytest

from blade_node_base.auth import Authenticator, WriterPin, read_key, write_key
from blade_node_base.errors import NodeConfigError
from blade_node_base.wire import FlatCodec

TYPE = "msgs_schema/msg/ActuatorCommand"
FIELDS = {"header": {"stamp": {"sec": 1, "nanosec": 5}}, "k": 9, "ua_dot": [1.5] * 24,
          "ua": [-2.0] * 24, "design": "ab" * 32}


def test_key_file_is_private_and_checked(tmp_path: Path) -> None:
    path = write_key(tmp_path / "k")
    assert path.stat().st_mode & 0o777 == 0o600
    assert len(read_key(path)) == 32
    with pytest.raises(FileExistsError):
        write_key(path)  # never overwritten
    path.chmod(0o644)
    with pytest.raises(NodeConfigError, match=r"mode 0644.*chmod 600"):
        read_key(path)
    bad = tmp_path / "bad"
    bad.write_text("not hex\n")
    bad.chmod(0o600)
    with pytest.raises(NodeConfigError, match="expected 64 hex characters"):
        read_key(bad)
    with pytest.raises(NodeConfigError, match="missing"):
        read_key(tmp_path / "missing")


def test_tag_is_the_hmac_of_topic_and_bytes_and_tampering_fails() -> None:
    key = os.urandom(32)
    codec = FlatCodec(TYPE, Authenticator(key, "actuator_command"))
    data = codec.encode(dict(FIELDS))
    msg = codec.decode(data)
    # independently: the tag is the last string field, over everything before its length
    (n,) = struct.unpack_from("<I", data, len(data) - 69)
    assert n == 65
    signed = data[:len(data) - 69]
    expected = hmac.new(key, b"actuator_command\0" + signed, hashlib.sha256).hexdigest()
    assert msg.auth == expected
    assert codec.authentic(data, msg)
    # one flipped bit anywhere before the tag: rejected
    for pos in (6, 20, len(signed) - 1):
        bad = bytearray(data)
        bad[pos] ^= 0x01
        try:
            m = codec.decode(bytes(bad))
        except ValueError:
            continue  # no longer decodes at all
        assert not codec.authentic(bytes(bad), m)
    # another topic's key binding, another key, no tag: rejected
    other = FlatCodec(TYPE, Authenticator(key, "sensor_voltages"))
    assert not other.authentic(data, other.decode(data))
    stranger = FlatCodec(TYPE, Authenticator(os.urandom(32), "actuator_command"))
    assert not stranger.authentic(data, stranger.decode(data))
    plain = FlatCodec(TYPE).encode(dict(FIELDS))
    assert FlatCodec(TYPE).decode(plain).auth == ""
    assert not codec.authentic(plain, codec.decode(plain))


def test_pin_keeps_the_first_writer_until_it_leaves() -> None:
    a, b = b"a" * 16, b"b" * 16
    present = {a, b}
    pin = WriterPin(lambda: set(present), refresh=0.0)
    assert pin.admit(a) == ""
    assert pin.admit(b) == "foreign_writer"
    pin.ban(a)  # the pinned writer is never banned (a spoofed GID must not lock it out)
    pin.ban(b)
    assert pin.banned == {b}
    present.discard(a)  # the pinned writer left the graph: the next one is pinned
    assert pin.admit(b) == "repinned"
    assert pin.pinned == b
    assert pin.banned == set()
    assert pin.repins == 1


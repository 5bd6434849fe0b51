"""Loop message authentication (`blade_node_base.auth`): key files, tags against an
independent HMAC computation, tampering, the writer pin."""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
from pathlib import Path

import pytest

from blade_node_base.auth import RUN_BYTES, Authenticator, WriterPin, read_key, write_key
from blade_node_base.errors import NodeConfigError
from blade_node_base.wire import FlatCodec, RunIdentity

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


def test_tag_is_the_hmac_of_topic_run_writer_and_bytes_and_tampering_fails() -> None:
    key, run, writer = os.urandom(32), os.urandom(RUN_BYTES), os.urandom(16)
    codec = FlatCodec(TYPE, Authenticator(key, "actuator_command"), RunIdentity(run))
    codec.writer = writer
    data = codec.encode(dict(FIELDS))
    msg = codec.decode(data)
    # independently: auth = run.tag, the last string field, over everything before its length
    (n,) = struct.unpack_from("<I", data, len(data) - 102)
    assert n == 98
    signed = data[:len(data) - 102]
    tag = hmac.new(key, b"actuator_command\0" + run + writer + signed, hashlib.sha256)
    assert msg.auth == f"{run.hex()}.{tag.hexdigest()}"
    assert codec.verify(data, msg, writer) == run
    # from another writer (a relay of these bytes, a replay): rejected
    assert codec.verify(data, msg, os.urandom(16)) is None
    assert codec.verify(data, msg, None) is None  # no GID: nothing to check it against
    # one flipped bit anywhere before the tag: rejected
    for pos in (6, 20, len(signed) - 1):
        bad = bytearray(data)
        bad[pos] ^= 0x01
        try:
            m = codec.decode(bytes(bad))
        except ValueError:
            continue  # no longer decodes at all
        assert codec.verify(bytes(bad), m, writer) is None
    # another run's identity put in front of the tag: the tag no longer fits
    other_run = msg.auth.replace(run.hex(), os.urandom(RUN_BYTES).hex())
    swapped = (data[:len(signed)] + struct.pack("<I", len(other_run) + 1) + other_run.encode()
               + b"\0")
    assert codec.verify(swapped, codec.decode(swapped), writer) is None
    # another topic's key binding, another key, no tag: rejected
    other = FlatCodec(TYPE, Authenticator(key, "sensor_voltages"))
    assert other.verify(data, other.decode(data), writer) is None
    stranger = FlatCodec(TYPE, Authenticator(os.urandom(32), "actuator_command"))
    assert stranger.verify(data, stranger.decode(data), writer) is None
    plain = FlatCodec(TYPE).encode(dict(FIELDS))
    assert FlatCodec(TYPE).decode(plain).auth == ""
    assert codec.verify(plain, codec.decode(plain), writer) is None
    with pytest.raises(RuntimeError, match="no run identity or writer GID"):
        FlatCodec(TYPE, Authenticator(key, "actuator_command")).encode(dict(FIELDS))


def test_pin_takes_a_writer_only_once_its_message_passed_and_keeps_it_until_it_leaves(
        ) -> None:
    a, b = b"a" * 16, b"b" * 16
    present = {a, b}
    pin = WriterPin(lambda: set(present), refresh=0.0)
    assert pin.check(a) == ""
    assert pin.pinned is None  # nothing pinned before the loop accepted the message
    assert pin.confirm(a) is False
    assert pin.check(b) == "foreign_writer"
    pin.ban(a)  # the pinned writer is never banned (a spoofed GID must not lock it out)
    pin.ban(b)
    assert pin.banned == {b}
    present.discard(a)  # the pinned writer left the graph: the next one may take the pin
    assert pin.check(b) == "repin"
    assert pin.confirm(b) is True
    assert pin.pinned == b
    assert pin.banned == set()
    assert pin.repins == 1

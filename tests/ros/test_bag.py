"""The MCAP writer and reader without DDS: compressions, truncation anywhere, definitions."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording
from blade_ros.bag_recover import recover
from blade_ros.bag_writer import BagWriter
from blade_ros.errors import McapReadError
from tests.ros.helpers import plain, sample

SPECS = [topic_table.SENSOR_VOLTAGES, topic_table.PLANT_STATE, topic_table.DIAGNOSTICS]


def _write(path: Path, steps: int, **kwargs: object) -> list[tuple[str, bytes]]:
    from rclpy.serialization import serialize_message

    w = BagWriter(path, **kwargs)  # type: ignore[arg-type]
    chans = {s.name: w.add_topic(topic_table.resolve(s.name), s.type_name,
                                 [topic_table.qos_settings(s.qos)]) for s in SPECS}
    written = []
    for k in range(steps):
        for s in SPECS:
            data = serialize_message(sample(s.type_name, k))
            w.write(chans[s.name], data, 1_000 + k * 10, 1_000 + k * 10)
            written.append((topic_table.resolve(s.name), data))
    w.close()
    return written


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_every_compression_reads_back_in_rosbags_and_bag_reader(tmp_path: Path,
                                                              compression: str) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / f"{compression}.mcap"
    written = _write(out, 50, compression=compression, chunk_size=2048)
    rec = Recording(out)
    assert rec.complete
    assert [(m.topic, m.data) for m in rec.messages()] == written
    with AnyReader([out], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        n = sum(1 for _ in reader.messages())
    assert n == len(written)
    first = next(iter(rec.decoded(["/plant_state"])))[1]
    assert plain(first) == plain(sample(topic_table.PLANT_STATE.type_name, 0))


def test_a_file_cut_anywhere_reads_a_prefix_and_recovers(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    written = _write(full, 200, chunk_size=1024)
    data = full.read_bytes()
    previous = -1
    for cut in range(64, len(data), max(1, len(data) // 25)):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        rec = Recording(part)
        assert not rec.complete
        got = [(m.topic, m.data) for m in rec.messages()]
        assert got == written[: len(got)], f"cut at {cut}: not a prefix"
        assert len(got) >= previous
        previous = len(got)
        fixed = tmp_path / f"fixed{cut}.mcap"
        recover(part, fixed)
        assert Recording(fixed).complete
        assert [(m.topic, m.data) for m in Recording(fixed).messages()] == got
    assert previous > len(written) // 2  # late cuts keep most of the file


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_damage_of_any_kind_is_a_read_error(tmp_path: Path, compression: str) -> None:
    """Bytes, bits and runs overwritten, cuts, a record length blown up: reading, listing and
    recovering a damaged file give its messages or a McapReadError, never another exception
    (what mcap and its decompressors raise is caught as the reader's error)."""
    src = tmp_path / "src.mcap"
    _write(src, 40, compression=compression, chunk_size=1500)
    base = src.read_bytes()
    rng = random.Random(22)
    damaged = tmp_path / "damaged.mcap"
    kinds = ("bytes", "run", "cut", "length")
    errors: list[str] = []
    for i in range(40):
        data = bytearray(base)
        kind = kinds[i % len(kinds)]
        at = rng.randrange(8, len(data) - 9)
        if kind == "bytes":
            for _ in range(4):
                data[rng.randrange(8, len(data))] = rng.randrange(256)
        elif kind == "run":
            data[at:at + 32] = rng.randbytes(32)
        elif kind == "cut":
            data = data[:at]
            data[rng.randrange(8, len(data))] ^= 0xFF
        else:
            data[at + 1:at + 9] = rng.randrange(2**64).to_bytes(8, "little")
        damaged.write_bytes(bytes(data))
        for op in (lambda r: r.topics(), lambda r: list(r.messages()), lambda r: r.metadata(),
                   lambda r: r.attachments(),
                   lambda _r: recover(damaged, tmp_path / "out.mcap", overwrite=True)):
            try:
                op(Recording(damaged))
            except McapReadError as exc:
                errors.append(str(exc))
    assert errors  # (the damage is seen)
    assert [e for e in errors if "\n" in e] == []


def test_schema_text_contains_every_nested_definition(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    _write(out, 1)
    topics = Recording(out).topics()
    diag = topics["/diagnostics"].definition
    for nested in ("std_msgs/Header", "builtin_interfaces/Time",
                   "diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue"):
        assert f"\nMSG: {nested}\n" in diag
    assert topics["/sensor_voltages"].type_hash.startswith("RIHS01_")


def test_series_gives_arrays_in_the_table_layout(tmp_path: Path) -> None:
    out = tmp_path / "series.mcap"
    _write(out, 4)
    rec = Recording(out)
    ps = rec.series("/plant_state")
    assert ps["k"].tolist() == [0, 1, 2, 3]
    assert ps["f"].shape == (4, 3, 3)  # (n, n_sel, 3)
    assert ps["f"][2].ravel().tolist() == [float(2 + i) for i in range(9)]
    assert ps["nodes"].shape == (4, 3)
    assert ps["stamp"][1] == 1001 + 1007e-9
    sv = rec.series("/sensor_voltages")
    assert sv["us"].shape == (4, 8)
    assert sv["log_time"].dtype.name == "int64"
    with pytest.raises(McapReadError, match="has no topic /nope"):
        rec.series("/nope")


def _fields(value: object) -> dict[str, object]:
    """A decoded flat message as plain values (header as the stamp only)."""
    out: dict[str, object] = {}
    for name, v in vars(value).items():
        if name == "header":
            out[name] = (v.stamp.sec, v.stamp.nanosec)
        else:
            out[name] = v.tolist() if hasattr(v, "tolist") else v
    return out


@pytest.mark.parametrize("spec", topic_table.TOPICS, ids=lambda s: s.name)
def test_flat_codec_matches_rclpy_serialization(spec: topic_table.TopicSpec) -> None:
    """The project's own CDR code (blade_ros.cdr) against rclpy's, both directions."""
    from rclpy.serialization import deserialize_message, serialize_message

    from blade_ros.cdr import flat_decoder, flat_encoder
    from blade_ros.msgdefs import full_definition

    definition = full_definition(spec.type_name)
    dec, enc = flat_decoder(definition), flat_encoder(definition)
    if not spec.type_name.startswith("msgs_schema/msg/"):  # operator_request is, unstepped
        assert dec is None
        assert enc is None  # not the flat layout: mcap_ros2 / rclpy handle it
        return
    assert dec is not None
    assert enc is not None
    for k in range(6):  # frame_id lengths 0..4: every alignment of k and the arrays
        msg = sample(spec.type_name, k)
        want = plain(msg)
        got = _fields(dec(serialize_message(msg)))
        assert got.pop("header") == (want["header"]["stamp"]["sec"],
                                     want["header"]["stamp"]["nanosec"])
        assert got == {f: v for f, v in want.items() if f != "header"}
        back = deserialize_message(enc(want), topic_table.message_class(spec.type_name))
        assert plain(back) == want


def test_values_flat_and_mcap_ros2_agree_on_complete_and_cut_files(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _write(full, 60, chunk_size=1024)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size * 2 // 3])
    topics = ["/sensor_voltages", "/plant_state", "/diagnostics"]
    for path in (full, cut):
        rec = Recording(path)
        fast = list(rec.values(topics))
        slow = list(rec.values(topics, flat=False))
        assert [t for t, _ in fast] == [t for t, _ in slow]
        assert len(fast) == (3 * 60 if path is full else len(list(rec.messages(topics))))
        for (topic, a), (_, b) in zip(fast, slow, strict=True):
            if topic == "/diagnostics":  # not flat: mcap_ros2 both times
                assert plain(a) == plain(b)
                continue
            assert (a.k, a.header.stamp.sec, a.header.stamp.nanosec) == (
                b.k, b.header.stamp.sec, b.header.stamp.nanosec)
            for f in ("us",) if topic == "/sensor_voltages" else ("nodes", "f", "m", "v",
                                                                  "omega"):
                assert list(getattr(a, f)) == list(getattr(b, f))


def test_recordings_from_before_the_design_fields_still_read(tmp_path: Path) -> None:
    """Interface v2 added ``design`` (and ``applied_k`` / ``applied_ua_dot`` to the sensor
    message); a file written with the v1 definitions (digest in ``frame_id``) reads as
    before: the reader decodes by the definition stored in the file."""
    import numpy as np

    from blade_ros.bag_writer import loop_definitions
    from blade_ros.cdr import flat_encoder, flat_fields

    new = loop_definitions()["SensorVoltages"]
    root, sep, nested = new.partition("\n" + "=" * 80)
    keep = [line for line in root.splitlines()
            if line.split("#")[0].split()[1:2] not in (["applied_k"], ["applied_ua_dot"],
                                                         ["design"], ["auth"])]
    old = "\n".join(keep) + sep + nested
    assert flat_fields(old) == [("float64[]", "us")]
    enc = flat_encoder(old)
    assert enc is not None
    w = BagWriter(tmp_path / "v1.mcap")
    ch = w.add_topic("/sensor_voltages", topic_table.SENSOR_VOLTAGES.type_name,
                     [topic_table.qos_settings(topic_table.QosKind.LOOP)], definition=old,
                     topic_type_hash="")
    us = np.arange(30.0).reshape(5, 6)
    for k in range(5):
        w.write(ch, enc({"header": {"stamp": {"sec": 0, "nanosec": k * 1000},
                                    "frame_id": f"{'ab' * 32} applied={k - 1}"},
                         "k": k, "us": us[k]}), k * 1000, k * 1000)
    w.close()
    rec = Recording(tmp_path / "v1.mcap")
    sv = rec.series("/sensor_voltages")
    assert sv["k"].tolist() == list(range(5))
    np.testing.assert_array_equal(sv["us"], us)
    frames = [msg.header.frame_id for _, msg in rec.decoded()]
    assert frames[3] == f"{'ab' * 32} applied=2"

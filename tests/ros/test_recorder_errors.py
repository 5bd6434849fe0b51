"""Clear errors: unwritable path, full disk, existing file, bad configuration."""

from __future__ import annotations

import contextlib
import io
import subprocess
from pathlib import Path
from typing import Any

import pytest

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording
from blade_ros.bag_writer import BagWriter
from blade_ros.errors import McapReadError, RecorderError
from tests.commands import BLADE
from tests.tmpfs import small_disk


def _blade(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([BLADE, *args], capture_output=True, text=True, timeout=timeout,
                          check=False)


def test_missing_directory_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RecorderError, match=r"cannot create .*x\.mcap: directory .* not exist"):
        BagWriter(tmp_path / "nope" / "x.mcap")


def test_path_under_a_file_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(RecorderError, match="does not exist"):
        BagWriter(tmp_path / "f" / "x.mcap")


def test_existing_output_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    out.write_bytes(b"keep")
    with pytest.raises(RecorderError, match="already exists"):
        BagWriter(out)
    assert out.read_bytes() == b"keep"
    BagWriter(out, overwrite=True).close()
    assert Recording(out).complete


def test_full_disk_at_start_is_a_clear_error() -> None:
    with pytest.raises(RecorderError, match="cannot create /dev/full: No space left on device"):
        BagWriter(Path("/dev/full"), overwrite=True)


@pytest.mark.multiprocess
def test_a_disk_too_small_for_the_reserve_is_refused_at_start(tmp_path: Path) -> None:
    with small_disk(tmp_path, "64k") as disk:
        (disk / "filler").write_bytes(b"x" * 40_000)
        with pytest.raises(RecorderError, match=r"cannot create .*BAG_0\.mcap: No space left "
                                                r"on device \(a recording needs \d+ bytes free"):
            BagWriter(disk / "BAG")


def test_the_installed_mcap_writer_can_be_rolled_back() -> None:
    """bag_stream.WriterMarks reads mcap's private summary state: this mcap has it."""
    from mcap.writer import Writer

    from blade_ros.bag_stream import WriterMarks

    assert WriterMarks(Writer(io.BytesIO())).supported


def _fill(w: BagWriter, stats: Any, data: list[bytes]) -> int:
    """Write until the writer stops; the number of messages taken."""
    taken = [0]

    def fill() -> None:
        for i in range(10**6):
            w.write(stats, data[i % len(data)], i, i)
            taken[0] += 1
            if i % 300 == 299:
                w.flush()

    with pytest.raises(RecorderError, match=r"stopped after \d+ messages: No space left on "
                                            r"device"):
        fill()
    return taken[0]


@pytest.mark.multiprocess
@pytest.mark.parametrize(("name", "compression"), [("BAG", "zstd"), ("one.mcap", "none")])
def test_full_disk_mid_recording_keeps_a_complete_file(tmp_path: Path, name: str,
                                                      compression: str) -> None:
    """On a 2 MB tmpfs nearly filled by an attachment (as the design file fills it in a loop
    run): the writer stops at a record boundary, refuses further messages, and its file
    holds every message written before the error, complete — its own reader and rosbags
    open it without --recover."""
    import os

    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader

    from tests.ros.helpers import sample

    data = [serialize_message(sample(topic_table.SENSOR_VOLTAGES.type_name, k))
            for k in range(64)]
    with small_disk(tmp_path) as disk:
        out = disk / name
        w = BagWriter(out, compression=compression, chunk_size=50_000)
        w.add_attachment("design.npz", os.urandom(1_500_000), "application/octet-stream", 0)
        st = w.add_topic("/sensor_voltages", topic_table.SENSOR_VOLTAGES.type_name,
                         [topic_table.qos_settings(topic_table.QosKind.LOOP)])
        taken = _fill(w, st, data)
        kept = w.message_count
        assert w.stopped
        assert w.failure == f"No space left on device ({w.path})"
        assert 0 < kept < taken
        assert w.dropped == taken - kept  # the chunk the disk refused
        with pytest.raises(RecorderError, match="stopped after"):  # no silent continuation
            w.write(st, data[0], 0, 0)
        w.finishing()
        w.add_metadata("blade_recorder", {"counters": "{}"})  # the closing records fit
        w.close()
        rec = Recording(out)
        assert rec.complete
        assert rec.recover_hint is None
        assert [m.data for m in rec.messages()] == [data[i % len(data)] for i in range(kept)]
        assert "blade_recorder" in rec.metadata()
        assert "design.npz" in rec.attachments()
        with AnyReader([out]) as reader:
            assert reader.message_count == kept
        if name == "BAG":
            assert (out / "metadata.yaml").is_file()
            assert not (out / "metadata.yaml.tmp").exists()
        assert os.stat(w.path).st_blocks * 512 < os.stat(w.path).st_size + 8192  # no reserve


@pytest.mark.multiprocess
def test_without_preallocation_a_full_disk_says_recover(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A filesystem that cannot reserve space (fallocate unsupported): the writer says so;
    a write the disk refuses is cut back to the last chunk, and when nothing is left for the
    summary the file stays incomplete, the error naming the way out."""
    import errno

    from rclpy.serialization import serialize_message

    from blade_ros import bag_stream
    from tests.ros.helpers import sample

    monkeypatch.setattr(bag_stream, "_fallocate", lambda *_: errno.EOPNOTSUPP)
    data = [serialize_message(sample(topic_table.SENSOR_VOLTAGES.type_name, 1))]
    with small_disk(tmp_path, "256k") as disk:
        w = BagWriter(disk / "x.mcap", chunk_size=8192)
        assert "cannot reserve space" in caplog.text
        st = w.add_topic("/sensor_voltages", topic_table.SENSOR_VOLTAGES.type_name,
                         [topic_table.qos_settings(topic_table.QosKind.LOOP)])
        _fill(w, st, data)
        with contextlib.suppress(OSError), (disk / "filler").open("wb", buffering=0) as f:
            while True:  # someone else takes what the cut gave back
                f.write(b"x" * 512)
        with pytest.raises(RecorderError, match=r"finalizing .*x\.mcap failed after \d+ "
                                                r"messages: the disk is full\..*--recover"):
            w.close()
        rec = Recording(disk / "x.mcap", quiet=True)
        assert not rec.complete
        assert sum(1 for _ in rec.messages()) == w.message_count  # cut at a chunk boundary


@pytest.mark.multiprocess
def test_blade_record_reports_unwritable_path_and_exits_2(tmp_path: Path) -> None:
    res = _blade("record", "-o", str(tmp_path / "missing" / "x.mcap"), "--duration", "1")
    assert res.returncode == 2
    assert "directory" in res.stderr
    assert "does not exist" in res.stderr
    assert not (tmp_path / "missing").exists()


@pytest.mark.multiprocess
def test_blade_record_reports_a_full_disk_and_exits_2() -> None:
    res = _blade("record", "-o", "/dev/full", "--force", "--duration", "1")
    assert res.returncode == 2
    assert "cannot create /dev/full: No space left on device" in res.stderr


@pytest.mark.multiprocess
def test_blade_record_rejects_unknown_topics_and_bad_metadata(tmp_path: Path) -> None:
    res = _blade("record", "-o", str(tmp_path / "a.mcap"), "--topics", "nope")
    assert res.returncode == 2
    assert "unknown topic 'nope'" in res.stderr
    res = _blade("record", "-o", str(tmp_path / "b.mcap"), "--meta", "novalue")
    assert res.returncode == 2
    assert "is not KEY=VALUE" in res.stderr
    res = _blade("record", "--duration", "1")
    assert res.returncode == 2
    assert "no output file" in res.stderr


@pytest.mark.multiprocess
def test_reader_errors_are_specific(tmp_path: Path) -> None:
    with pytest.raises(McapReadError, match="does not exist"):
        Recording(tmp_path / "none.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapReadError, match="is not an MCAP file"):
        Recording(bad)
    res = _blade("record", "--recover", str(bad), "-o", str(tmp_path / "out.mcap"))
    assert res.returncode == 2  # an unreadable input is a usage error
    assert "is not an MCAP file" in res.stderr

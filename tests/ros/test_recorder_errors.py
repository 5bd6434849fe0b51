"""Clear errors: unwritable path, full disk, existing file, bad configuration."""

from __future__ import annotations

import errno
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
    with pytest.raises(RecorderError, match="the disk is full"):
        BagWriter(Path("/dev/full"), overwrite=True)


class _FillingDisk(io.RawIOBase):
    """A file that accepts ``capacity`` bytes, then fails with ENOSPC."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.written = bytearray()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return len(self.written)

    def write(self, b: Any) -> int:
        data = bytes(b)
        if len(self.written) + len(data) > self.capacity:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += data
        return len(data)


def test_full_disk_mid_recording_stops_with_a_clear_error(monkeypatch: pytest.MonkeyPatch,
                                                         tmp_path: Path) -> None:
    from rclpy.serialization import serialize_message

    from tests.ros.helpers import sample

    disk = _FillingDisk(20_000)
    monkeypatch.setattr(BagWriter, "_open", staticmethod(
        lambda _path, _overwrite: io.BufferedWriter(disk)))
    w = BagWriter(tmp_path / "x.mcap", chunk_size=4096)
    st = w.add_topic("/sensor_voltages", topic_table.SENSOR_VOLTAGES.type_name,
                     [topic_table.qos_settings(topic_table.QosKind.LOOP)])
    data = serialize_message(sample(topic_table.SENSOR_VOLTAGES.type_name, 1))

    def fill() -> None:
        for i in range(10_000):
            w.write(st, data, i, i)

    with pytest.raises(RecorderError, match=r"failed after \d+ messages: the disk is full.*"
                                            r"--recover"):
        fill()
    with pytest.raises(RecorderError, match="the disk is full"):  # no silent continuation
        w.write(st, data, 0, 0)
    with pytest.raises(RecorderError, match="the disk is full"):
        w.close()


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
    assert "the disk is full" in res.stderr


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

"""A SIGKILLed recorder loses at most its last flush period; its file names the fix, and after
``blade record --recover`` rosbags opens it and decodes every message.

rosbags reads a bare ``.mcap`` (no rosbag2 bag folder, no metadata.yaml): `rosbags.highlevel.
AnyReader([path])` opens it with `rosbags.rosbag2.Reader`, which picks its MCAP storage reader
by the ``.mcap`` suffix and needs the file's summary and footer — what a killed recorder never
wrote ("File end magic is invalid") and what the recovered file has.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording, recover_command
from blade_ros.bag_recover import recover
from blade_ros.bag_writer import BagWriter
from blade_ros.errors import McapReadError, RecorderError
from blade_ros.recorder import DEFAULT_FLUSH_PERIOD, PARAMETERS
from tests.commands import BLADE
from tests.ros.helpers import Publishers, sample

#: Publishing rate of the test stream (the loop's).
RATE_HZ = 1000.0
#: Delivery margin on top of the flush period: a message still on its way to the recorder
#: when it is killed is lost too. The recorder takes its queued messages after every wake-up
#: and naps batch_period (5 ms) in between; localhost DDS delivery takes well under 1 ms; the
#: flush timer fires at most one executor turn late (a drain of <= 200 messages, ~1 ms). 50 ms
#: is ten times that sum, for a loaded test machine.
MARGIN_S = 0.05
#: Kill this far into a flush period, measured from a flush seen on disk: near the worst case.
KILL_PHASE = 0.9
SV = topic_table.SENSOR_VOLTAGES


def test_default_flush_period_bounds_the_loss_to_250_ms() -> None:
    import argparse

    from blade_ros.cli import add_record_arguments

    assert PARAMETERS["flush_period"].default == DEFAULT_FLUSH_PERIOD <= 0.25
    assert "a SIGKILL loses at most" in PARAMETERS["flush_period"].description
    parser = argparse.ArgumentParser()
    add_record_arguments(parser)
    helps = {a.dest: a.help or "" for a in parser._actions}
    assert f"default {DEFAULT_FLUSH_PERIOD}" in helps["flush_period"]


def _start_recorder(tmp_path: Path, out: Path) -> subprocess.Popen[str]:
    """``python -m blade_ros.recorder --ros-args --params-file F``, default flush period."""
    params = tmp_path / "run.yaml"
    params.write_text(f"blade_recorder:\n  ros__parameters:\n    output: {out}\n"
                      "    topics: [sensor_voltages]\n    node_parameters: false\n")
    return subprocess.Popen(
        [sys.executable, "-m", "blade_ros.recorder", "--ros-args", "--params-file", str(params)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _publish_then_kill(pubs: Publishers, proc: subprocess.Popen[str], out: Path,
                       period: float) -> tuple[list[float], float, float]:
    """Publish sensor_voltages k = 0, 1, ... at `RATE_HZ`; after a warm-up, watch the file for
    a flush (it grows only when a chunk is written) and SIGKILL the recorder `KILL_PHASE` of a
    period later. Returns the send time of every k, the time the flush was seen, and the
    time of the kill (time.monotonic)."""
    sent: list[float] = []
    t0 = time.monotonic()
    size = out.stat().st_size
    flushed_at: float | None = None
    while True:
        now = time.monotonic()
        if flushed_at is None:
            grown = out.stat().st_size
            if grown != size and now - t0 > 0.5:
                flushed_at = now
            size = grown
        if flushed_at is not None and now >= flushed_at + KILL_PHASE * period:
            break
        assert now - t0 < 10.0, "the recorder's file did not grow: no flush in 10 s"
        pubs.publish(SV.name, sample(SV.type_name, len(sent)))
        sent.append(time.monotonic())
        time.sleep(max(0.0, t0 + len(sent) / RATE_HZ - time.monotonic()))
    killed_at = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    assert flushed_at is not None
    return sent, flushed_at, killed_at


@pytest.mark.multiprocess
def test_sigkill_loses_at_most_the_last_flush_period_and_recovers_for_rosbags(
        ros_context: Any, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "killed.mcap"
    period = float(PARAMETERS["flush_period"].default)  # the default is what is tested
    proc = _start_recorder(tmp_path, out)
    pubs = Publishers(ros_context, [SV])
    try:
        pubs.wait_for_subscribers()
        sent, flushed_at, killed_at = _publish_then_kill(pubs, proc, out, period)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        pubs.close()

    # (b) our reader: the completed chunks, a gap-free prefix, and the fix named.
    with caplog.at_level(logging.WARNING, logger="blade_ros.bag_reader"):
        rec = Recording(out)
    assert not rec.complete
    assert recover_command(out) in caplog.text
    assert rec.recover_hint is not None
    assert str(out) in rec.recover_hint
    assert f"`blade record --recover {out}`" in rec.recover_hint
    ks = [int(msg.k) for _, msg in rec.decoded([topic_table.resolve(SV.name)])]
    n = len(ks)
    assert ks == list(range(n))
    with pytest.raises(McapReadError, match="blade record --recover") as err:
        rec.counters()
    assert str(out) in str(err.value)

    # (a) lost: only messages sent in the last flush period (+ margin) before the kill ...
    lost = len(sent) - n
    print(f"sent {len(sent)}, recorded {n}, lost {lost}, the oldest sent "
          f"{(killed_at - sent[n]) * 1e3 if lost else 0:.0f} ms before the kill (flush period "
          f"{period * 1e3:.0f} ms, killed {KILL_PHASE:.0%} into it)")
    # (by send time: a publisher catching up after a stall sends faster than RATE_HZ)
    if lost:
        oldest_lost = killed_at - sent[n]
        assert oldest_lost <= period + MARGIN_S, (
            f"lost {lost} messages, the oldest sent {oldest_lost * 1e3:.0f} ms before the kill "
            f"(flush period {period * 1e3:.0f} ms + margin {MARGIN_S * 1e3:.0f} ms)")
    # ... and everything sent up to the flush seen on disk (less the margin) is in the file.
    assert n >= sum(1 for t in sent if t < flushed_at - MARGIN_S)

    # rosbags refuses the killed file ...
    with pytest.raises(AnyReaderError, match="end magic"), AnyReader([out]):
        pass
    # (c) ... and reads the recovered one (the CLI), every message decoded.
    fixed = tmp_path / "fixed.mcap"
    res = subprocess.run([BLADE, "record", "--recover", str(out), "-o", str(fixed)],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    got = []
    with AnyReader([fixed], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        assert [(c.topic, c.msgcount) for c in reader.connections] == [("/sensor_voltages", n)]
        for conn, _t, raw in reader.messages():
            got.append(int(reader.deserialize(raw, conn.msgtype).k))  # type: ignore[attr-defined]
    assert got == ks
    rec2 = Recording(fixed)
    assert rec2.complete
    assert rec2.recover_hint is None
    assert sum(1 for _ in rec2.messages()) == n
    assert rec2.counters()["/sensor_voltages"]["gaps"] == 0


def _killed_copy(tmp_path: Path) -> tuple[Path, int]:
    """A file as a SIGKILL after a flush leaves it: chunks flushed, no summary, no footer."""
    from rclpy.serialization import serialize_message

    path = tmp_path / "live.mcap"
    w = BagWriter(path)
    ch = w.add_topic("/sensor_voltages", SV.type_name, [topic_table.qos_settings(SV.qos)])
    for k in range(30):
        w.write(ch, serialize_message(sample(SV.type_name, k)), 1_000 + k, 1_000 + k)
    w.flush()
    w.write(ch, serialize_message(sample(SV.type_name, 30)), 2_000, 2_000)  # open chunk: lost
    killed = tmp_path / "killed copy.mcap"  # a space: the command is quoted
    killed.write_bytes(path.read_bytes())
    w.close()
    return killed, 30


def test_reader_errors_on_incomplete_files_name_the_file_and_the_fix(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader, AnyReaderError

    killed, n = _killed_copy(tmp_path)
    rec = Recording(killed, quiet=True)
    assert not rec.complete
    assert sum(1 for _ in rec.messages()) == n
    hint = rec.recover_hint
    assert hint is not None
    assert "\n" not in hint
    assert f"`blade record --recover '{killed}'`" in hint
    with pytest.raises(McapReadError, match="blade record --recover") as err:
        rec.counters()
    assert str(killed) in str(err.value)
    with pytest.raises(AnyReaderError, match="end magic"), AnyReader([killed]):
        pass
    fixed = tmp_path / "fixed.mcap"
    assert recover(killed, fixed) == {"/sensor_voltages": n}
    with AnyReader([fixed]) as reader:
        assert sum(1 for _ in reader.messages()) == n
    # a file cut inside its header: the file is named, nothing to recover
    data = killed.read_bytes()
    for cut, says in ((0, "is empty"), (4, "ends inside its MCAP header"),
                      (20, "ends inside its MCAP header")):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        with pytest.raises(McapReadError, match=says) as err:
            Recording(part)
        assert str(part) in str(err.value)
    # the recovered file cannot replace its source
    with pytest.raises(RecorderError, match="cannot replace its source"):
        recover(killed, killed, overwrite=True)
    assert Recording(killed, quiet=True).truncation is not None

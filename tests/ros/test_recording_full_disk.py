"""A recording fault never stops control (issue 27, item 4 and acceptance 4): recording into
a 2 MB tmpfs, `blade loop` runs every step it was asked for and ends DEGRADED (exit 5) naming
the step and the error, with no traceback, and the partial bag opens in rosbags; the
standalone `blade record` stops by itself, keeps a complete file and exits 3; with the run's
key it records only authenticated writers, the others counted and kept apart."""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording
from tests.commands import BLADE
from tests.ros.helpers import Publishers, sample, start_recorder, stop, wait_until
from tests.tmpfs import small_disk

#: `blade loop`'s exit code for a DEGRADED run (blade_cli.common.EXIT_DEGRADED).
EXIT_DEGRADED = 5
#: `blade record`'s exit code when a write error stopped the recording early
#: (blade_ros.recorder.EXIT_STOPPED).
EXIT_STOPPED = 3
FULL = re.compile(r"recording stopped at step (\d+): No space left on device \((.+)\); the "
                  r"loop ran on \(the recording keeps the (\d+) messages before it\)")


def _any_reader_count(path: Path) -> int:
    """Messages of ``path`` as rosbags' AnyReader reads them, each one deserialized."""
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
        assert n == reader.message_count
    return n


@pytest.mark.multiprocess
# [plant] slow since the default run's 6 min budget ([process] checks the same recording)
@pytest.mark.parametrize("place", [pytest.param("plant", marks=pytest.mark.slow), "process"])
def test_blade_loop_recording_into_a_full_disk_runs_every_step(
        tmp_path: Path, atr_design_file_default: Path, place: str) -> None:
    """Acceptance 4: `blade loop` (lockstep, three nodes) recording into a 2 MB tmpfs — the
    recorder in the plant's process, or a process of its own."""
    steps = 1000
    with small_disk(tmp_path) as disk:
        out = disk / "run"
        res = subprocess.run(
            [BLADE, "loop", "--duration", str(steps / 1000), "--design",
             str(atr_design_file_default), "--record", str(out), "--recorder", place,
             "--json"],
            capture_output=True, text=True, timeout=600, check=False)
        assert "Traceback" not in res.stderr, res.stderr
        assert res.returncode == EXIT_DEGRADED, res.stderr
        summary: dict[str, Any] = json.loads(res.stdout)
        assert summary["requested_steps"] == steps
        assert summary["steps"] == steps  # the loop ran on: every step
        assert summary["verdict"] == "DEGRADED"
        faults = [m for r in summary["reasons"] if (m := FULL.fullmatch(r))]
        assert len(faults) == 1, summary["reasons"]
        assert len(summary["reasons"]) == 1, summary["reasons"]  # nothing else went wrong
        at, where, kept = int(faults[0][1]), Path(faults[0][2]), int(faults[0][3])
        assert 0 < at < steps
        assert where == out / "run_0.mcap"
        r = summary["recorder"]
        assert r["stopped"] is True
        assert r["stopped_at_step"] == at
        assert r["final_error"] is None
        assert r["messages_written"] == kept > 0
        assert r["authentication"] == "authenticated"  # the run's key: only the loop's writers
        assert r["rejected"] == {}
        assert (out / "metadata.yaml").is_file()
        rec = Recording(out)
        assert rec.complete  # readable without --recover
        assert rec.recover_hint is None
        meta = rec.metadata()["blade_recorder"]
        assert meta["stopped"] == "true"
        assert meta["stopped_at_step"] == str(at)
        assert "No space left on device" in meta["error"]
        assert _any_reader_count(out) == kept
        ks = [m.k for _, m in rec.decoded(["/sensor_voltages"])]
        # from the start, in order, no gaps, up to the error (a recorder in its own process
        # also records the plant's lockstep resends of a step: the same k again)
        assert ks == sorted(ks)
        assert sorted(set(ks)) == list(range(ks[-1] + 1))
        assert 0 < len(ks) <= at + 1


def _stream(pubs: Publishers, proc: subprocess.Popen[str], limit: float) -> int:
    """Publish sensor_voltages k = 0, 1, ... (about 4 kHz) until ``proc`` exits; returns the
    count sent."""
    k = 0
    end = time.monotonic() + limit
    while proc.poll() is None and time.monotonic() < end:
        for _ in range(40):
            pubs.publish("sensor_voltages", sample(topic_table.SENSOR_VOLTAGES.type_name, k))
            k += 1
        time.sleep(0.01)
    return k


@pytest.mark.multiprocess
def test_blade_record_into_a_full_disk_stops_cleanly(ros_context: Any, tmp_path: Path) -> None:
    """The standalone recorder on a write error: it stops by itself, says at which step and
    why, exits 3 and leaves a complete file with what it wrote before the error."""
    with small_disk(tmp_path) as disk:
        (disk / "filler").write_bytes(b"\0" * 1_200_000)
        out = disk / "rec"
        proc = start_recorder(out, "--compression", "none", "--chunk-size", "16384",
                              topics=["sensor_voltages"])
        pubs = Publishers(ros_context, [topic_table.SENSOR_VOLTAGES])
        try:
            pubs.wait_for_subscribers()
            sent = _stream(pubs, proc, limit=60.0)
            wait_until(lambda: proc.poll() is not None, 30.0, "the recorder to stop")
        finally:
            pubs.close()
            if proc.poll() is None:
                proc.kill()
        _, err = proc.communicate(timeout=30)
        assert "Traceback" not in err, err
        assert proc.returncode == EXIT_STOPPED, err
        m = re.search(r"recording stopped at step (\d+): No space left on device .*; .*rec "
                      r"keeps the (\d+) messages written before, complete", err)
        assert m is not None, err
        at, kept = int(m[1]), int(m[2])
        assert 0 < kept <= at + 1 <= sent
        rec = Recording(out)
        assert rec.complete
        ks = [msg.k for _, msg in rec.decoded(["/sensor_voltages"])]
        assert len(ks) == kept
        assert ks == sorted(ks)
        assert _any_reader_count(out) == kept
        meta = rec.metadata()["blade_recorder"]
        assert (meta["stopped"], meta["stopped_at_step"]) == ("true", str(at))


@pytest.mark.multiprocess
def test_blade_record_with_the_key_keeps_an_unauthenticated_writer_apart(
        ros_context: Any, tmp_path: Path) -> None:
    """`blade record --key`: a writer without a valid tag is not recorded — its first message
    is ``unauthenticated``, the rest ``banned_writer`` — counted, and with
    ``--rejected-output`` kept in a bag of their own."""
    from blade_node_base.auth import write_key

    key = write_key(str(tmp_path / "loop.key"))
    out, apart = tmp_path / "rec", tmp_path / "apart"
    proc = start_recorder(out, "--key", str(key), "--rejected-output", str(apart),
                          topics=["sensor_voltages"])
    pubs = Publishers(ros_context, [topic_table.SENSOR_VOLTAGES])
    try:
        pubs.wait_for_subscribers()
        for k in range(20):
            pubs.publish("sensor_voltages", sample(topic_table.SENSOR_VOLTAGES.type_name, k))
            time.sleep(0.002)
        pubs.wait_acked()
        code, err = stop(proc)
    finally:
        pubs.close()
    assert code == 0, err
    assert "Traceback" not in err, err
    assert "wrote 0 messages" in err
    assert "rejected {'unauthenticated': 1, 'banned_writer': 19}" in err
    rec = Recording(out)
    assert rec.complete
    assert sum(1 for _ in rec.messages()) == 0
    assert rec.metadata()["blade_run"]["recorder.authentication"] == "authenticated"
    kept = Recording(apart)
    assert kept.complete
    assert [m.k for _, m in kept.decoded(["/sensor_voltages"])] == list(range(20))
    counters = json.loads(kept.metadata()["blade_rejected"]["counters"])
    assert counters["rejected"] == {"unauthenticated": 1, "banned_writer": 19}

"""A `blade loop --record BAG` is a rosbag2 bag folder that stock readers open (rosbags), with
zstd chunks, empty rosbag2 compression fields and one clock (lockstep: sim time everywhere)."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import yaml

from blade_ros.cdr import leading_stamp

from ..commands import BLADE

STEPS = 400


def _loop(design: Path, out: Path, *extra: str) -> dict[str, Any]:
    t0 = time.monotonic()
    res = subprocess.run([BLADE, "loop", "--in-process", "--duration", str(STEPS / 1000),
                          "--design", str(design), "--record", str(out), "--json", *extra],
                         capture_output=True, text=True, timeout=600, check=False)
    wall = time.monotonic() - t0
    assert res.returncode == 0, res.stderr
    summary: dict[str, Any] = json.loads(res.stdout)
    summary["_test_wall_s"] = wall
    return summary


def _mcap_facts(path: Path) -> dict[str, Any]:
    """What the MCAP file itself says (mcap's reader, independent of our bag code)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        counts: Counter[str] = Counter()
        stamps, logs = [], []
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            stamps.append(leading_stamp(message.data))
            logs.append(message.log_time)
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return {"counts": counts, "stamps": stamps, "logs": logs, "chunks": chunks, "meta": meta,
            "stats": summary.statistics}


@pytest.fixture(scope="module")
def bag(atr_design_file_default: Path, tmp_path_factory: pytest.TempPathFactory
        ) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("bags") / "run1"
    return out, _loop(atr_design_file_default, out)


@pytest.mark.multiprocess
def test_the_recording_is_a_bag_folder_rosbags_opens(bag: tuple[Path, dict[str, Any]]) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    folder, _ = bag
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    # MCAP chunk compression is not rosbag2 compression: both fields stay empty.
    assert info["compression_format"] == ""
    assert info["compression_mode"] == ""
    facts = _mcap_facts(folder / "run1_0.mcap")
    assert {c.compression for c in facts["chunks"]} == {"zstd"}
    embedded = yaml.safe_load(facts["meta"]["rosbag2"]["serialized_metadata"])
    assert embedded["compression_format"] == ""
    assert embedded["compression_mode"] == ""
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in info["topics_with_message_count"]}
    assert meta_counts == dict(facts["counts"])
    assert info["message_count"] == sum(facts["counts"].values())
    assert info["files"][0]["message_count"] == info["message_count"]
    decoded: Counter[str] = Counter()
    with AnyReader([folder], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        assert reader.message_count == info["message_count"]
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            decoded[conn.topic] += 1
    assert decoded == facts["counts"]
    assert decoded["/sensor_voltages"] == STEPS


@pytest.mark.multiprocess
def test_a_lockstep_recording_has_one_clock(bag: tuple[Path, dict[str, Any]]) -> None:
    """log_time range = sim-time range (the stamps: k dt from 0), never decreasing in the file
    (so no two chunks overlap), /diagnostics stamped in the same sim time."""
    folder, _ = bag
    facts = _mcap_facts(folder / "run1_0.mcap")
    dt = 1_000_000
    assert min(facts["stamps"]) == 0
    assert max(facts["stamps"]) == (STEPS - 1) * dt
    assert facts["stats"].message_start_time == 0
    assert facts["stats"].message_end_time == (STEPS - 1) * dt
    assert all(b >= a for a, b in zip(facts["logs"], facts["logs"][1:], strict=False))
    chunks = facts["chunks"]
    assert len(chunks) > 1
    for a, b in itertools.pairwise(chunks):
        assert b.message_start_time >= a.message_end_time


@pytest.mark.multiprocess
def test_zstd_recording_is_smaller_and_compression_is_an_option(
        atr_design_file_default: Path, bag: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    folder, _ = bag
    zstd = _mcap_facts(folder / "run1_0.mcap")["chunks"]
    # The messages (the attached design file is stored as it is): noisy float64 payloads
    # compress about 2x (bench/bench_recording_size.py prints the main job's figure).
    ratio = sum(c.compressed_size for c in zstd) / sum(c.uncompressed_size for c in zstd)
    assert ratio < 0.6, ratio
    plain = tmp_path / "plain"
    _loop(atr_design_file_default, plain, "--compression", "none")
    chunks = _mcap_facts(plain / "plain_0.mcap")["chunks"]
    assert {c.compression for c in chunks} == {""}
    assert all(c.compressed_size == c.uncompressed_size for c in chunks)


@pytest.mark.multiprocess
def test_a_single_mcap_file_is_still_possible(atr_design_file_default: Path,
                                              tmp_path: Path) -> None:
    out = tmp_path / "one.mcap"
    _loop(atr_design_file_default, out)
    assert out.is_file()
    assert not (tmp_path / "metadata.yaml").exists()


@pytest.mark.multiprocess
def test_the_summary_reports_the_commands_true_wall_time(
        bag: tuple[Path, dict[str, Any]]) -> None:
    _, summary = bag
    wall = summary["_test_wall_s"]
    assert summary["loop_wall_s"] <= summary["bringup_wall_s"] <= summary["command_wall_s"]
    # The command's own figure covers interpreter start-up, imports, design load, run and
    # shutdown: all but the moments the test's subprocess.run spends around the process.
    # (+20 ms: /proc gives the start time in 10 ms clock ticks, rounded down)
    assert 0.85 * wall <= summary["command_wall_s"] <= wall + 0.02, (
        summary["command_wall_s"], wall)


@pytest.mark.multiprocess
def test_progress_on_a_terminal(atr_design_file_default: Path) -> None:
    """On a terminal, `blade loop` redraws steps, rate and ETA; in a pipe it stays quiet."""
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen([BLADE, "loop", "--in-process", "--duration", "2", "--design",
                             str(atr_design_file_default)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave, env=dict(os.environ))
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    out, _ = proc.communicate(timeout=300)
    os.close(master)
    assert proc.returncode == 0
    tty = b"".join(chunks).decode(errors="replace")
    lines = [seg.strip() for seg in tty.split("\r") if "steps/s, ETA" in seg]
    assert lines, tty
    assert any("/2000 (" in line for line in lines)
    assert "ETA" not in out.decode()


@pytest.mark.multiprocess
def test_readers_take_the_folder_and_recover_makes_a_bag(
        bag: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    """`Recording` (analyze, replay) reads the folder as its file; a bag whose recorder was
    killed (cut MCAP, no metadata.yaml yet) is recovered into a new bag folder rosbags opens."""
    import shutil

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from blade_ros.bag_reader import Recording

    folder, _ = bag
    via_folder = [(m.topic, m.data) for m in Recording(folder).messages()]
    via_file = [(m.topic, m.data) for m in Recording(folder / "run1_0.mcap").messages()]
    assert via_folder == via_file
    assert len(via_folder) > STEPS
    killed = tmp_path / "killed"
    killed.mkdir()
    data = (folder / "run1_0.mcap").read_bytes()
    # cut off the summary and the last chunks (the attached design file comes first)
    (killed / "killed_0.mcap").write_bytes(data[: len(data) - 150_000])
    res = subprocess.run([BLADE, "record", "--recover", str(killed)], capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    fixed = tmp_path / "killed.recovered"
    assert sorted(p.name for p in fixed.iterdir()) == ["killed.recovered_0.mcap",
                                                       "metadata.yaml"]
    with AnyReader([fixed], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        n = sum(1 for _ in reader.messages())
    assert 0 < n < len(via_folder)
    shutil.rmtree(killed)


@pytest.mark.multiprocess
def test_a_realtime_recording_is_wall_time_without_overlapping_chunks(
        atr_design_file_default: Path, tmp_path: Path) -> None:
    out = tmp_path / "rt"
    t0 = time.time_ns()
    res = subprocess.run([BLADE, "loop", "--in-process", "--mode", "realtime", "--duration",
                          "1.5", "--design", str(atr_design_file_default), "--record", str(out),
                          "--json"],
                         capture_output=True, text=True, timeout=600, check=False)
    # 5 (DEGRADED): this delay-0 design misses deadlines in realtime; the clock is the point
    assert res.returncode in (0, 5), res.stderr
    t1 = time.time_ns()
    facts = _mcap_facts(out / "rt_0.mcap")
    assert t0 <= facts["stats"].message_start_time <= facts["stats"].message_end_time <= t1
    assert all(b >= a for a, b in itertools.pairwise(facts["logs"]))
    for a, b in itertools.pairwise(facts["chunks"]):
        assert b.message_start_time >= a.message_end_time
    meta = facts["meta"]["blade_recorder"]
    assert meta["clock"] == "wall"
    assert int(meta["log_time_max_raise_ns"]) < 100_000_000  # a batch of takes, not more

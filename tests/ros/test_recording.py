"""Recordings read back by rosbags and mcap_ros2 with every field, types from the file; SIGINT /
SIGTERM leave a complete file, SIGKILL every completed chunk (and --recover the rest)."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from blade_ros import topics as topic_table
from blade_ros.bag_reader import Recording
from blade_ros.bag_recover import recover
from tests.ros.helpers import Publishers, plain, sample, start_recorder, stop, wait_until

N_PER_TOPIC = 20


def _publish_all(ctx: Any, out: Path, *extra: str, skip_k: int | None = None
                 ) -> tuple[dict[str, list[Any]], tuple[int, str]]:
    """Record every topic of the table while publishing N_PER_TOPIC samples of each."""
    proc = start_recorder(out, *extra)
    pubs = Publishers(ctx, topic_table.TOPICS)
    sent: dict[str, list[Any]] = {topic_table.resolve(s.name): [] for s in topic_table.TOPICS}
    try:
        pubs.wait_for_subscribers()
        for k in range(N_PER_TOPIC):
            if k == skip_k:
                continue
            for spec in topic_table.TOPICS:
                m = sample(spec.type_name, k)
                pubs.publish(spec.name, m)
                sent[topic_table.resolve(spec.name)].append(m)
            time.sleep(0.002)
        pubs.wait_acked()
        time.sleep(0.3)  # best-effort /clock has no acknowledgement
    finally:
        result = stop(proc, signal.SIGINT)
        pubs.close()
    return sent, result


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, list[Any]]]:
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        out = tmp_path_factory.mktemp("rec") / "all.mcap"
        sent, (code, err) = _publish_all(ctx, out, "--meta", "design_hash=abc123")
    finally:
        rclpy.shutdown(context=ctx)
    assert code == 0, err
    return out, sent


def _ours(sent: dict[str, list[Any]], topic: str, got: list[Any]) -> list[Any]:
    """The recorder's own diagnostics are recorded too; keep only the test's messages."""
    if topic != "/diagnostics":
        return got
    names = {m.status[0].name for m in sent[topic]}
    return [g for g in got if g["status"] and g["status"][0]["name"] in names]


@pytest.mark.multiprocess
def test_rosbags_reads_every_field_with_types_from_the_file(recording: Any) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path, sent = recording
    got: dict[str, list[Any]] = {t: [] for t in sent}
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for conn, _t, raw in reader.messages():
            got[conn.topic].append(plain(reader.deserialize(raw, conn.msgtype)))
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    for topic, msgs in sent.items():
        assert _ours(sent, topic, got[topic]) == [plain(m) for m in msgs], topic
        assert qos[topic], f"{topic}: no offered QoS parsed"


@pytest.mark.multiprocess
def test_mcap_ros2_decoder_reads_every_field(recording: Any) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, sent = recording
    got: dict[str, list[Any]] = {t: [] for t in sent}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _msg, decoded in reader.iter_decoded_messages():
            got[channel.topic].append(plain(decoded))
    for topic, msgs in sent.items():
        assert _ours(sent, topic, got[topic]) == [plain(m) for m in msgs], topic


@pytest.mark.multiprocess
def test_file_has_the_rosbag2_layout(recording: Any) -> None:
    from mcap.reader import make_reader

    path, sent = recording
    with path.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary.statistics is not None
    assert summary.statistics.message_count >= sum(len(v) for v in sent.values())
    assert summary.chunk_indexes, "the file is not chunked"
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert "/msg/" in schema.name
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert {"history", "depth", "reliability", "durability", "deadline", "lifespan",
                "liveliness", "liveliness_lease_duration",
                "avoid_ros_namespace_conventions"} <= set(profiles[0])
    bag = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert bag["version"] == 9
    assert bag["storage_identifier"] == "mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in bag["topics_with_message_count"]}
    for topic, msgs in sent.items():
        assert counts[topic] >= len(msgs)
    assert meta["blade_run"]["user.design_hash"] == "abc123"
    assert meta["blade_run"]["software.version.active-blade-loop"]
    counters = json.loads(meta["blade_recorder"]["counters"])
    for topic, msgs in sent.items():
        if topic_table.by_resolved_name(topic).has_step_index:  # type: ignore[union-attr]
            assert counters[topic] == {"received": len(msgs), "gaps": 0, "out_of_order": 0,
                                       "repeats": 0, "undecodable": 0}


@pytest.mark.multiprocess
def test_step_gaps_are_counted_in_the_file(ros_context: Any, tmp_path: Path) -> None:
    out = tmp_path / "gap.mcap"
    sent, (code, err) = _publish_all(ros_context, out, skip_k=5)
    assert code == 0, err
    counters = Recording(out).counters()
    assert counters["/sensor_voltages"]["gaps"] == 1
    assert counters["/sensor_voltages"]["received"] == N_PER_TOPIC - 1
    assert "step gaps" in err
    assert len(sent["/sensor_voltages"]) == N_PER_TOPIC - 1


def _stream(pubs: Publishers, seconds: float, k0: int = 0, rate: float = 500.0) -> int:
    """Publish sensor_voltages k0, k0+1, ... at ``rate`` for ``seconds``; returns the next k."""
    t0 = time.monotonic()
    k = k0
    while time.monotonic() - t0 < seconds:
        pubs.publish("sensor_voltages", sample(topic_table.SENSOR_VOLTAGES.type_name, k))
        k += 1
        time.sleep(max(0.0, t0 + (k - k0) / rate - time.monotonic()))
    return k


@pytest.mark.multiprocess
# SIGTERM slow since the default run's 6 min budget (the same shutdown path as SIGINT)
@pytest.mark.parametrize("sig", [signal.SIGINT,
                                 pytest.param(signal.SIGTERM, marks=pytest.mark.slow)],
                         ids=["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_leave_a_complete_file(ros_context: Any, tmp_path: Path,
                                                  sig: int) -> None:
    out = tmp_path / "sig.mcap"
    proc = start_recorder(out, topics=["sensor_voltages"])
    pubs = Publishers(ros_context, [topic_table.SENSOR_VOLTAGES])
    pubs.wait_for_subscribers()
    n = _stream(pubs, 1.0)
    pubs.wait_acked()
    code, err = stop(proc, sig)
    pubs.close()
    assert code == 0, err
    rec = Recording(out)
    assert rec.complete
    assert rec.truncation is None
    ks = [msg.k for _, msg in rec.decoded(["/sensor_voltages"])]
    assert ks == list(range(n))


# slow since the default run's 6 min budget; covered there by
# test_recorder_kill.py::test_sigkill_loses_at_most_the_last_flush_period_and_recovers_for_rosbags
@pytest.mark.slow
@pytest.mark.multiprocess
def test_sigkill_leaves_every_completed_chunk_readable(ros_context: Any, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    proc = start_recorder(out, "--flush-period", "0.2", topics=["sensor_voltages"])
    pubs = Publishers(ros_context, [topic_table.SENSOR_VOLTAGES])
    pubs.wait_for_subscribers()
    n = _stream(pubs, 1.5)
    pubs.wait_acked()
    time.sleep(1.2)  # >> flush period: everything received so far is in completed chunks
    n_more = _stream(pubs, 0.05, k0=n) - n  # a few more, in the chunk still open
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=10)
    pubs.close()
    assert proc.returncode == -signal.SIGKILL
    rec = Recording(out)
    assert not rec.complete
    ks = [msg.k for _, msg in rec.decoded(["/sensor_voltages"])]
    assert len(ks) >= n, f"only {len(ks)} of the {n} messages flushed before the kill"
    assert ks == list(range(len(ks)))
    assert len(ks) <= n + n_more
    # --recover rewrites it as a complete file with the same messages.
    fixed = tmp_path / "fixed.mcap"
    counts = recover(out, fixed)
    assert counts == {"/sensor_voltages": len(ks)}
    rec2 = Recording(fixed)
    assert rec2.complete
    assert [msg.k for _, msg in rec2.decoded()] == ks
    assert rec2.counters()["/sensor_voltages"]["gaps"] == 0
    assert "blade_run" in rec2.metadata()


@pytest.mark.multiprocess
def test_run_metadata_attachments_node_parameters_and_incompatible_qos(
    ros_context: Any, tmp_path: Path
) -> None:
    """A recording is self-describing, and a publisher it cannot hear is reported, not hidden."""
    import hashlib
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    blade_file = tmp_path / "blade.yaml"
    blade_file.write_text("name: test blade\nelements: 3\n")
    node = Node("sim_params", context=ros_context)
    node.declare_parameter("dt", 0.001)
    node.declare_parameter("mode", "lockstep")
    loud = node.create_publisher(  # best effort: incompatible with the recorder's reliable
        topic_table.message_class(topic_table.SENSOR_VOLTAGES.type_name), "sensor_voltages",
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    diagnostics: list[Any] = []
    node.create_subscription(
        topic_table.message_class(topic_table.DIAGNOSTICS.type_name), "diagnostics",
        diagnostics.append, topic_table.qos_profile(topic_table.DIAGNOSTICS.qos))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    spinning = threading.Event()
    spinning.set()

    def spin() -> None:
        while spinning.is_set():
            ex.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    out = tmp_path / "meta.mcap"
    cmd_proc = start_recorder(out, "--attach", str(blade_file), "--meta", "seed=7",
                              topics=["sensor_voltages"], node_parameters=True)
    try:
        wait_until(out.exists, 30, "the recorder's file")
        loud.publish(sample(topic_table.SENSOR_VOLTAGES.type_name, 0))
        # The recorder reports the publisher it cannot hear on /diagnostics (level ERROR).
        wait_until(lambda: any(st.level == b"\x02" and "incompatible QoS" in st.message
                               for d in list(diagnostics) for st in d.status),
                   30, "an ERROR diagnostic about the incompatible publisher")
    finally:
        code, err = stop(cmd_proc)
        spinning.clear()
        thread.join(timeout=5)
        ex.shutdown()
        node.destroy_node()
    assert code == 0, err
    rec = Recording(out)
    meta = rec.metadata()
    assert meta["blade_run"]["user.seed"] == "7"
    media, data = rec.attachments()["blade.yaml"]
    assert data == blade_file.read_bytes()
    assert media == "application/yaml"
    assert meta["blade_run"]["attachment.blade.yaml.sha256"] == hashlib.sha256(data).hexdigest()
    assert json.loads(meta["blade_recorder"]["incompatible_qos_publishers"]) == {
        "/sensor_voltages": 1}, err
    assert "incompatible" in err
    params = meta["node_parameters:/sim_params"]
    assert json.loads(params["dt"]) == 0.001
    assert json.loads(params["mode"]) == "lockstep"


def test_the_recorder_runs_on_another_process_executor(ros_context: Any, tmp_path: Path) -> None:
    """The public in-process API: `create_recorder`, its node on the caller's executor,
    `Recorder.drain` and `Recorder.finalize` (what `blade loop --in-process --record` does)."""
    from blade_ros.errors import RecorderError
    from blade_ros.executor import make_executor
    from blade_ros.recorder import create_recorder

    with pytest.raises(RecorderError, match="unknown topic 'nope'"):
        create_recorder(ros_context, {"output": str(tmp_path / "bad.mcap"), "topics": ["nope"]})
    out = tmp_path / "inproc.mcap"
    rec = create_recorder(ros_context, {"output": str(out), "topics": ["sensor_voltages"],
                                        "node_parameters": False, "metadata": ["run=inproc"]})
    assert rec.node.get_name() == "blade_recorder"
    executor = make_executor(ros_context)
    executor.add_node(rec.node)
    pubs = Publishers(ros_context, [topic_table.SENSOR_VOLTAGES])
    try:
        wait_until(lambda: pubs.pubs["sensor_voltages"].get_subscription_count() > 0, 15,
                   "the recorder's subscription")
        time.sleep(0.5)
        for k in range(30):
            pubs.publish("sensor_voltages", sample(topic_table.SENSOR_VOLTAGES.type_name, k))
            executor.spin_once(timeout_sec=0.01)
        rec.drain(executor, quiet=0.5)
        rec.finalize()
    finally:
        pubs.close()
        executor.shutdown()
        rec.node.destroy_node()
    recording = Recording(out)
    assert recording.complete
    assert [msg.k for _, msg in recording.decoded()] == list(range(30))
    assert recording.counters()["/sensor_voltages"] == {
        "received": 30, "gaps": 0, "out_of_order": 0, "repeats": 0, "undecodable": 0}
    assert recording.metadata()["blade_run"]["user.run"] == "inproc"

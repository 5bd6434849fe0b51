"""`blade_ros.rcl_compat`: every public function against real rclpy entities in one process,
and its version gate (one line, exit 2, at every process entry point that needs it)."""

from __future__ import annotations

import array
import ctypes
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from blade_ros import topics
from tests.commands import BLADE

REPO = Path(__file__).resolve().parents[2]


def _wait_until(ws: Any, ready: Callable[[], list[Any]], limit: float = 5.0) -> list[Any]:
    """Wait on ``ws`` until ``ready()`` (one of its ready lists) is not empty."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        ws.wait(0.05)
        got = ready()
        if got:
            return got
    pytest.fail("nothing became ready")


def test_every_public_function_against_real_entities(ros_context: Any) -> None:
    from rcl_interfaces.srv import ListParameters  # type: ignore[import-untyped]
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from blade_ros import rcl_compat as rc

    exercised: set[str] = set()

    def uses(*names: str) -> None:
        exercised.update(names)

    # the gate's parts, on this installation (the pinned wheels)
    assert rc.installed_rclpy_version() == rc.RCLPY_TESTED
    layout = rc.installed_rmw_layout()
    assert Path(layout.header).is_file()
    assert layout.gid_storage_size == rc.GID_STORAGE_SIZE
    assert layout.message_info_fields == rc.EXPECTED_MESSAGE_INFO_FIELDS
    assert layout.gid_fields == rc.EXPECTED_GID_FIELDS
    assert rc.compatibility_error(rc.installed_rclpy_version(), layout) == ""
    assert rc.gid_take_unavailable_reason() == ""
    uses("installed_rclpy_version", "installed_rmw_layout", "compatibility_error",
         "gid_take_unavailable_reason", "RmwLayout")

    node = Node("rcl_compat_conformance", context=ros_context, start_parameter_services=False)
    cls = topics.message_class(topics.SENSOR_VOLTAGES.type_name)
    qos = topics.qos_profile(topics.QosKind.LOOP)
    topic = "rcl_compat_test"
    infos: list[Any] = []
    raw = node.create_subscription(cls, topic, lambda _m, i: infos.append(i), qos, raw=True)
    gid = node.create_subscription(cls, topic, lambda _m, i: infos.append(i), qos, raw=True)
    typed = node.create_subscription(cls, topic, lambda _m: None, qos)
    events: list[Any] = []
    node.create_subscription(cls, "rcl_compat_qos", lambda _m: None, qos,
                             event_callbacks=SubscriptionEventCallbacks(
                                 incompatible_qos=events.append))
    fired: list[str] = []
    timer = node.create_timer(0.001, lambda: fired.append("timer"))
    guard = node.create_guard_condition(lambda: fired.append("guard"))
    service = node.create_service(ListParameters, "rcl_compat_srv", lambda _rq, rs: rs)
    client = node.create_client(ListParameters, "rcl_compat_srv")
    pub = node.create_publisher(cls, topic, qos)
    ws = rc.WaitSet(ros_context, subscriptions=[raw, gid, typed], timers=[timer],
                    guards=[guard], clients=[client], services=[service],
                    waitables=node.waitables)
    uses("WaitSet")

    assert rc.wants_message_info(raw)
    assert not rc.wants_message_info(typed)
    uses("wants_message_info")

    # subscriptions: rclpy's take, the drain, the take with the publisher's GID
    end = time.monotonic() + 5
    while pub.get_subscription_count() < 3 and time.monotonic() < end:
        time.sleep(0.01)
    for k in range(5):
        m = cls()
        m.k = k
        m.us = array.array("d", [0.25] * 3)
        pub.publish(m)
    ready = _wait_until(ws, lambda: [s for s in [ws.ready_subscriptions()] if len(s) == 3])
    assert ready == [[raw, gid, typed]]  # (the order given)
    uses("WaitSet.wait", "WaitSet.ready_subscriptions")
    time.sleep(0.2)  # all five delivered to all three
    first = rc.take_message(raw)
    assert first is not None
    data, info = first
    assert isinstance(data, bytes)
    # rclpy 7.1's info: no publisher_gid (rclpy 9.1.1 / 10.0.0 add it, see rcl_compat)
    assert set(info) == {"source_timestamp", "received_timestamp",
                         "publication_sequence_number", "reception_sequence_number"}
    rest = rc.take_messages(raw, 3)  # at most 3 of the 4 left
    assert len(rest) == 3
    assert len(rc.take_messages(raw, 100)) == 1
    assert rc.take_message(raw) is None  # drained
    sequence_numbers = [info["publication_sequence_number"]] + [
        i["publication_sequence_number"] for _, i in rest]
    assert sequence_numbers == list(range(sequence_numbers[0], sequence_numbers[0] + 4))
    obj = rc.take_message(typed)
    assert obj is not None
    assert obj[0].k == 0
    with_gid = rc.take_with_source(gid)
    assert with_gid is not None
    assert with_gid[0] == data  # the same message, the same bytes
    writers = node.get_publishers_info_by_topic(topic)
    assert len(writers) == 1
    assert with_gid[1]["publisher_gid"] == bytes(writers[0].endpoint_gid)
    assert len(with_gid[1]["publisher_gid"]) == rc.GID_STORAGE_SIZE
    assert {k: v for k, v in with_gid[1].items() if k != "publisher_gid"}.keys() == info.keys()
    assert with_gid[1]["publication_sequence_number"] == info["publication_sequence_number"]
    assert with_gid[1]["reception_sequence_number"] == info["reception_sequence_number"]
    # the writer's own GID, as the reader's message info names it
    assert rc.publisher_gid(pub) == with_gid[1]["publisher_gid"]
    uses("take_message", "take_messages", "take_with_source", "publisher_gid")

    # the size limit and the take buffer: a message above max_bytes is not copied into
    # Python (its size is in the info), and a buffer rmw grew for a large message is shrunk
    # back after the take, with a limit or without
    from rclpy.serialization import deserialize_message, serialize_message

    def k_of(data: bytes) -> int:
        return int(deserialize_message(data, cls).k)

    while rc.take_with_source(gid) is not None:
        pass
    rc.take_messages(typed, 100)
    rc.take_messages(raw, 100)
    initial = rc.take_buffer_capacity(gid)
    assert 0 < initial <= rc.KEEP_CAPACITY
    sent: list[bytes] = []
    for k, n in ((10, 3), (11, 40_000), (12, 40_000), (13, 3)):  # 40k doubles: 320 kB
        m = cls()
        m.k = k
        m.us = array.array("d", [0.5] * n)
        pub.publish(m)
        sent.append(serialize_message(m))
    time.sleep(0.3)
    limit = len(sent[0]) + 64  # (rclpy's serialization pads to 4 bytes, rmw's payload not)
    small = rc.take_with_source(gid, max_bytes=limit)
    assert small is not None
    assert k_of(small[0]) == 10
    assert "oversized" not in small[1]
    big = rc.take_with_source(gid, max_bytes=limit)
    assert big is not None
    assert big[0] == b""
    assert big[1]["oversized"] > 320_000
    assert big[1]["publisher_gid"] == with_gid[1]["publisher_gid"]
    assert rc.take_buffer_capacity(gid) >= big[1]["oversized"]  # rmw grew it: kept for now
    whole = rc.take_with_source(gid)  # no limit: all of it
    assert whole is not None
    assert (len(whole[0]), k_of(whole[0])) == (big[1]["oversized"], 12)  # the same size
    assert "oversized" not in whole[1]
    last = rc.take_with_source(gid, max_bytes=limit)
    assert last is not None
    assert (len(last[0]), k_of(last[0])) == (len(small[0]), 13)
    assert rc.take_buffer_capacity(gid) > rc.KEEP_CAPACITY
    assert rc.take_with_source(gid) is None  # drained: the buffer is shrunk back
    assert rc.take_buffer_capacity(gid) == initial
    uses("take_buffer_capacity")

    # a take that finds the guard bytes after the message info changed refuses
    state = gid._blade_take_state
    ctypes.memset(state.guard_at, 0, 1)
    from blade_ros.errors import RclCompatError

    with pytest.raises(RclCompatError, match="wrote past the rmw_message_info_t"):
        rc.take_with_source(gid)
    ctypes.memset(state.guard_at, 0xA5, 1)
    while rc.take_with_source(gid) is not None:
        pass
    rc.take_messages(typed, 100)

    # timers: due -> advanced; cancelled (rcl may still report it) -> not
    due = _wait_until(ws, ws.ready_timers)
    assert due == [timer]
    assert rc.advance_timer(timer)
    timer.cancel()
    assert not rc.advance_timer(timer)
    uses("WaitSet.ready_timers", "advance_timer")

    # guard conditions
    guard.trigger()
    assert _wait_until(ws, ws.ready_guards) == [guard]
    uses("WaitSet.ready_guards")

    # services and clients: request taken, answered, the response taken with its sequence
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(ListParameters.Request())
    assert _wait_until(ws, ws.ready_services) == [service]
    taken = rc.take_request(service)
    assert taken is not None
    request, header = taken
    assert isinstance(request, ListParameters.Request)
    assert rc.take_request(service) is None
    response = ListParameters.Response()
    response.result.names = ["answered"]
    service.send_response(response, header)
    assert _wait_until(ws, ws.ready_clients) == [client]
    answer = rc.take_response(client)
    assert answer is not None
    sequence, got = answer
    assert got.result.names == ["answered"]
    assert client.get_pending_request(sequence) is future
    assert rc.take_response(client) is None
    uses("WaitSet.ready_services", "take_request", "WaitSet.ready_clients", "take_response")

    # waitables: an incompatible (best effort) publisher is reported by the event handler
    node.create_publisher(cls, "rcl_compat_qos", QoSProfile(  # type: ignore[no-untyped-call]
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    ready_w = _wait_until(ws, ws.ready_waitables)
    for w in ready_w:
        run = w.execute(w.take_data())  # rclpy's handler: a coroutine that runs the callback
        with pytest.raises(StopIteration):
            run.send(None)
    assert events
    uses("WaitSet.ready_waitables")

    # destroyed entities: nothing to take, nothing to call
    node.destroy_subscription(raw)
    node.destroy_timer(timer)
    node.destroy_client(client)
    node.destroy_service(service)
    assert rc.take_message(raw) is None
    assert rc.take_messages(raw, 10) == []
    assert not rc.advance_timer(timer)
    assert rc.take_response(client) is None
    assert rc.take_request(service) is None
    node.destroy_subscription(gid)
    assert rc.take_with_source(gid) is None
    node.destroy_node()

    public = {n for n in rc.__all__ if callable(getattr(rc, n))}
    public |= {f"WaitSet.{n}" for n in vars(rc.WaitSet) if not n.startswith("_")}
    assert public <= exercised, f"not exercised: {sorted(public - exercised)}"


def test_the_gate_names_what_it_expected_and_what_it_found() -> None:
    from blade_ros import rcl_compat as rc

    layout = rc.installed_rmw_layout()
    found = rc.installed_rclpy_version()
    assert rc.compatibility_error(found, layout, expected_rclpy="7.1") == ""
    assert rc.compatibility_error("7.1.11", layout) == ""  # the series
    assert rc.compatibility_error("7.10.0", layout) != ""
    why = rc.compatibility_error("8.0.2", layout)
    assert "rclpy 7.1.x expected, found rclpy 8.0.2" in why
    assert "\n" not in why
    exact = rc.compatibility_error(found, layout, expected_rclpy="7.1.5")
    assert f"rclpy 7.1.5 expected (${rc.EXPECT_RCLPY_ENV}), found rclpy {found}" in exact
    humble = rc.RmwLayout("/opt/ros/humble/include/rmw/rmw/types.h", 24,
                          layout.message_info_fields, layout.gid_fields)
    why = rc.compatibility_error(found, humble)
    assert "RMW_GID_STORAGE_SIZE 16 expected, found 24 in /opt/ros/humble" in why
    assert "rclpy 7.1.x expected" not in why
    moved = rc.RmwLayout("x/types.h", 16, layout.message_info_fields[::-1], ())
    why = rc.compatibility_error(found, moved)
    assert "rmw_message_info_t {rmw_time_point_value_t source_timestamp;" in why
    assert "found {bool from_intra_process;" in why
    assert "rmw_gid_t" in why
    assert "no such struct" in why
    assert "\n" not in why


def test_tested_version_is_the_pin() -> None:
    from blade_ros import rcl_compat as rc

    pins = dict(line.split("==") for line in (REPO / "tools" / "ros-constraints.txt")
                .read_text().splitlines() if "==" in line and not line.startswith("#"))
    assert pins["ros-jazzy-rclpy"] == rc.RCLPY_TESTED
    assert rc.RCLPY_TESTED.startswith(rc.RCLPY_SERIES + ".")


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.update(extra)
    return env


@pytest.mark.multiprocess
@pytest.mark.parametrize("command", [
    pytest.param([sys.executable, "-m", "lqr_node.main"], id="node-main"),
    pytest.param([sys.executable, "-m", "blade_ros.recorder", "--ros-args", "-p",
                  "output:={out}"], id="recorder-main"),
    pytest.param([BLADE, "record", "-o", "{out}", "--duration", "1"], id="blade-record"),
    pytest.param([BLADE, "loop", "--duration", "0.1"], id="blade-loop"),
    pytest.param([BLADE, "loop", "--in-process", "--duration", "0.1"], id="blade-loop-inproc"),
])
def test_a_refused_gate_is_one_line_and_exit_2(command: list[str], tmp_path: Path) -> None:
    from blade_ros import rcl_compat as rc

    out = tmp_path / "never.mcap"
    cmd = [c.replace("{out}", str(out)) for c in command]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False,
                         env=_env(**{rc.EXPECT_RCLPY_ENV: "6.9"}))
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert f"rclpy 6.9.x expected (${rc.EXPECT_RCLPY_ENV})" in lines[0]
    assert f"found rclpy {rc.installed_rclpy_version()}" in lines[0]
    assert not out.exists()

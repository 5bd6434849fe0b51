"""The interfaces are built, and every message type goes through rclpy."""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from blade_ros import msgdefs
from blade_ros import topics as topic_table
from blade_ros.cdr import CdrError, stamp_and_step
from tests.ros.helpers import plain, sample

REPO = Path(__file__).resolve().parents[2]
MSG_DIR = REPO / "msgs_schema" / "msg"


def test_msgs_schema_is_built_into_the_venv() -> None:
    prefix = Path(sys.prefix)
    assert (prefix / "share/ament_index/resource_index/packages/msgs_schema").is_file()
    for path in MSG_DIR.glob("*.msg"):
        installed = prefix / "share/msgs_schema/msg" / path.name
        assert installed.read_text() == path.read_text(), f"{installed} is stale"


@pytest.mark.parametrize("spec", topic_table.TOPICS, ids=lambda s: s.name)
def test_each_message_type_round_trips_through_rclpy(ros_context: Any, spec: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    node = Node("roundtrip", context=ros_context)
    cls = topic_table.message_class(spec.type_name)
    got: list[Any] = []
    pub = node.create_publisher(cls, spec.name, topic_table.qos_profile(spec.qos))
    node.create_subscription(cls, spec.name, got.append, topic_table.qos_profile(spec.qos))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    sent = [sample(spec.type_name, k) for k in range(3)]
    end = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    for m in sent:
        pub.publish(m)
        ex.spin_once(timeout_sec=0.01)
    while len(got) < len(sent) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    ex.shutdown()
    node.destroy_node()
    assert [plain(m) for m in got] == [plain(m) for m in sent]


def test_topic_table_is_consistent() -> None:
    names = [s.name for s in topic_table.TOPICS]
    assert len(set(names)) == len(names)
    for spec in topic_table.TOPICS:
        # the loop topics are relative (a namespace moves them); /clock and /diagnostics are
        # absolute, as ROS tools expect
        assert spec.name in ("/clock", "/diagnostics") or not spec.name.startswith("/"), spec
        assert topic_table.by_name(spec.name.lstrip("/")) is spec
        topic_table.message_class(spec.type_name)
        assert topic_table.by_name(spec.name) is spec
        assert topic_table.by_resolved_name(topic_table.resolve(spec.name)) is spec
    with pytest.raises(KeyError, match="unknown topic 'nope'; the loop's topics are"):
        topic_table.by_name("nope")
    with pytest.raises(ValueError, match="not of the form"):
        topic_table.message_class("msgs_schema/SensorVoltages")


def test_every_array_field_has_a_documented_layout_and_unit() -> None:
    readme = (REPO / "msgs_schema" / "README.md").read_text()
    for spec in topic_table.TOPICS:
        if not spec.has_step_index:
            continue
        msg_name = spec.type_name.rsplit("/", 1)[1]
        assert f"`{msg_name}`" in readme, f"{msg_name} missing from msgs_schema/README.md"
        text = (MSG_DIR / f"{msg_name}.msg").read_text()
        fields = re.findall(r"^\s*(\w+)\[\]\s+(\w+)", text, flags=re.MULTILINE)
        assert fields, msg_name
        for _type, field in fields:
            assert field in spec.layout, f"{spec.name}.{field} has no layout in topics.py"
            assert field in spec.units or field == "nodes", f"{spec.name}.{field} has no unit"


def test_schema_text_and_type_hash_match_what_rclpy_announces(ros_context: Any) -> None:
    from rclpy.node import Node

    node = Node("hashes", context=ros_context)
    for spec in topic_table.TOPICS:
        node.create_publisher(topic_table.message_class(spec.type_name), spec.name,
                              topic_table.qos_profile(spec.qos))
    for spec in topic_table.TOPICS:
        infos = node.get_publishers_info_by_topic(topic_table.resolve(spec.name))
        assert infos, spec.name
        assert str(infos[0].topic_type_hash) == msgdefs.type_hash(spec.type_name)
        text = msgdefs.full_definition(spec.type_name)
        if spec.has_step_index:
            assert "\nMSG: std_msgs/Header\n" in text
            assert "\nMSG: builtin_interfaces/Time\n" in text
    assert "\nMSG: diagnostic_msgs/DiagnosticStatus\n" in msgdefs.full_definition(
        "diagnostic_msgs/msg/DiagnosticArray")
    node.destroy_node()


@pytest.mark.parametrize("spec", [s for s in topic_table.TOPICS if s.has_step_index],
                         ids=lambda s: s.name)
def test_step_index_is_read_from_raw_cdr(spec: Any) -> None:
    from rclpy.serialization import serialize_message

    for k in (0, 1, 7, 2**40 + 3):
        m = sample(spec.type_name, k % 1000)
        m.k = k
        stamp, got_k = stamp_and_step(serialize_message(m))
        assert got_k == k
        assert stamp == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    with pytest.raises(CdrError, match="too short"):
        stamp_and_step(b"\x00\x01\x00\x00")
    with pytest.raises(CdrError, match="unsupported CDR encapsulation"):
        stamp_and_step(b"\x00\x09" + bytes(30))


def test_readme_topic_table_is_generated_from_topics_py() -> None:
    readme = (REPO / "msgs_schema" / "README.md").read_text()
    start = readme.index("<!-- topics-table:start -->\n") + len("<!-- topics-table:start -->\n")
    end = readme.index("<!-- topics-table:end -->")
    assert readme[start:end].strip() == topic_table.markdown_table().strip(), (
        "regenerate the table: python -m blade_ros.topics"
    )

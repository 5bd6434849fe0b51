"""Test helpers: sample messages of every type, field comparison, recorder processes."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from blade_ros import topics as topic_table
from tests.commands import BLADE


def sample(type_name: str, k: int) -> Any:
    """A message of ``type_name`` whose every field depends on ``k`` (and k's parity)."""
    cls = topic_table.message_class(type_name)
    m = cls()
    if hasattr(m, "header"):
        m.header.stamp.sec = 1000 + k
        m.header.stamp.nanosec = 1000 * k + 7
        m.header.frame_id = "b" * (k % 5)
    if hasattr(m, "k"):
        m.k = k
    if hasattr(m, "design"):
        # length + NUL a multiple of 4: rclpy leaves the trailing CDR padding uninitialised
        # and the transport zeroes it, so byte comparisons need messages without one
        m.design = "d" * (3 + 4 * (k % 2))
    name = type_name.rsplit("/", 1)[1]
    if name == "SensorVoltages":
        m.us = [0.25 * k + i for i in range(8)]
        m.applied_k = k - 1
        m.applied_ua_dot = [0.5 * k - i for i in range(24)]
    elif name == "Disturbance":
        m.n_elements = 3
        m.w = [float(k * 100 + i) for i in range(18)]
    elif name == "ActuatorCommand":
        m.ua_dot = [-1.5 * k + i for i in range(24)]
        m.ua = [min(1500.0, 10.0 * k + i) for i in range(24)]
    elif name == "ModalEstimate":
        m.x_hat = [1e-3 * (k + i) for i in range(12)]
        m.innovation_norm = 0.5 + k
        m.covariance_trace = 2.0 / (k + 1)
    elif name == "PlantState":
        m.nodes = [1, 5, 11]
        m.f = [float(k + i) for i in range(9)]
        m.m = [float(-k - i) for i in range(9)]
        m.v = [0.1 * (k + i) for i in range(9)]
        m.omega = [0.01 * (k + i) for i in range(9)]
    elif name == "DiagnosticArray":
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        m.status = [
            DiagnosticStatus(level=bytes([k % 3]), name=f"node{k}", message="ok",
                             hardware_id="hw", values=[KeyValue(key="k", value=str(k))])
        ]
    elif name == "OperatorRequest":
        m.request = "rearm" + "x" * (k % 3)
        m.node = "lqr"
        m.auth = "a" * (1 + k % 4)
    elif name == "Clock":
        m.clock.sec = k
        m.clock.nanosec = 1_000_000 * (k % 1000)
    else:  # pragma: no cover - a new table entry needs a sample here
        msg = f"no sample for {type_name}"
        raise AssertionError(msg)
    return m


def _message_fields(value: Any) -> list[str] | None:
    """Field names of an rclpy, rosbags or mcap_ros2 message; None for a non-message."""
    if hasattr(value, "get_fields_and_field_types"):
        return list(value.get_fields_and_field_types())
    if hasattr(value, "__dataclass_fields__"):  # rosbags: constants are upper-case fields
        return [f for f in value.__dataclass_fields__ if f != "__msgtype__" and not f.isupper()]
    if hasattr(value, "__slots__") and not isinstance(value, (bytes, str)):  # mcap_ros2
        return [f for f in value.__slots__ if not f.startswith("_") and not f.isupper()]
    return None


def plain(value: Any) -> Any:
    """A ROS / rosbags / mcap_ros2 message as nested dicts and lists (for comparisons)."""
    fields = _message_fields(value)
    if fields is not None:
        return {f: plain(getattr(value, f)) for f in fields}
    if isinstance(value, (bytes, bytearray)):
        # rclpy gives a ROS `byte` field as bytes of length 1; the readers give an int.
        return value[0] if len(value) == 1 else list(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [plain(v) for v in value]
    return value


def mcap_ros2_decoder(type_name: str, definition: str) -> Callable[[bytes], Any]:
    """mcap_ros2's decoder of ``type_name`` from its ``ros2msg`` definition (the public
    ``DecoderFactory``): the reference the project's own CDR code is checked against."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=definition.encode())
    decoder = DecoderFactory().decoder_for("cdr", schema)
    assert decoder is not None
    return decoder


def wait_until(pred: Callable[[], bool], timeout: float, what: str, step: float = 0.02) -> None:
    """Poll ``pred`` until it holds or fail with ``what``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(step)
    msg = f"timed out after {timeout} s waiting for {what}"
    raise AssertionError(msg)


def start_recorder(output: Path, *extra: str, topics: Sequence[str] | None = None,
                   node_parameters: bool = False, ros_args: Sequence[str] = ()
                   ) -> subprocess.Popen[str]:
    """Start ``blade record -o output`` as a child process (``ros_args`` last, after
    ``--ros-args``), without the session's loop key in its environment: it records the
    plain messages these tests publish, unauthenticated (``--key`` in ``extra`` checks them)."""
    from blade_node_base.auth import KEY_ENV

    cmd = [BLADE, "record", "-o", str(output), *extra]
    if not node_parameters:
        cmd.append("--no-node-parameters")
    if topics:
        cmd += ["--topics", *topics]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    env = {k: v for k, v in os.environ.items() if k != KEY_ENV}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 20.0
         ) -> tuple[int, str]:
    """Send ``sig`` to ``proc``, wait, and return (exit code, stderr)."""
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        msg = f"process did not exit within {timeout} s after signal {sig}: {err}"
        raise AssertionError(msg) from None
    return proc.returncode, err


class Publishers:
    """In-process publishers of the loop topics (one rclpy node)."""

    def __init__(self, context: Any, specs: Sequence[topic_table.TopicSpec]) -> None:
        from rclpy.node import Node

        self.node = Node("test_publisher", context=context)
        self.specs = list(specs)
        self.pubs = {
            s.name: self.node.create_publisher(
                topic_table.message_class(s.type_name), s.name, topic_table.qos_profile(s.qos)
            )
            for s in self.specs
        }

    def wait_for_subscribers(self, timeout: float = 15.0) -> None:
        """Block until every publisher is matched with a subscriber."""
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()),
                   timeout, "the recorder's subscriptions")
        # Discovery is asymmetric: the reader may match this writer a little later, and
        # volatile samples published before that are never delivered to it.
        time.sleep(0.5)

    def publish(self, name: str, msg: Any) -> None:
        """Publish on the topic with table name ``name``."""
        self.pubs[name].publish(msg)

    def wait_acked(self, timeout: float = 5.0) -> None:
        """Wait until reliable subscribers acknowledged everything."""
        from rclpy.duration import Duration

        for p in self.pubs.values():
            p.wait_for_all_acked(Duration(seconds=timeout))

    def close(self) -> None:
        """Destroy the node."""
        self.node.destroy_node()

"""Replay a recording: publish its messages back with their original timing (scaled).

``blade replay FILE.mcap [--rate R | --fast] [--topics ...] [--remap FROM:=TO] [--clock]``, or
``ros2 run blade_recorder replay FILE.mcap ...`` (same options; entry point
`blade_ros.cli.replay_main`).

- Messages are published raw (the recorded CDR bytes) in receive-time (log time) order; the
  selected messages are read into memory before the first publish. Message i is due at
  ``t0 + (log_time_i - log_time_0) / rate`` on the steady clock; the replayer sleeps and then
  spins for the last fraction of a millisecond, and it measures each publish's lateness
  (reported as median / p99 / max).
- ``--fast`` publishes as fast as possible (no timing).
- ``--clock`` publishes ``/clock`` (rosgraph_msgs/Clock) with the recording's receive time line
  before each message, so nodes with ``use_sim_time:=true`` follow the replay; a recorded
  ``/clock`` topic is then not replayed.
- QoS: the topic table's profile for the loop topics, else the recorded offered profile.
"""

from __future__ import annotations

import gc
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blade_ros import topics as topic_table
from blade_ros.bag_reader import RecordedTopic, Recording
from blade_ros.errors import ReplayError

__all__ = ["ReplayStats", "parse_remaps", "replay"]

_SPIN_NS = 400_000  # busy-wait the last 0.4 ms before a message is due


@dataclass
class ReplayStats:
    """What a replay did.

    Attributes:
        published: Messages published per (output) topic.
        lateness_ns: Publish time minus due time of each timed message (ns).
        duration_s: Wall time from the first to the last publish.
    """

    published: dict[str, int] = field(default_factory=dict)
    lateness_ns: list[int] = field(default_factory=list)
    duration_s: float = 0.0

    def summary(self) -> str:
        """One line: count, and median / p99 / max lateness in ms."""
        total = sum(self.published.values())
        if not self.lateness_ns:
            return f"published {total} messages in {self.duration_s:.3f} s"
        lat = sorted(self.lateness_ns)
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        return (
            f"published {total} messages in {self.duration_s:.3f} s; timing error vs schedule: "
            f"median {statistics.median(lat) / 1e6:.3f} ms, p99 {p99 / 1e6:.3f} ms, "
            f"max {lat[-1] / 1e6:.3f} ms"
        )


def parse_remaps(entries: Sequence[str]) -> dict[str, str]:
    """Parse ``FROM:=TO`` remap entries into absolute topic names.

    Raises:
        ReplayError: An entry is not ``FROM:=TO``.
    """
    out: dict[str, str] = {}
    for entry in entries:
        src, sep, dst = entry.partition(":=")
        if not sep or not src or not dst:
            msg = f"remap {entry!r} is not FROM:=TO"
            raise ReplayError(msg)
        out[topic_table.resolve(src)] = topic_table.resolve(dst)
    return out


def _select(rec: Recording, wanted: Sequence[str] | None) -> dict[str, RecordedTopic]:
    available = rec.topics()
    if not wanted:
        return available
    chosen: dict[str, RecordedTopic] = {}
    for name in wanted:
        full = topic_table.resolve(name)
        if full not in available:
            msg = (f"topic {name!r} is not in {rec.path}; it has: "
                   f"{', '.join(sorted(available)) or 'no topics'}")
            raise ReplayError(msg)
        chosen[full] = available[full]
    return chosen


def _qos_for(topic: RecordedTopic) -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    spec = topic_table.by_resolved_name(topic.topic)
    if spec is not None:
        return topic_table.qos_profile(spec.qos)
    offered = topic.qos_profiles[0] if topic.qos_profiles else {}
    return QoSProfile(  # type: ignore[no-untyped-call]
        depth=10,
        reliability=(ReliabilityPolicy.BEST_EFFORT
                     if offered.get("reliability") == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL
                    if offered.get("durability") == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


def replay(
    path: str | Path,
    *,
    rate: float = 1.0,
    fast: bool = False,
    topics: Sequence[str] | None = None,
    remap: dict[str, str] | None = None,
    clock: bool = False,
    delay: float = 0.5,
    wait_subscribers: float = 0.0,
    ros_args: Sequence[str] = (),
) -> ReplayStats:
    """Publish a recording back.

    Args:
        path: The recording.
        rate: Time scale (2.0 = twice as fast); must be positive.
        fast: Ignore timing and publish as fast as possible.
        topics: Topics to replay (default all).
        remap: Output topic names, absolute ``{recorded: published}``.
        clock: Publish ``/clock`` from the recording's time line.
        delay: Seconds to wait after creating the publishers (discovery).
        wait_subscribers: Wait up to this many seconds until every publisher has a subscriber.
        ros_args: Extra ROS arguments (``--ros-args ...``) for the replay node.

    Returns:
        What was published and how late.

    Raises:
        ReplayError: Bad rate, unknown topic, or a recorded type that is not installed.
        McapReadError: An unreadable or damaged recording (names the file).
    """
    from rclpy.duration import Duration
    from rclpy.node import Node

    from blade_ros.session import ros_session

    if not rate > 0:
        msg = f"rate must be positive, got {rate}"
        raise ReplayError(msg)
    rec = Recording(path, quiet=True)  # an incomplete file is reported below, once
    selected = _select(rec, topics)
    remap = remap or {}
    if clock:
        selected.pop(topic_table.CLOCK.name, None)
    # Read everything first: decompressing a chunk mid-replay would delay its messages. The
    # schedule is the receive time line; file order can differ slightly across topics.
    messages = sorted(rec.messages(list(selected)), key=lambda m: m.log_time)
    stats = ReplayStats()
    with ros_session(["blade_replay", *ros_args]) as (context, stop):
        node = Node("blade_replay", context=context)
        pubs: dict[str, Any] = {}
        for name, topic in selected.items():
            out_name = remap.get(name, name)
            try:
                msg_type = topic_table.message_class(topic.type_name)
            except (ValueError, ImportError) as exc:
                msg = f"{rec.path}: topic {name}: {exc}"
                raise ReplayError(msg) from None
            pubs[name] = node.create_publisher(msg_type, out_name, _qos_for(topic))
            stats.published[out_name] = 0
        clock_pub: Any = None
        clock_msg: Any = None
        if clock:
            clock_type = topic_table.message_class(topic_table.CLOCK.type_name)
            clock_pub = node.create_publisher(
                clock_type, remap.get(topic_table.CLOCK.name, topic_table.CLOCK.name),
                topic_table.qos_profile(topic_table.CLOCK.qos),
            )
            clock_msg = clock_type()
        if wait_subscribers > 0:
            end = time.monotonic() + wait_subscribers
            while (time.monotonic() < end and not stop["signal"]
                   and not all(p.get_subscription_count() for p in pubs.values())):
                time.sleep(0.01)
        if delay > 0:
            time.sleep(delay)
        names = {name: remap.get(name, name) for name in pubs}
        t0_bag = messages[0].log_time if messages else 0
        gc_was_enabled = gc.isenabled()
        gc.disable()  # a collection over the preloaded messages would delay a publish
        t0 = last = time.monotonic_ns()
        try:
            for m in messages:
                if stop["signal"]:
                    break
                due = t0 + int((m.log_time - t0_bag) / rate)
                if not fast:
                    now = time.monotonic_ns()
                    if due - now > _SPIN_NS:
                        time.sleep((due - now - _SPIN_NS) / 1e9)
                    while time.monotonic_ns() < due:
                        pass
                if clock_pub is not None:
                    clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(
                        m.log_time, 1_000_000_000)
                    clock_pub.publish(clock_msg)
                pubs[m.topic].publish(m.data)
                last = time.monotonic_ns()
                if not fast:
                    stats.lateness_ns.append(last - due)
                stats.published[names[m.topic]] += 1
        finally:
            if gc_was_enabled:
                gc.enable()
        stats.duration_s = (last - t0) / 1e9
        if rec.truncation and not rec.complete:
            print(f"blade replay: {rec.recover_hint}; replayed its readable part",
                  file=sys.stderr)
        # Let reliable writers deliver what is still queued before the node goes away.
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not all(
            p.wait_for_all_acked(Duration(seconds=0.1)) for p in pubs.values()
        ):
            pass
        node.destroy_node()  # type: ignore[no-untyped-call]
    return stats


"""Where the recorder's messages go per topic: a subscription's sink (`TopicSink`: the bytes
taken from DDS, with their receive info) and a local sink (`LocalSink`: the bytes the node
hosting the recorder hands it without a DDS delivery); both count steps and write through the
recorder (`blade_ros.recorder.Recorder.write`, which stops the recording on a write error
instead of raising) at the recording's clock (:mod:`blade_ros.record_clock`).

A subscription's messages pass the recorder's `Admission` first when it has one (the
authenticating recorder, `blade_node_base.recording`): it says which to write and which to
reject; the local sinks' messages are the host's own and need no check.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from blade_ros import topics as topic_table
from blade_ros.cdr import CdrError, leading_stamp, stamp_and_step
from blade_ros.errors import RecorderError
from blade_ros.executor import DRAIN_LIMIT

if TYPE_CHECKING:
    from rclpy.node import Node

    from blade_ros.bag_folder import ChannelStats
    from blade_ros.bag_writer import BagWriter
    from blade_ros.counters import TopicCounter
    from blade_ros.recorder import Recorder

__all__ = ["Admission", "AdmissionFactory", "Decision", "LocalSink", "RejectedBag", "TopicSink"]

#: What to do with one received message: (table topic, data, info, reason) — reason "" to
#: record it, else why it is rejected.
Decision = tuple[str, bytes, Mapping[str, Any], str]


class Admission(Protocol):
    """Which received messages a recorder writes (implemented by
    `blade_node_base.recording.RecordAdmission`: tags, the run, pinned writers)."""

    def admit(self, topic: str, data: bytes, info: Mapping[str, Any]) -> list[Decision]:
        """What to do with the message ``data`` of table topic ``topic`` just received (its
        ``info`` has the ``publisher_gid``), and with any held message it decides: usually
        the one decision, none while it is held, more when it releases held ones."""

    def close(self) -> list[Decision]:
        """The end of the recording: what becomes of the messages still held."""

    def counters(self) -> dict[str, Any]:
        """Rejections per reason (``rejected``), pinned and banned writers, the run."""

    def hostile(self) -> dict[str, int]:
        """The rejections that mean someone else feeds the loop topics, per reason."""


#: Makes a recorder's `Admission`: ``(node, parameters, subscribed topic specs)`` -> the
#: admission, or None when the recorder has no key (it records everything, unauthenticated).
AdmissionFactory = Callable[["Node", Mapping[str, Any], Sequence[topic_table.TopicSpec]],
                            Admission | None]


class TopicSink:
    """Writes one topic's messages; the subscription callback of the recorder.

    The executor hands over one message per wake-up, and a wake-up (rebuilding rclpy's wait
    set) costs far more than writing a message; so after the message it was given, the
    callback also takes whatever else is already queued on its subscription (up to
    `blade_ros.executor.DRAIN_LIMIT`, as the executor, so the other topics and timers keep
    their turn). In wall-clock mode it
    takes the other topics' queues too and writes the whole batch in the order the
    middleware received it: taken topic by topic, a message received before the newest one
    of another topic would be written after it, and the `WallClock` would raise its log time
    by up to a batch period.
    """

    stats: ChannelStats  # set by _register() at the first message
    counter: TopicCounter
    sub: Any  # the rclpy subscription, set right after it is created

    def __init__(self, rec: Recorder, spec: topic_table.TopicSpec) -> None:
        self.rec = rec
        self.spec = spec
        self.step_index = spec.has_step_index
        self.registered = False

    def _register(self) -> bool:
        rec = self.rec
        topic = self.sub.topic_name
        stats = rec.add_topic(topic, self.spec.type_name, rec._offered_qos(topic, self.spec))
        if stats is None:
            return False
        self.stats = stats
        self.counter = rec.counters[topic]
        self.registered = True
        return True

    def write(self, data: bytes, info: Mapping[str, Any]) -> None:
        """Record one message received on the subscription, or reject it (`Admission`)."""
        rec = self.rec
        if rec.admission is None:
            self.record(data, info)
            return
        for name, d, i, reason in rec.admission.admit(self.spec.name, data, info):
            sink = rec.sink_of.get(name, self)
            if reason:
                rec.reject(sink.spec, d, i, reason)
            else:
                sink.record(d, i)

    def record(self, data: bytes, info: Mapping[str, Any]) -> None:
        """Count and write one message (nothing once the recording stopped)."""
        rec = self.rec
        if rec.stopped or (not self.registered and not self._register()):
            rec.unrecorded += 1
            return
        counter = self.counter
        stamp: int | None = None
        if self.step_index:
            try:
                stamp, k = stamp_and_step(data)
            except CdrError:
                counter.undecodable += 1
            else:
                counter.step(k)
        elif rec.sim_clock is not None:
            try:
                stamp = leading_stamp(data)
            except CdrError:
                counter.undecodable += 1
        if rec.sim_clock is not None:
            log_time = rec.sim_clock.receive(self.spec.name, stamp)
            publish_time = stamp if stamp is not None else log_time
        else:
            log_time = rec.wall_clock.receive(info.get("received_timestamp") or time.time_ns())
            publish_time = info.get("source_timestamp") or stamp or log_time
        if rec.write(self.stats, data, log_time, publish_time):
            counter.received += 1

    def take(self) -> list[tuple[bytes, dict[str, Any]]]:
        """What is queued on the subscription now (up to `DRAIN_LIMIT` messages; with the
        publisher's GID when the recorder checks its writers)."""
        if self.rec.admission is None:
            return self.rec.take_messages(self.sub, DRAIN_LIMIT)
        from blade_ros.rcl_compat import take_with_source

        out = []
        for _ in range(DRAIN_LIMIT):
            taken = take_with_source(self.sub)
            if taken is None:
                break
            out.append(taken)
        return out

    def callback(self, data: bytes, info: dict[str, Any]) -> None:
        """Subscription callback: write the message and what is queued (class docstring)."""
        if self.rec.stopped:  # nothing is recorded any more: drop what is queued
            self.rec.unrecorded += 1 + len(self.take())
            return
        if self.rec.sim_clock is not None:  # lockstep: log times from the plant's stamps
            self.write(data, info)
            for d, i in self.take():
                self.write(d, i)
            return
        batch = [(self, data, info)] + [(self, d, i) for d, i in self.take()]
        for sink in self.rec.sinks:
            if sink is not self:
                batch += [(sink, d, i) for d, i in sink.take()]
        batch.sort(key=lambda m: m[2].get("received_timestamp") or 0)  # stable: take order
        for sink, d, i in batch:
            sink.write(d, i)



class LocalSink:
    """A topic the hosting process writes itself (see `Recorder.local_sink`)."""

    def __init__(self, rec: Recorder, spec: topic_table.TopicSpec, topic: str) -> None:
        self.rec, self.spec, self.topic = rec, spec, topic
        self.stats: ChannelStats | None = None
        self.counter = rec.counters[topic]

    def write(self, data: bytes, log_time: int, publish_time: int, k: int | None) -> None:
        """Write one serialized message (``k``: its step index, counted; None: none). Never
        raises: a write error stops the recording (`blade_ros.recorder.Recorder.stop`), and
        the host's loop runs on."""
        rec = self.rec
        if k is not None:
            self.counter.step(k)
        if rec.stopped:
            rec.unrecorded += 1
            return
        if self.stats is None:
            qos = [topic_table.qos_settings(topic_table.loop_qos_kind(self.spec, rec.mode))]
            self.stats = rec.add_topic(self.topic, self.spec.type_name, qos)
            if self.stats is None:
                rec.unrecorded += 1
                return
        if rec.sim_clock is not None:
            log_time = rec.sim_clock.receive(self.spec.name, publish_time)
        else:
            log_time = rec.wall_clock.receive(log_time)
        if rec.write(self.stats, data, log_time, publish_time):
            self.counter.received += 1


class RejectedBag:
    """The rejected messages kept apart (the recorder's ``rejected_output``): a bag of their
    own, their topics' names, the admission's counters in its ``blade_rejected`` record. A
    write error ends only this file (said once; the rejections are still counted)."""

    def __init__(self, node: Node, writer: BagWriter) -> None:
        self.node, self.writer = node, writer
        self.stats: dict[str, ChannelStats] = {}
        self.written = 0
        self.error: str | None = None

    def write(self, spec: topic_table.TopicSpec, data: bytes, info: Mapping[str, Any]) -> None:
        """Keep one rejected message (logged at its receive time)."""
        if self.error is not None:
            return
        log_time = int(info.get("received_timestamp") or time.time_ns())
        try:
            stats = self.stats.get(spec.name)
            if stats is None:
                topic = topic_table.resolve(spec.name, self.node.get_namespace())
                stats = self.writer.add_topic(topic, spec.type_name,
                                              [topic_table.qos_settings(spec.qos)])
                self.stats[spec.name] = stats
            self.writer.write(stats, data, log_time, int(info.get("source_timestamp")
                                                         or log_time))
            self.written += 1
        except (RecorderError, FileNotFoundError) as exc:
            self.error = str(exc)
            self.node.get_logger().error(  # type: ignore[no-untyped-call]
                f"rejected_output: {exc}; further rejected messages are counted only")

    def close(self, counters: Mapping[str, Any]) -> None:
        """Store ``counters`` (the admission's) and finalize the file."""
        self.writer.finishing()
        try:
            self.writer.add_metadata("blade_rejected", {"counters": json.dumps(counters),
                                                        "messages": str(self.written)})
            self.writer.close()
        except RecorderError as exc:
            self.error = self.error or str(exc)

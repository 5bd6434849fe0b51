"""Where the recorder's messages go per topic: a subscription's sink (`TopicSink`: the bytes
taken from DDS, with their receive info) and a local sink (`LocalSink`: the bytes the node
hosting the recorder hands it without a DDS delivery); both count steps and write through the
recorder's writer at the recording's clock (:mod:`blade_ros.record_clock`)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from blade_ros import topics as topic_table
from blade_ros.cdr import CdrError, leading_stamp, stamp_and_step
from blade_ros.executor import DRAIN_LIMIT

if TYPE_CHECKING:
    from blade_ros.bag_folder import ChannelStats
    from blade_ros.counters import TopicCounter
    from blade_ros.recorder import Recorder

__all__ = ["LocalSink", "TopicSink"]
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

    def _register(self) -> None:
        rec = self.rec
        topic = self.sub.topic_name
        self.stats = rec.writer.add_topic(topic, self.spec.type_name,
                                          rec._offered_qos(topic, self.spec))
        self.counter = rec.counters[topic]
        self.registered = True

    def write(self, data: bytes, info: dict[str, Any]) -> None:
        """Count and write one message."""
        counter = self.counter
        rec = self.rec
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
        rec.writer.write(self.stats, data, log_time, publish_time)
        counter.received += 1

    def take(self) -> list[tuple[bytes, dict[str, Any]]]:
        """What is queued on the subscription now (up to `DRAIN_LIMIT` messages)."""
        return self.rec.take_messages(self.sub, DRAIN_LIMIT)

    def callback(self, data: bytes, info: dict[str, Any]) -> None:
        """Subscription callback: write the message and what is queued (class docstring)."""
        if not self.registered:
            self._register()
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
            if not sink.registered:
                sink._register()
            sink.write(d, i)



class LocalSink:
    """A topic the hosting process writes itself (see `Recorder.local_sink`)."""

    def __init__(self, rec: Recorder, spec: topic_table.TopicSpec, topic: str) -> None:
        self.rec, self.spec, self.topic = rec, spec, topic
        self.stats: ChannelStats | None = None
        self.counter = rec.counters[topic]

    def write(self, data: bytes, log_time: int, publish_time: int, k: int | None) -> None:
        """Write one serialized message (``k``: its step index, counted; None: none)."""
        if self.stats is None:
            qos = [topic_table.qos_settings(topic_table.loop_qos_kind(self.spec, self.rec.mode))]
            self.stats = self.rec.writer.add_topic(self.topic, self.spec.type_name, qos)
        if k is not None:
            self.counter.step(k)
        if self.rec.sim_clock is not None:
            log_time = self.rec.sim_clock.receive(self.spec.name, publish_time)
        else:
            log_time = self.rec.wall_clock.receive(log_time)
        self.rec.writer.write(self.stats, data, log_time, publish_time)
        self.counter.received += 1

"""Recorder node: raw (serialized CDR) subscriptions to the loop topics -> rosbag2-layout MCAP.

Run it as ``blade record -o FILE.mcap [--topics ...]``, ``ros2 run blade_recorder record
[options] [--ros-args ...]`` (the options of ``blade record``), or as a plain ROS process
``python -m blade_ros.recorder --ros-args -p output:=FILE.mcap [--params-file FILE]`` (node
``blade_recorder``: a parameters file configures it in its ``blade_recorder:`` section). Every
option is a ROS parameter, see `PARAMETERS`. Exit codes: 0 the file is finalized,
`EXIT_ERROR` (1) recording or finalizing failed, `EXIT_USAGE` (2) bad configuration (no
output, unknown topic, unwritable path, stray arguments).

Inside another process (``blade loop --in-process``, or composed into the plant node's
process with its ``record_output`` parameter): `create_recorder` gives a `Recorder` whose
``node`` goes on that process's executor; after the run, `Recorder.finish` (drain, then
finalize). The topics in ``local_topics`` are not subscribed: the host hands their serialized
messages to `Recorder.local_sink` sinks (no DDS delivery; the plant's own topics and the
commands it received). ``background_writer`` moves the writes to a thread; measured, that is
slower (the GIL hand-over per message costs more than the write itself), so it is off.

- Every message is written as received (no decoding). One clock per recording: in lockstep
  sim time — log time = the plant's sim time when the message arrived (`SimClock`), publish
  time = its header stamp, diagnostics stamped in sim time, as every lockstep node runs under
  ``use_sim_time``; in realtime wall time — log time = receive time (rmw reception timestamp,
  raised to the newest one logged when the recorder writes it after a later one: `WallClock`),
  publish time = send time (rmw source timestamp; the header stamp if the RMW gives none).
  Either way log times never decrease in the file, so no two chunks overlap.
- Counters: per topic the messages received and, from the step index ``k`` every msgs_schema
  message carries, the number of missing steps (gaps) and of repeated / out-of-order steps
  (`blade_ros.counters.TopicCounter`). They are published on ``diagnostics`` every
  ``diagnostics_period`` and stored in the file's ``blade_recorder`` metadata record at the end.
- Self-describing file: a ``blade_run`` metadata record (software version, git commit, command
  line, recorder parameters, user ``metadata`` entries, attachment hashes) and the
  ``attachments`` (e.g. the blade file) are written at start; the parameters of the other
  nodes in the graph are written at the end (``node_parameters`` records).
- SIGINT / SIGTERM: the file is finalized (summary, statistics, ``rosbag2`` record) and valid.
- SIGKILL (or a segfault): **a SIGKILL loses at most the last flush_period of messages**
  (default `DEFAULT_FLUSH_PERIOD`, 0.25 s: 250 steps of a 1 kHz loop), plus those still on
  their way to the recorder (not yet taken from DDS: a few ms, see ``batch_period``) and the
  flush timer's lateness (one executor turn). Every ``flush_period`` seconds the open chunk is
  closed, written and the Python file object flushed to the OS (`blade_ros.bag_writer.BagWriter.
  flush`; a chunk also closes at ``chunk_size`` bytes); the page cache outlives the killed
  process, so no fsync is needed for this bound (fsync would only guard against a kernel crash
  or power loss). bench/bench_recorder_flush.py measures the cost of the period: 0.1 s against
  1.0 s, within 3 % in throughput and 0.3 % in file size. The period is not shorter because
  every chunk costs memory until the file is closed: the mcap writer keeps one chunk index
  per chunk for the summary, ~0.78 kB each with the loop's topics (``python
  bench/bench_recorder_flush.py --memory 600 --periods 1.0 0.25 0.1``: RSS growth over 10
  minutes 1.7 MB at 1 s, 1.8 MB at 0.25 s, 4.6 MB at 0.1 s), and a recorder must stay flat
  over long runs.
  Such a file has every completed chunk but no summary or footer: `blade_ros.bag_reader`
  reads it (and names the fix), indexed readers (rosbags, mcap_ros2, ``mcap info``) refuse it
  ("File end magic is invalid") until ``blade record --recover FILE`` rewrites it as a
  complete file.
- **A write error (a full disk) stops the recording, never its host.** The writer keeps the
  space its end needs reserved (`blade_ros.bag_writer`); on a write the disk refuses, the
  recorder stops recording (`Recorder.stop`: the error and the plant's step are kept, ERROR
  on ``diagnostics``, one line in the log), finalizes the file with everything written before
  the error (complete: readable without ``--recover``) and writes its summary
  (``summary_file``). Nothing is raised into the executor it shares: a composed recorder's
  plant steps on. The process exits `EXIT_STOPPED` (3).
- **Whose messages are recorded.** With the run's key (``auth_key_file``) and an `Admission`
  (`blade_node_base.recording`: ``blade record``, ``python -m blade_node_base.recording``,
  the recorder ``blade loop`` starts), every message received on a loop topic is checked as
  the nodes check it — its tag for the writer it came from, the run, the pinned writer of the
  topic — and only those that pass are recorded; the rejected ones are counted per reason
  (``summary_file``, ``diagnostics``, the ``blade_recorder`` record) and, with
  ``rejected_output``, kept in a bag of their own. Without a key every message is recorded,
  a forger's too: the recorder warns and the ``blade_run`` record says
  ``recorder.authentication: unauthenticated``.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from blade_ros import topics as topic_table
from blade_ros.bag_folder import ChannelStats
from blade_ros.bag_writer import BagWriter
from blade_ros.counters import TopicCounter
from blade_ros.errors import RclCompatError, RecorderError
from blade_ros.params import declare
from blade_ros.record_clock import SimClock, WallClock
from blade_ros.record_meta import (
    media_type,
    offered_qos,
    snapshot_node_parameters,
    software_info,
)
from blade_ros.record_params import (
    DEFAULT_FLUSH_PERIOD,
    NODE_NAME,
    PARAMETERS,
    check_parameters,
)
from blade_ros.record_sinks import (
    Admission,
    AdmissionFactory,
    LocalSink,
    RejectedBag,
    TopicSink,
)

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

__all__ = [
    "DEFAULT_FLUSH_PERIOD",
    "EXIT_ERROR",
    "EXIT_STOPPED",
    "EXIT_USAGE",
    "NODE_NAME",
    "PARAMETERS",
    "Recorder",
    "create_recorder",
    "main",
    "run_recorder",
    "software_info",
]

EXIT_ERROR = 1
EXIT_USAGE = 2
#: The recording stopped on a write error (a full disk); its file is complete up to there.
EXIT_STOPPED = 3
class Recorder:
    """The recorder around its rclpy node: subscriptions, output file, timers, counters.

    Args:
        node: The node to record with; the recorder declares `PARAMETERS` on it (their
            values: the node's parameter overrides and ROS arguments).
        admission: Makes the recorder's `blade_ros.record_sinks.Admission` from its
            parameters (``auth_key_file``, ``run_nonce``): the checks of the messages it
            subscribes to (None: every message is recorded; a key is then refused).

    Attributes:
        node: The rclpy node (add it to an executor and spin that).
        params: The parameter values in use.
        writer: The output file.
        admission: The checks of subscribed messages (None: unauthenticated).
        error: Why the recording stopped early (`stop`), None while it records.

    Raises:
        RecorderError: A bad configuration (no output, unknown topic, bad metadata entry,
            missing attachment, a key without an admission) or an output file that cannot be
            created.
        ValueError: A bad compression or chunk size.
        ImportError: A topic's message package is not installed.
        blade_ros.errors.RclCompatError: `blade_ros.rcl_compat`'s version gate refused
            (before the output file is created).
    """

    def __init__(self, node: Node, admission: AdmissionFactory | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]

        from blade_ros.rcl_compat import take_messages

        self.node = node
        self.take_messages = take_messages
        self.params = declare(node, PARAMETERS)
        cfg = check_parameters(self.params)
        output, self.specs, local = cfg.output, cfg.specs, cfg.local
        self.user_meta, self.attachments, self.mode = cfg.user_meta, cfg.attachments, cfg.mode
        flush_period = cfg.flush_period
        #: One clock per recording: sim time (`SimClock`; ``clock`` auto in lockstep), else
        #: None (wall time: the middleware's receive timestamps).
        self.sim_clock = SimClock([s.name for s in self.specs]) if cfg.sim_time else None
        self.wall_clock = WallClock()
        subscribed = [s for s in self.specs if s.name not in local]
        self.admission: Admission | None = None
        if admission is not None:
            self.admission = admission(node, self.params, subscribed)
        elif str(self.params["auth_key_file"]) and bool(self.params["authenticate"]):
            msg = ("parameter auth_key_file: this entry point does not check tags; record "
                   "with `blade record --key KEY` or python -m blade_node_base.recording")
            raise RecorderError(msg)
        if self.admission is None and subscribed:
            node.get_logger().warning(  # type: ignore[no-untyped-call]
                "no loop key (auth_key_file): every message on the loop topics is recorded "
                "unauthenticated, a forger's too (blade record --key KEY records only the "
                "run's authentic writers)")
        #: where rejected messages are kept (``rejected_output``; None: counted only)
        self.rejected: RejectedBag | None = None
        self.writer = BagWriter(
            Path(output),
            compression=str(self.params["compression"]),
            chunk_size=int(self.params["chunk_size"]),
            overwrite=bool(self.params["overwrite"]),
            library="blade_ros.recorder",
            background=bool(self.params["background_writer"]),
            reserve_extra=4096 + 512 * len(self.specs),  # the blade_recorder record
        )
        if rejected := str(self.params["rejected_output"]):
            try:
                self.rejected = RejectedBag(node, BagWriter(
                    Path(rejected), compression=str(self.params["compression"]),
                    overwrite=bool(self.params["overwrite"]), library="blade_ros.recorder"))
            except RecorderError:
                self.writer.close()
                raise
        self.counters: dict[str, TopicCounter] = {}
        self.incompatible: dict[str, int] = {}
        self.executor: Any = None  # the executor spinning self.node (set by drain())
        self.error: RecorderError | None = None
        #: the plant's step when the recording stopped (None: it did not stop early)
        self.stopped_at_step: int | None = None
        #: messages not recorded because the recording had stopped
        self.unrecorded = 0
        #: why the file could not be finalized (None: it is complete)
        self.final_error: str | None = None
        self._finalized = False
        self._stop_timer: Any = None
        self._write_run_metadata()
        depth = int(self.params["depth"])
        self.subscriptions = []
        from rclpy.event_handler import SubscriptionEventCallbacks

        self.local: dict[str, LocalSink] = {}
        self.sinks: list[TopicSink] = []
        self.sink_of: dict[str, TopicSink] = {}
        for spec in self.specs:
            if spec.name in local:
                topic = topic_table.resolve(spec.name, node.get_namespace())
                self.counters[topic] = TopicCounter()
                self.local[spec.name] = LocalSink(self, spec, topic)
                continue
            sink = TopicSink(self, spec)
            callback: Any = sink.callback  # rclpy's stub lacks the (msg, info) signature
            sub = node.create_subscription(
                topic_table.message_class(spec.type_name), spec.name, callback,
                topic_table.loop_qos(spec, self.mode, depth=depth), raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    incompatible_qos=self._incompatible(sink)),
            )
            sink.sub = sub
            if self.admission is not None:  # its checks need the writer's GID
                from blade_ros.executor import mark_subscription

                mark_subscription(sub, with_source=True)
            self.sinks.append(sink)
            self.sink_of[spec.name] = sink
            self.subscriptions.append(sub)
            self.counters[sub.topic_name] = TopicCounter()
        self.diag_pub = node.create_publisher(
            DiagnosticArray, topic_table.DIAGNOSTICS.name,
            topic_table.qos_profile(topic_table.DIAGNOSTICS.qos),
        )
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        node.create_timer(flush_period, self._flush, clock=steady)
        node.create_timer(
            float(self.params["diagnostics_period"]), self.publish_diagnostics, clock=steady
        )

    def local_sink(self, name: str) -> LocalSink | None:
        """The sink of table topic ``name`` if it is one of ``local_topics`` being recorded
        (None otherwise): the host calls ``write(data, log_time, publish_time, k)``."""
        return self.local.get(name)

    def finish(self, executor: Any) -> None:
        """End of the run: `drain` on ``executor``, then `finalize`. Raises nothing: a write
        error is the recorder's (`error`, `final_error`, its summary), not its host's."""
        if not self.stopped:
            self.drain(executor)
        self.finalize()

    # -- writing and its faults ------------------------------------------------------------
    @property
    def stopped(self) -> bool:
        """The recording stopped early (`stop`)."""
        return self.error is not None

    def write(self, stats: ChannelStats, data: bytes, log_time: int, publish_time: int
              ) -> bool:
        """Write one message; a write error stops the recording (`stop`). Whether it was
        written."""
        try:
            self.writer.write(stats, data, log_time, publish_time)
        except RecorderError as exc:
            self.stop(exc)
            return False
        return True

    def add_topic(self, topic: str, type_name: str, qos: list[dict[str, Any]]
                  ) -> ChannelStats | None:
        """Register a topic in the file; None when that failed (the recording stopped)."""
        try:
            return self.writer.add_topic(topic, type_name, qos)
        except (RecorderError, FileNotFoundError) as exc:
            self.stop(exc if isinstance(exc, RecorderError) else RecorderError(
                f"{topic}: {exc}"))
            return None

    def step(self) -> int | None:
        """The loop's step now: the newest step index of the plant's sensor messages (of any
        topic when those are not recorded); None before any."""
        sensor = topic_table.resolve(topic_table.SENSOR_VOLTAGES.name, self.node.get_namespace())
        c = self.counters.get(sensor)
        ks = [c.last_k] if c is not None and c.last_k >= 0 else [
            x.last_k for x in self.counters.values() if x.last_k >= 0]
        return max(ks) if ks else None

    def cause(self) -> str:
        """Why the recording stopped: the OS's words and the file (empty while it records)."""
        if self.error is None:
            return ""
        return self.writer.failure or str(self.error)

    def stop(self, exc: RecorderError) -> None:
        """Stop recording after the write error ``exc``: keep the error and the step, say it
        once (ERROR in the log and on ``diagnostics``), and finalize the file with what was
        written before it at the next turn of the executor (not inside the caller's step).
        Later messages are counted as `unrecorded`; the host runs on."""
        if self.error is not None:
            return
        self.error = exc
        self.stopped_at_step = self.step()
        self.node.get_logger().error(  # type: ignore[no-untyped-call]
            f"recording stopped at step {self.stopped_at_step}: {self.cause()}; what was "
            f"written before ({self.writer.message_count} messages) is kept, complete; the "
            "loop runs on unrecorded")
        self.publish_diagnostics()
        self._stop_timer = self.node.create_timer(0.0, self._finalize_now, clock=self._steady)

    def _finalize_now(self) -> None:
        if self._stop_timer is not None:
            self._stop_timer.cancel()
            self.node.destroy_timer(self._stop_timer)
            self._stop_timer = None
        self.finalize()

    def reject(self, spec: topic_table.TopicSpec, data: bytes, info: Mapping[str, Any],
               reason: str) -> None:
        """A message the admission rejected (its reason counted there): kept in
        ``rejected_output`` if given."""
        del reason
        if self.rejected is not None and not self._finalized:
            self.rejected.write(spec, data, info)

    # -- set-up ----------------------------------------------------------------------------
    def _write_run_metadata(self) -> None:
        now = time.time_ns()
        run: dict[str, str] = {f"software.{k}": v for k, v in software_info().items()}
        run["command_line"] = json.dumps(sys.argv)
        run["recorder.node"] = self.node.get_fully_qualified_name()
        run["recorder.parameters"] = json.dumps(self.params)
        run["recorder.use_sim_time"] = str(
            self.node.get_parameter("use_sim_time").value).lower()
        run["recorder.clock"] = "sim" if self.sim_clock is not None else "wall"
        run["recorder.start_time_ns"] = str(now)
        for path in self.attachments:
            data = path.read_bytes()
            run[f"attachment.{path.name}.sha256"] = hashlib.sha256(data).hexdigest()
            self.writer.add_attachment(path.name, data, media_type(path), now)
        run["recorder.authentication"] = ("unauthenticated" if self.admission is None
                                          else "authenticated")
        run.update({f"user.{k}": v for k, v in self.user_meta.items()})
        self.writer.add_metadata("blade_run", run)

    def _incompatible(self, sink: TopicSink) -> Any:
        def report(info: Any) -> None:
            name = sink.sub.topic_name
            self.incompatible[name] = int(info.total_count)
            self.node.get_logger().error(  # type: ignore[no-untyped-call]
                f"a publisher on {name} offers a QoS incompatible with the recorder's "
                f"(policy {info.last_policy_kind}); its messages are NOT recorded")

        return report

    def _offered_qos(self, topic: str, spec: topic_table.TopicSpec) -> list[dict[str, Any]]:
        return offered_qos(self.node, topic, spec)

    def _flush(self) -> None:
        """Flush timer (every ``flush_period``): close the open chunk and hand it to the OS,
        so that a SIGKILL loses at most the messages since (see the module docstring)."""
        if self.error is None and self.writer.message_count:
            try:
                self.writer.flush()
            except RecorderError as exc:
                self.stop(exc)

    # -- diagnostics and end ---------------------------------------------------------------
    def counter_summary(self) -> dict[str, dict[str, int]]:
        """Counters per resolved topic."""
        return {topic: c.as_dict() for topic, c in self.counters.items()}

    def publish_diagnostics(self) -> None:
        """Publish the counters on ``diagnostics``."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        status = DiagnosticStatus()
        status.name = f"blade_recorder: {self.node.get_fully_qualified_name()}"
        status.hardware_id = str(self.params["output"])
        lost = sum(c.gaps + c.out_of_order + c.undecodable for c in self.counters.values())
        hostile = {} if self.admission is None else self.admission.hostile()
        if self.error is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = f"recording stopped at step {self.stopped_at_step}: {self.cause()}"
        elif hostile:
            status.level = DiagnosticStatus.ERROR
            status.message = "rejected " + ", ".join(f"{n} {r}" for r, n in hostile.items())
        elif self.incompatible:
            status.level = DiagnosticStatus.ERROR
            status.message = f"publishers with incompatible QoS not recorded: {self.incompatible}"
        elif lost:
            status.level = DiagnosticStatus.WARN
            status.message = f"{lost} step gaps / out-of-order / undecodable messages"
        else:
            status.level = DiagnosticStatus.OK
            status.message = f"recording, {self.writer.message_count} messages"
        values = [KeyValue(key="messages_written", value=str(self.writer.message_count))]
        if self.admission is not None:
            values.append(KeyValue(key="rejected", value=json.dumps(
                self.admission.counters().get("rejected", {}))))
        for topic, c in self.counters.items():
            values += [KeyValue(key=f"{topic} {k}", value=str(v)) for k, v in c.as_dict().items()]
        status.values = values
        arr = DiagnosticArray()
        if self.sim_clock is not None:
            from builtin_interfaces.msg import Time  # type: ignore[import-untyped]

            sec, nanosec = divmod(self.sim_clock.now, 1_000_000_000)
            arr.header.stamp = Time(sec=sec, nanosec=nanosec)
        else:
            arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [status]
        self.diag_pub.publish(arr)

    def snapshot_node_parameters(self, timeout: float) -> dict[str, dict[str, str]]:
        """Parameters of the other nodes in the graph (name -> value as YAML), best effort
        (`blade_ros.record_meta.snapshot_node_parameters` on the executor of `drain`)."""
        return snapshot_node_parameters(self.node, self.executor, timeout)

    def drain(self, executor: Any, quiet: float = 0.2, limit: float = 5.0) -> None:
        """After a stop request, spin ``executor`` (which has `node`) and write what is still
        queued, until ``quiet`` seconds pass without a message or ``limit`` seconds in all.

        A write error (`stop`) ends the drain.
        """
        if self.executor is None:
            self.executor = executor
        end = time.monotonic() + limit
        last_count = self.writer.message_count
        last_change = time.monotonic()
        while (time.monotonic() < end and time.monotonic() - last_change < quiet
               and not self.stopped):
            executor.spin_once(timeout_sec=0.02)
            if self.writer.message_count != last_count:
                last_count = self.writer.message_count
                last_change = time.monotonic()

    def finalize(self) -> None:
        """Store counters and node parameters, then write the summary and close the file;
        then the summary file (``summary_file``). Once only; raises nothing.

        The node parameters (parameter ``node_parameters``) are queried by spinning the
        executor given to `drain` (none given, or the recording stopped: not queried). A file
        that cannot be finalized is `final_error` (the message names ``--recover``).
        """
        if self._finalized:
            return
        self._finalized = True
        if (self.error is None and bool(self.params["node_parameters"])
                and self.executor is not None):
            for fqn, values in self.snapshot_node_parameters(timeout=2.0).items():
                try:
                    self.writer.add_metadata(f"node_parameters:{fqn}", values)
                except RecorderError as exc:
                    self.stop(exc)
                    break
        self.writer.finishing()  # the end may use the reserve now
        if self.admission is not None:
            for name, d, i, reason in self.admission.close():
                sink = self.sink_of.get(name)
                if sink is not None and reason:
                    self.reject(sink.spec, d, i, reason)
        summary = self.summary()
        counters = {"counters": json.dumps(self.counter_summary()),
                    "incompatible_qos_publishers": json.dumps(self.incompatible),
                    "stop_time_ns": str(time.time_ns()),
                    "messages_written": str(self.writer.message_count),
                    "messages_dropped": str(summary["messages_dropped"]),
                    "clock": "sim" if self.sim_clock is not None else "wall",
                    "log_time_raised": str(self.wall_clock.raised),
                    "log_time_max_raise_ns": str(self.wall_clock.max_raise_ns),
                    "authentication": summary["authentication"],
                    "rejected": json.dumps(summary["rejected"]),
                    "stopped": str(self.stopped).lower(),
                    "error": self.cause(),
                    "stopped_at_step": ("" if self.stopped_at_step is None
                                        else str(self.stopped_at_step))}
        try:
            self.writer.add_metadata("blade_recorder", counters)
        except RecorderError as exc:  # the end's records come from the reserve: not expected
            self.node.get_logger().error(f"{exc}")  # type: ignore[no-untyped-call]
        try:
            self.writer.close(custom_data={"blade.recorder_counters": counters["counters"]})
        except RecorderError as exc:
            self.final_error = str(exc)
            self.node.get_logger().error(self.final_error)  # type: ignore[no-untyped-call]
        if self.rejected is not None:
            self.rejected.close({} if self.admission is None else self.admission.counters())
        self.write_summary()

    def summary(self) -> dict[str, Any]:
        """What the recorder reports (its ``summary_file``): messages written and dropped,
        whether and why the recording stopped early and at which step, the state of the
        file, the authentication, the rejections per reason, the per-topic counters."""
        adm = {} if self.admission is None else self.admission.counters()
        return {
            "node": NODE_NAME, "output": str(self.writer.path),
            "messages_written": self.writer.message_count,
            "messages_dropped": self.writer.dropped + self.unrecorded,
            "stopped": self.stopped, "error": self.cause() or None,
            "stopped_at_step": self.stopped_at_step, "final_error": self.final_error,
            "authentication": "unauthenticated" if self.admission is None else "authenticated",
            "rejected": adm.get("rejected", {}),
            "hostile": {} if self.admission is None else self.admission.hostile(),
            "pinned_writers": adm.get("pinned_writers", {}),
            "banned_writers": adm.get("banned_writers", []), "run": adm.get("run", ""),
            "rejected_output": str(self.params["rejected_output"]) or None,
            "rejected_written": 0 if self.rejected is None else self.rejected.written,
            "rejected_error": None if self.rejected is None else self.rejected.error,
            "counters": self.counter_summary(), "incompatible_qos_publishers": self.incompatible,
        }

    def write_summary(self) -> None:
        """Write `summary` to ``summary_file`` (atomically) if one is set; a failure is
        logged (the disk may be the full one)."""
        path = str(self.params["summary_file"])
        if not path:
            return
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        try:
            tmp.write_text(json.dumps(self.summary(), indent=1, default=str))
            tmp.replace(out)
        except OSError as exc:
            self.node.get_logger().error(  # type: ignore[no-untyped-call]
                f"summary_file {out}: {exc.strerror or exc}")


def create_recorder(context: Context, parameters: Mapping[str, Any], *,
                    name: str = NODE_NAME, admission: AdmissionFactory | None = None
                    ) -> Recorder:
    """A `Recorder` on a new node ``name`` of ``context`` (for a process's own executor).

    Args:
        context: The rclpy context.
        parameters: Parameter values (`PARAMETERS` names); they win over the ROS arguments.
        name: The node name.
        admission: The checks of the subscribed messages (see `Recorder`).

    Raises:
        The errors of `Recorder` (the node is destroyed then).
    """
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    overrides = [Parameter(k, value=v)  # type: ignore[no-untyped-call]
                 for k, v in parameters.items()]
    node = Node(name, context=context, parameter_overrides=overrides)
    try:
        return Recorder(node, admission)
    except BaseException:
        node.destroy_node()  # type: ignore[no-untyped-call]
        raise


def run_recorder(
    argv: Sequence[str] | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    duration: float | None = None,
    admission: AdmissionFactory | None = None,
    prog: str = "blade record",
) -> int:
    """Run the recorder until SIGINT/SIGTERM (or ``duration`` seconds, or a write error).

    Args:
        argv: Command line including ROS arguments (``--ros-args ...``); default sys.argv.
        overrides: Parameter values that win over the command line (from `blade record`).
        duration: Stop after this many seconds (None: until a signal).
        admission: The checks of the recorded messages (see `Recorder`).
        prog: The name its messages start with.

    Returns:
        Exit code: 0 on a finalized file, `EXIT_STOPPED` when a write error (a full disk)
        stopped the recording early and the file holds what was written before it,
        `EXIT_ERROR` when the file could not be finalized (incomplete: ``--recover``),
        `EXIT_USAGE` for a bad configuration or an rclpy / rmw that `blade_ros.rcl_compat`
        refuses (one line on stderr).
    """
    from blade_ros.executor import make_executor, profiled
    from blade_ros.session import ros_session

    try:
        from blade_ros import rcl_compat  # noqa: F401 - its version gate, before rclpy starts
    except RclCompatError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    args = list(sys.argv if argv is None else argv)
    code = 0
    with ros_session(args) as (context, stop):
        try:
            rec = create_recorder(context, overrides or {}, admission=admission)
        except (RecorderError, ValueError, ImportError, FileNotFoundError) as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return EXIT_USAGE
        node = rec.node
        executor = make_executor(context)
        executor.add_node(node)
        rec.executor = executor
        print(f"{prog}: recording {', '.join(s.topic_name for s in rec.subscriptions)} "
              f"to {rec.writer.path}" + ("" if rec.admission is not None else
                                         " (unauthenticated: no loop key)"),
              file=sys.stderr, flush=True)
        end = None if duration is None else time.monotonic() + duration
        # Batching: a wake-up of this process costs ~0.15-0.2 ms of CPU (the loop's 6 topics
        # woke it 6 times per step, the 2 cores the loop runs on paid ~1 ms per step); after
        # a 5 ms nap it takes ~30 queued messages in one wake-up. Measured with
        # bench/bench_loop.py (lockstep, 3 processes + recorder): see the commit message.
        batch = float(rec.params["batch_period"])
        with profiled("recorder"):
            while (not stop["signal"] and not rec.stopped
                   and (end is None or time.monotonic() < end)):
                if executor.spin_once(timeout_sec=0.05) and batch > 0:
                    time.sleep(batch)
        rec.finish(executor)
        where = rec.writer.bag_dir or rec.writer.path
        if rec.final_error is not None:
            print(f"{prog}: {rec.final_error}", file=sys.stderr)
            code = EXIT_ERROR
        elif rec.stopped:
            print(f"{prog}: recording stopped at step {rec.stopped_at_step}: {rec.cause()}; "
                  f"{where} keeps the {rec.writer.message_count} messages written before, "
                  "complete", file=sys.stderr)
            code = EXIT_STOPPED
        else:
            lost = {t: c for t, c in rec.counter_summary().items()
                    if c["gaps"] or c["out_of_order"] or c["undecodable"]}
            rejected = rec.summary()["rejected"]
            print(f"{prog}: wrote {rec.writer.message_count} messages to {rec.writer.path}"
                  + (f"; step gaps: {lost}" if lost else "")
                  + (f"; rejected {rejected}" if rejected else ""), file=sys.stderr)
        executor.shutdown()
        node.destroy_node()  # type: ignore[no-untyped-call]
    return code


def main(argv: Sequence[str] | None = None, admission: AdmissionFactory | None = None,
         prog: str = "blade_ros.recorder") -> int:
    """Process entry point: ``python -m blade_ros.recorder --ros-args ...`` (plain ROS
    arguments only: ``-p name:=value``, ``--params-file FILE``, remaps; node `NODE_NAME`;
    ``python -m blade_node_base.recording`` is the same with the checks of ``admission``).

    Records until SIGINT/SIGTERM. Returns the exit code of `run_recorder` (0,
    `EXIT_ERROR`, `EXIT_USAGE`, `EXIT_STOPPED`); `EXIT_USAGE` also for arguments outside
    ``--ros-args``.
    """
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    try:
        stray = remove_ros_args(args)[1:]
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if stray:
        print(f"{prog}: unexpected arguments {stray} (usage: python -m "
              f"{prog} --ros-args -p output:=FILE.mcap [--params-file FILE]; "
              "the options of `blade record` are for `blade record`)", file=sys.stderr)
        return EXIT_USAGE
    return run_recorder(args, admission=admission, prog=prog)


if __name__ == "__main__":
    sys.exit(main())

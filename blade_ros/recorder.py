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
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from blade_model import provenance
from blade_ros import topics as topic_table
from blade_ros.bag_folder import INFINITE_DURATION
from blade_ros.bag_writer import DEFAULT_CHUNK_SIZE, BagWriter
from blade_ros.counters import TopicCounter
from blade_ros.errors import RclCompatError, RecorderError
from blade_ros.params import ParamSpec, declare
from blade_ros.record_clock import SimClock, WallClock
from blade_ros.record_sinks import LocalSink, TopicSink

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

__all__ = [
    "DEFAULT_FLUSH_PERIOD",
    "EXIT_ERROR",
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
#: The recorder's node name (the section of a parameters file it reads).
NODE_NAME = "blade_recorder"
#: Default ``flush_period`` (s): what a SIGKILL may lose, against the memory every chunk
#: keeps until the file closes (see the module docstring).
DEFAULT_FLUSH_PERIOD = 0.25

#: The recorder's ROS parameters.
PARAMETERS: dict[str, ParamSpec] = {
    "output": ParamSpec("", "output (required): a rosbag2 bag folder NAME (NAME/metadata.yaml "
                        "+ NAME/NAME_0.mcap) or a single file FILE.mcap"),
    "topics": ParamSpec([""], "topics to record, table names (default: every topic of the "
                        "table)"),
    "compression": ParamSpec("zstd", "MCAP chunk compression: zstd | lz4 | none (the rosbag2 "
                             "compression fields stay empty: chunks are the storage's own)"),
    "chunk_size": ParamSpec(DEFAULT_CHUNK_SIZE, "uncompressed bytes that close a chunk"),
    "flush_period": ParamSpec(DEFAULT_FLUSH_PERIOD, "seconds after which the open chunk is "
                              "closed and flushed to the OS: a SIGKILL loses at most the last "
                              "flush_period of messages (plus those not yet delivered to the "
                              "recorder)"),
    "diagnostics_period": ParamSpec(1.0, "seconds between diagnostics messages"),
    "depth": ParamSpec(10000, "history depth of the recorder's subscriptions"),
    "batch_period": ParamSpec(0.005, "seconds the recorder sleeps after a wake-up that took "
                              "messages, so it takes them in batches from its subscriptions' "
                              "history (one wake-up per batch, not per message; 0: wake up "
                              "for every message)"),
    "overwrite": ParamSpec(False, "replace an existing output file"),
    "mode": ParamSpec("lockstep", "the loop's mode: lockstep (reliable loop topics) or "
                      "realtime (best-effort loop topics: blade_ros.topics.loop_qos); the "
                      "recorder's subscriptions follow it"),
    "clock": ParamSpec("auto", "log times: sim (the plant's sim time, blade_ros.recorder."
                       "SimClock) | wall (receive times) | auto (sim in lockstep, wall in "
                       "realtime): one clock per recording"),
    "local_topics": ParamSpec([""], "topics written by the process hosting the recorder "
                              "(Recorder.local_sink) instead of a subscription: the plant "
                              "node's composed recorder"),
    "background_writer": ParamSpec(False, "write the file from a thread instead of in the "
                                   "callbacks (off by default: under the GIL the hand-over "
                                   "costs more than the writes; bench/bench_topology.py "
                                   "prints both)"),
    "metadata": ParamSpec([""], "run metadata entries KEY=VALUE stored in the blade_run "
                          "record"),
    "attachments": ParamSpec([""], "files attached to the recording (blade file, design "
                             "file)"),
    "node_parameters": ParamSpec(True, "store the parameters of the other nodes at the end"),
}


def software_info() -> dict[str, str]:
    """Versions of this software and of its ROS stack, and the git commit if available
    (`blade_model.provenance`)."""
    info = {"python": platform.python_version(), "host": platform.node(),
            f"version.{provenance.DISTRIBUTION}": provenance.version()}
    for dist in ("ros-jazzy-rclpy", "mcap"):
        try:
            info[f"version.{dist}"] = importlib_metadata.version(dist)
        except importlib_metadata.PackageNotFoundError:
            info[f"version.{dist}"] = "not installed"
    git = provenance.git_commit()
    if git is None:
        info["git.commit"] = "unknown"
    else:
        info["git.commit"] = git[0]
        info["git.dirty"] = "true" if git[1] else "false"
    return info


def _media_type(path: Path) -> str:
    return {
        ".yaml": "application/yaml", ".yml": "application/yaml", ".json": "application/json",
        ".txt": "text/plain", ".csv": "text/csv",
    }.get(path.suffix.lower(), "application/octet-stream")


def _clean_list(values: Sequence[str]) -> list[str]:
    return [v for v in values if v]


class Recorder:
    """The recorder around its rclpy node: subscriptions, output file, timers, counters.

    Args:
        node: The node to record with; the recorder declares `PARAMETERS` on it (their
            values: the node's parameter overrides and ROS arguments).

    Attributes:
        node: The rclpy node (add it to an executor and spin that).
        params: The parameter values in use.
        writer: The output file.

    Raises:
        RecorderError: A bad configuration (no output, unknown topic, bad metadata entry,
            missing attachment) or an output file that cannot be created.
        ValueError: A bad compression or chunk size.
        ImportError: A topic's message package is not installed.
        blade_ros.errors.RclCompatError: `blade_ros.rcl_compat`'s version gate refused
            (before the output file is created).
    """

    def __init__(self, node: Node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]

        from blade_ros.rcl_compat import take_messages

        self.node = node
        self.take_messages = take_messages
        self.params = declare(node, PARAMETERS)
        output = str(self.params["output"])
        if not output:
            msg = "no output file: pass -o FILE.mcap (or --ros-args -p output:=FILE.mcap)"
            raise RecorderError(msg)
        names = _clean_list(self.params["topics"]) or [s.name for s in topic_table.TOPICS]
        self.specs = []
        for name in names:
            try:
                self.specs.append(topic_table.by_name(name))
            except KeyError as exc:
                raise RecorderError(str(exc.args[0])) from None
        meta_entries = _clean_list(self.params["metadata"])
        self.user_meta: dict[str, str] = {}
        for entry in meta_entries:
            key, sep, value = entry.partition("=")
            if not sep or not key:
                msg = f"metadata entry {entry!r} is not KEY=VALUE"
                raise RecorderError(msg)
            self.user_meta[key] = value
        self.attachments = [Path(p) for p in _clean_list(self.params["attachments"])]
        for path in self.attachments:
            if not path.is_file():
                msg = f"attachment {path} is not a readable file"
                raise RecorderError(msg)
        self.mode = str(self.params["mode"])
        if self.mode not in ("lockstep", "realtime"):
            msg = f"parameter mode={self.mode!r}: expected lockstep or realtime"
            raise RecorderError(msg)
        #: One clock per recording: sim time (`SimClock`; ``clock`` auto in lockstep), else
        #: None (wall time: the middleware's receive timestamps).
        clock = str(self.params["clock"])
        if clock not in ("auto", "sim", "wall"):
            msg = f"parameter clock={clock!r}: expected auto, sim or wall"
            raise RecorderError(msg)
        sim = clock == "sim" or (clock == "auto" and self.mode == "lockstep")
        self.sim_clock = SimClock([s.name for s in self.specs]) if sim else None
        self.wall_clock = WallClock()
        local = set(_clean_list(self.params["local_topics"]))
        unknown = local - {s.name for s in topic_table.TOPICS}
        if unknown:
            msg = (f"parameter local_topics: unknown topics {sorted(unknown)}; the loop's "
                   f"topics are: {', '.join(s.name for s in topic_table.TOPICS)}")
            raise RecorderError(msg)
        flush_period = float(self.params["flush_period"])
        if not flush_period > 0:
            msg = (f"parameter flush_period={flush_period}: expected a positive number of "
                   "seconds (what a SIGKILL may lose)")
            raise RecorderError(msg)
        self.writer = BagWriter(
            Path(output),
            compression=str(self.params["compression"]),
            chunk_size=int(self.params["chunk_size"]),
            overwrite=bool(self.params["overwrite"]),
            library="blade_ros.recorder",
            background=bool(self.params["background_writer"]),
        )
        self.counters: dict[str, TopicCounter] = {}
        self.incompatible: dict[str, int] = {}
        self.executor: Any = None  # the executor spinning self.node (set by drain())
        self.error: RecorderError | None = None
        self._write_run_metadata()
        depth = int(self.params["depth"])
        self.subscriptions = []
        from rclpy.event_handler import SubscriptionEventCallbacks

        self.local: dict[str, LocalSink] = {}
        self.sinks: list[TopicSink] = []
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
            self.sinks.append(sink)
            self.subscriptions.append(sub)
            self.counters[sub.topic_name] = TopicCounter()
        self.diag_pub = node.create_publisher(
            DiagnosticArray, topic_table.DIAGNOSTICS.name,
            topic_table.qos_profile(topic_table.DIAGNOSTICS.qos),
        )
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(flush_period, self._flush, clock=steady)
        node.create_timer(
            float(self.params["diagnostics_period"]), self.publish_diagnostics, clock=steady
        )

    def local_sink(self, name: str) -> LocalSink | None:
        """The sink of table topic ``name`` if it is one of ``local_topics`` being recorded
        (None otherwise): the host calls ``write(data, log_time, publish_time, k)``."""
        return self.local.get(name)

    def finish(self, executor: Any) -> None:
        """End of the run: `drain` on ``executor``, then `finalize`.

        Raises:
            RecorderError: The file could not be written or finalized.
        """
        self.drain(executor)
        self.finalize()
        if self.error is not None:
            raise self.error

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
            self.writer.add_attachment(path.name, data, _media_type(path), now)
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
        from rclpy.duration import Infinite

        def duration(d: Any) -> dict[str, int]:
            ns = int(d.nanoseconds)
            if ns >= Infinite.nanoseconds:
                return dict(INFINITE_DURATION)
            return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

        profiles = []
        for info in self.node.get_publishers_info_by_topic(topic):
            q = info.qos_profile
            profiles.append({
                "history": q.history.name.lower(), "depth": q.depth,
                "reliability": q.reliability.name.lower(),
                "durability": q.durability.name.lower(),
                "deadline": duration(q.deadline), "lifespan": duration(q.lifespan),
                "liveliness": q.liveliness.name.lower(),
                "liveliness_lease_duration": duration(q.liveliness_lease_duration),
                "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
            })
        return profiles or [topic_table.qos_settings(spec.qos)]

    def _flush(self) -> None:
        """Flush timer (every ``flush_period``): close the open chunk and hand it to the OS,
        so that a SIGKILL loses at most the messages since (see the module docstring)."""
        if self.error is None and self.writer.message_count:
            self.writer.flush()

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
        if self.error is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = str(self.error)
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
        """Parameters of the other nodes in the graph (name -> value as YAML), best effort."""
        from rcl_interfaces.srv import (  # type: ignore[import-untyped]
            GetParameters,
            ListParameters,
        )
        from rclpy.parameter import parameter_value_to_python

        own = self.node.get_fully_qualified_name()
        deadline = time.monotonic() + timeout
        result: dict[str, dict[str, str]] = {}
        for name, ns in self.node.get_node_names_and_namespaces():
            fqn = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
            if fqn == own or name.startswith("_"):
                continue
            values: dict[str, str] = {}
            list_cli = self.node.create_client(ListParameters, f"{fqn}/list_parameters")
            get_cli = self.node.create_client(GetParameters, f"{fqn}/get_parameters")
            try:
                if not list_cli.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                    result[fqn] = {"_error": "parameter services not available"}
                    continue
                names = self._call(list_cli, ListParameters.Request(), deadline)
                if names is None:
                    result[fqn] = {"_error": "list_parameters timed out"}
                    continue
                req = GetParameters.Request(names=list(names.result.names))
                got = self._call(get_cli, req, deadline)
                if got is None:
                    result[fqn] = {"_error": "get_parameters timed out"}
                    continue
                for pname, pvalue in zip(req.names, got.values, strict=True):
                    values[pname] = json.dumps(parameter_value_to_python(pvalue), default=str)
                result[fqn] = values
            finally:
                self.node.destroy_client(list_cli)
                self.node.destroy_client(get_cli)
        return result

    def _call(self, client: Any, request: Any, deadline: float) -> Any:
        future = client.call_async(request)
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return future.result() if future.done() else None

    def drain(self, executor: Any, quiet: float = 0.2, limit: float = 5.0) -> None:
        """After a stop request, spin ``executor`` (which has `node`) and write what is still
        queued, until ``quiet`` seconds pass without a message or ``limit`` seconds in all.

        A write error ends the drain; `finalize` then reports it.
        """
        if self.executor is None:
            self.executor = executor
        end = time.monotonic() + limit
        last_count = self.writer.message_count
        last_change = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last_change < quiet:
            try:
                executor.spin_once(timeout_sec=0.02)
            except RecorderError as exc:
                self.error = exc
                return
            if self.writer.message_count != last_count:
                last_count = self.writer.message_count
                last_change = time.monotonic()

    def finalize(self) -> None:
        """Store counters and node parameters, then write the summary and close the file.

        The node parameters (parameter ``node_parameters``) are queried by spinning the
        executor given to `drain` (none given: not queried).

        Raises:
            RecorderError: The file could not be finalized.
        """
        if (self.error is None and bool(self.params["node_parameters"])
                and self.executor is not None):
            for fqn, values in self.snapshot_node_parameters(timeout=2.0).items():
                self.writer.add_metadata(f"node_parameters:{fqn}", values)
        counters = {"counters": json.dumps(self.counter_summary()),
                    "incompatible_qos_publishers": json.dumps(self.incompatible),
                    "stop_time_ns": str(time.time_ns()),
                    "messages_written": str(self.writer.message_count),
                    "clock": "sim" if self.sim_clock is not None else "wall",
                    "log_time_raised": str(self.wall_clock.raised),
                    "log_time_max_raise_ns": str(self.wall_clock.max_raise_ns)}
        if self.error is None:
            self.writer.add_metadata("blade_recorder", counters)
        self.writer.close(custom_data={"blade.recorder_counters": counters["counters"]})


def create_recorder(context: Context, parameters: Mapping[str, Any], *,
                    name: str = NODE_NAME) -> Recorder:
    """A `Recorder` on a new node ``name`` of ``context`` (for a process's own executor).

    Args:
        context: The rclpy context.
        parameters: Parameter values (`PARAMETERS` names); they win over the ROS arguments.
        name: The node name.

    Raises:
        The errors of `Recorder` (the node is destroyed then).
    """
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    overrides = [Parameter(k, value=v)  # type: ignore[no-untyped-call]
                 for k, v in parameters.items()]
    node = Node(name, context=context, parameter_overrides=overrides)
    try:
        return Recorder(node)
    except BaseException:
        node.destroy_node()  # type: ignore[no-untyped-call]
        raise


def run_recorder(
    argv: Sequence[str] | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    duration: float | None = None,
) -> int:
    """Run the recorder until SIGINT/SIGTERM (or ``duration`` seconds).

    Args:
        argv: Command line including ROS arguments (``--ros-args ...``); default sys.argv.
        overrides: Parameter values that win over the command line (from `blade record`).
        duration: Stop after this many seconds (None: until a signal).

    Returns:
        Exit code: 0 on a finalized file, `EXIT_ERROR` when recording or finalizing failed,
        `EXIT_USAGE` for a bad configuration or an rclpy / rmw that `blade_ros.rcl_compat`
        refuses (one line on stderr).
    """
    from blade_ros.executor import make_executor, profiled
    from blade_ros.session import ros_session

    try:
        from blade_ros import rcl_compat  # noqa: F401 - its version gate, before rclpy starts
    except RclCompatError as exc:
        print(f"blade record: {exc}", file=sys.stderr)
        return EXIT_USAGE
    args = list(sys.argv if argv is None else argv)
    code = 0
    with ros_session(args) as (context, stop):
        try:
            rec = create_recorder(context, overrides or {})
        except (RecorderError, ValueError, ImportError, FileNotFoundError) as exc:
            print(f"blade record: {exc}", file=sys.stderr)
            return EXIT_USAGE
        node = rec.node
        executor = make_executor(context)
        executor.add_node(node)
        rec.executor = executor
        print(
            f"blade record: recording {', '.join(s.topic_name for s in rec.subscriptions)} "
            f"to {rec.writer.path}", file=sys.stderr, flush=True,
        )
        end = None if duration is None else time.monotonic() + duration
        # Batching: a wake-up of this process costs ~0.15-0.2 ms of CPU (the loop's 6 topics
        # woke it 6 times per step, the 2 cores the loop runs on paid ~1 ms per step); after
        # a 5 ms nap it takes ~30 queued messages in one wake-up. Measured with
        # bench/bench_loop.py (lockstep, 3 processes + recorder): see the commit message.
        batch = float(rec.params["batch_period"])
        with profiled("recorder"):
            while not stop["signal"] and (end is None or time.monotonic() < end):
                try:
                    if executor.spin_once(timeout_sec=0.05) and batch > 0:
                        time.sleep(batch)
                except RecorderError as exc:
                    rec.error = exc
                    print(f"blade record: {exc}", file=sys.stderr)
                    code = EXIT_ERROR
                    break
        if code == 0:
            rec.drain(executor)
        try:
            rec.finalize()
        except RecorderError as exc:
            if rec.error is None:
                print(f"blade record: {exc}", file=sys.stderr)
            code = EXIT_ERROR
        else:
            total = rec.writer.message_count
            lost = {t: c for t, c in rec.counter_summary().items()
                    if c["gaps"] or c["out_of_order"] or c["undecodable"]}
            print(f"blade record: wrote {total} messages to {rec.writer.path}"
                  + (f"; step gaps: {lost}" if lost else ""), file=sys.stderr)
        executor.shutdown()
        node.destroy_node()  # type: ignore[no-untyped-call]
    return code



def main(argv: Sequence[str] | None = None) -> int:
    """Process entry point: ``python -m blade_ros.recorder --ros-args ...`` (plain ROS
    arguments only: ``-p name:=value``, ``--params-file FILE``, remaps; node `NODE_NAME`).

    Records until SIGINT/SIGTERM. Returns the exit code of `run_recorder` (0,
    `EXIT_ERROR`, `EXIT_USAGE`); `EXIT_USAGE` also for arguments outside ``--ros-args``.
    """
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    try:
        stray = remove_ros_args(args)[1:]
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError
        print(f"blade_ros.recorder: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if stray:
        print(f"blade_ros.recorder: unexpected arguments {stray} (usage: python -m "
              "blade_ros.recorder --ros-args -p output:=FILE.mcap [--params-file FILE]; "
              "the options of `blade record` are for `blade record`)", file=sys.stderr)
        return EXIT_USAGE
    return run_recorder(args)


if __name__ == "__main__":
    sys.exit(main())

"""Write MCAP files in the layout ``ros2 bag record -s mcap`` (rosbag2 Jazzy) produces.

Layout (see shared notes §2): header profile ``ros2``; one schema per ROS type, encoding
``ros2msg``, data = the concatenated definitions (`blade_ros.msgdefs.full_definition`); one
channel per topic with message encoding ``cdr`` and metadata ``offered_qos_profiles`` (YAML
list, rosbag2 version-9 string enums) and ``topic_type_hash`` (``RIHS01_...``); messages with
``log_time`` = receive time and ``publish_time`` = send time; chunked (none / zstd / lz4);
summary with statistics and indexes; a ``rosbag2`` metadata record holding the
``serialized_metadata`` YAML (BagMetadata v9, without the ``rosbag2_bagfile_information``
wrapper).

The file is created exclusively (an existing file is an error unless ``overwrite``); every
I/O failure — missing directory, permission, full disk — raises `RecorderError` naming the path
and the cause, and a failed writer refuses further writes instead of continuing silently.

**A full disk leaves a complete file.** The writer keeps the space its end needs (summary,
indexes, its ``rosbag2`` record, the bag folder's ``metadata.yaml``, plus ``reserve_extra``
for the caller's closing records) reserved beyond the bytes written
(`blade_ros.bag_stream.ReservedStream`). A write the disk cannot hold with that reserve after
it is refused before any byte of it is written; the writer then drops what was not written
(the open chunk: at most one flush period of messages), stops (`BagWriter.failure` says why;
every later write raises), and `BagWriter.close` finalizes the file in the reserve: it holds
every message written before the error and opens in every reader.
"""

from __future__ import annotations

import errno
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

import yaml
from mcap.writer import CompressionType, Writer

from blade_ros.bag_folder import (
    BAG_METADATA,
    ChannelStats,
    bag_layout,
    qos_yaml,
    rosbag2_metadata_yaml,
)
from blade_ros.bag_stream import DISK_FULL, ReservedStream, WriterMarks
from blade_ros.errors import RecorderError
from blade_ros.msgdefs import full_definition, type_hash

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_CHUNK_SIZE",
    "LOOP_SERIES_TOPICS",
    "BagWriter",
    "loop_definitions",
    "write_loop_series",
]

#: rosbag2's default MCAP chunk size (bytes).
DEFAULT_CHUNK_SIZE = 786_432
#: Chunk compressions accepted by `BagWriter`.
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}


@dataclass
class _State:
    schemas: dict[str, int] = field(default_factory=dict)
    channels: dict[str, ChannelStats] = field(default_factory=dict)
    by_id: dict[int, ChannelStats] = field(default_factory=dict)


class BagWriter:
    """An MCAP file in rosbag2 layout, written message by message.

    Args:
        path: Output: a bag folder ``NAME`` (created, with ``metadata.yaml`` and
            ``NAME_0.mcap`` when closed) or a single file ``FILE.mcap`` (`bag_layout`). Its
            parent directory must exist.
        compression: ``none``, ``zstd`` or ``lz4`` (per chunk).
        chunk_size: Uncompressed chunk size that closes a chunk (bytes).
        overwrite: Replace an existing file instead of refusing.
        library: Library string of the MCAP header.
        background: `write` only queues the message; a thread writes it (chunk compression
            and disk writes leave the caller's thread; the mcap writer itself is not
            thread-safe, so every other method first waits until the queue is written). A
            write error shows at the next call.
        reserve_extra: Bytes the caller's closing records will need (its metadata records
            written just before `close`), kept reserved with the writer's own (see the
            module docstring).

    Raises:
        RecorderError: The file cannot be created, its header (or the reserve after it)
            cannot be written.
        ValueError: Unknown compression or non-positive chunk size.
    """

    def __init__(
        self,
        path: Path,
        *,
        compression: str = "none",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        overwrite: bool = False,
        library: str = "blade_ros",
        background: bool = False,
        reserve_extra: int = 0,
    ) -> None:
        if compression not in COMPRESSIONS:
            msg = f"compression {compression!r} is not one of {', '.join(COMPRESSIONS)}"
            raise ValueError(msg)
        if chunk_size <= 0:
            msg = f"chunk_size must be positive, got {chunk_size}"
            raise ValueError(msg)
        #: The bag folder (None: a single MCAP file) and the MCAP file written.
        self.bag_dir, self.path = bag_layout(Path(path))
        self.compression = compression
        self.reserve_extra = int(reserve_extra)
        self._messages = 0
        self._failed: str | None = None
        #: Why the writer stopped (``"No space left on device (PATH)"``), None while it runs.
        self.failure: str | None = None
        #: Messages taken but not written when it stopped (the chunk the disk refused).
        self.dropped = 0
        self._consistent = True  # the summary state matches the file (it can be finalized)
        self._closed = False
        self._finishing = False
        self._state = _State()
        self._summary_bytes = 0  # what the summary repeats of schemas, channels, indexes
        self._chunks = 0
        if self.bag_dir is not None:
            self._make_bag_dir(self.bag_dir, overwrite)
        self._file = self._open(self.path, overwrite, self._reserve_bytes)
        self._writer = Writer(
            cast("IO[bytes]", self._file),  # written unbuffered, record by record
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
            enable_crcs=True,
        )
        self._marks = WriterMarks(self._writer)
        self._committed: dict[int, tuple[int, int, int]] = {}
        self._committed_messages = 0
        self._mark_pos = 0
        try:
            self._file.ensure(self._reserve_bytes())
        except OSError as exc:
            self._file.close()
            msg = (f"cannot create {self.path}: {exc.strerror or exc} (a recording needs "
                   f"{self._reserve_bytes()} bytes free for its end)")
            raise RecorderError(msg) from None
        try:
            self._writer.start(profile="ros2", library=library)
        except OSError as exc:
            self._file.close()
            msg = f"cannot create {self.path}: {exc.strerror or exc}"
            raise RecorderError(msg) from None
        self._commit()
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] | None = None
        self._thread: threading.Thread | None = None
        self._idle = threading.Event()
        self._idle.set()
        self._pending = 0
        self._lock = threading.Lock()
        if background:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain_queue, name="bag-writer",
                                            daemon=True)
            self._thread.start()

    def _drain_queue(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                if item:
                    self._write(*item)
                else:
                    self._flush_now()
            except RecorderError:
                pass  # kept in self._failed: the next call raises it
            finally:
                with self._lock:
                    self._pending -= 1
                    if self._pending == 0:
                        self._idle.set()

    def sync(self) -> None:
        """Wait until every queued message is written (background mode)."""
        if self._queue is not None:
            self._idle.wait()

    @staticmethod
    def _make_bag_dir(folder: Path, overwrite: bool) -> None:
        """Create bag folder ``folder`` (``overwrite``: an existing bag folder is emptied of
        its metadata and MCAP files; a folder holding anything else is refused)."""
        parent = folder.parent if str(folder.parent) else Path()
        if not parent.is_dir():
            msg = f"cannot create bag folder {folder}: directory {parent} does not exist"
            raise RecorderError(msg)
        try:
            folder.mkdir()
            return
        except FileExistsError:
            if not overwrite:
                msg = (f"output {folder} already exists (choose another name or overwrite "
                       "it)")
                raise RecorderError(msg) from None
        except OSError as exc:
            msg = f"cannot create bag folder {folder}: {exc.strerror or exc}"
            raise RecorderError(msg) from None
        entries = list(folder.iterdir())
        others = [e.name for e in entries
                  if not e.name.startswith(BAG_METADATA) and e.suffix != ".mcap"]
        if others:
            msg = (f"cannot overwrite {folder}: it holds more than a bag ({', '.join(others[:3])}"
                   f"{' ...' if len(others) > 3 else ''})")
            raise RecorderError(msg)
        for e in entries:
            e.unlink()

    @staticmethod
    def _open(path: Path, overwrite: bool, reserve: Any) -> ReservedStream:
        parent = path.parent if str(path.parent) else Path()
        if not parent.is_dir():
            msg = f"cannot create {path}: directory {parent} does not exist"
            raise RecorderError(msg)
        if path.is_dir():
            msg = f"cannot create {path}: it is a directory"
            raise RecorderError(msg)
        flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        flags |= os.O_TRUNC if overwrite else os.O_EXCL
        try:
            fd = os.open(path, flags, 0o666)  # closed in close()
        except FileExistsError:
            msg = f"output {path} already exists (choose another name or overwrite it)"
            raise RecorderError(msg) from None
        except OSError as exc:
            msg = f"cannot create {path}: {exc.strerror or exc}"
            raise RecorderError(msg) from None
        return ReservedStream(fd, str(path), reserve)

    def _reserve_bytes(self) -> int:
        """What the end of the file needs (see the module docstring), kept free after every
        write until `close` writes it."""
        if self._finishing:
            return 0
        n = max(len(self._state.channels), 1)
        summary = (self._summary_bytes + self._chunks * (80 + 10 * n)
                   + 400 + 10 * n)  # statistics, summary offsets, data end, footer, magic
        bag_yaml = 1536 + 1024 * n  # the rosbag2 record; as much again for metadata.yaml
        return summary + 2 * bag_yaml + 4 * 4096 + 16384 + self.reserve_extra

    def _commit(self) -> None:
        """Everything the writer was given is in the file now (no open chunk): mark it."""
        self._mark_pos = self._file.pos
        self._marks.messages()
        self._marks.records()
        self._committed = {cid: (c.count, c.first_log_time, c.last_log_time)
                           for cid, c in self._state.by_id.items()}
        self._committed_messages = self._messages

    def _io(self, func: Any, *args: Any, **kwargs: Any) -> Any:
        if self._failed is not None:
            raise RecorderError(self._failed)
        if self._closed:
            msg = f"{self.path} is already closed"
            raise RecorderError(msg)
        try:
            return func(*args, **kwargs)
        except OSError as exc:
            self._fail(exc)
            assert self._failed is not None
            raise RecorderError(self._failed) from None

    def _fail(self, exc: OSError) -> None:
        """Stop after the write error ``exc``: cut the file back to the last complete write,
        roll the summary state back to it (the messages not written are dropped)."""
        cause = exc.strerror or str(exc)
        self.failure = f"{cause} ({self.path})"
        self._file.truncate(self._mark_pos)
        self._consistent = self._marks.restore()
        self.dropped = self._messages - self._committed_messages
        self._messages = self._committed_messages
        for cid, (count, first, last) in self._committed.items():
            c = self._state.by_id[cid]
            c.count, c.first_log_time, c.last_log_time = count, first, last
        for cid in set(self._state.by_id) - set(self._committed):
            self._state.by_id[cid].count = 0
        full = exc.errno in DISK_FULL
        if self._consistent and not self._finishing:
            self._failed = (f"writing {self.path} stopped after {self._messages} messages: "
                            f"{cause}; the file keeps them (complete once closed)")
        else:
            self._failed = (
                f"{'finalizing' if self._finishing else 'writing'} {self.path} failed after "
                f"{self._messages} messages: "
                f"{'the disk is full' if full and exc.errno == errno.ENOSPC else cause}. "
                "The file is incomplete (no summary); `blade record --recover "
                f"{self.path}` salvages its completed chunks"
            )

    @property
    def channels(self) -> list[ChannelStats]:
        """Per-channel statistics, in registration order."""
        return list(self._state.channels.values())

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._messages

    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos_profiles: list[dict[str, Any]],
        *,
        definition: str | None = None,
        topic_type_hash: str | None = None,
    ) -> ChannelStats:
        """Register a topic (schema + channel); returns its stats record (with channel_id).

        Args:
            topic: Resolved topic name.
            type_name: ROS type ``pkg/msg/Type``.
            qos_profiles: Offered QoS profiles (rosbag2 v9 dicts).
            definition: Schema text; default: built from the installed ``.msg`` files.
            topic_type_hash: RIHS01 hash; default: the installed type description's.

        Raises:
            FileNotFoundError: The type's definition is not installed.
            RecorderError: The topic is already registered, or writing failed.
        """
        self.sync()
        if topic in self._state.channels:
            msg = f"topic {topic} is registered twice"
            raise RecorderError(msg)
        schema_id = self._state.schemas.get(type_name)
        if schema_id is None:
            text = (full_definition(type_name) if definition is None else definition).encode()
            schema_id = self._chunked(
                self._writer.register_schema, name=type_name, encoding="ros2msg", data=text)
            self._state.schemas[type_name] = schema_id
            self._summary_bytes += 40 + len(type_name) + len(text)
        th = type_hash(type_name) if topic_type_hash is None else topic_type_hash
        metadata = {"offered_qos_profiles": qos_yaml(qos_profiles), "topic_type_hash": th}
        channel_id = self._chunked(
            self._writer.register_channel,
            topic=topic,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata=metadata,
        )
        self._summary_bytes += 40 + len(topic) + sum(8 + len(k) + len(v)
                                                      for k, v in metadata.items())
        stats = ChannelStats(topic, type_name, th, qos_profiles, channel_id)
        self._state.channels[topic] = stats
        self._state.by_id[channel_id] = stats
        return stats

    def write(self, stats: ChannelStats, data: bytes, log_time: int, publish_time: int) -> None:
        """Append one serialized message to its channel (background mode: queue it).

        Raises:
            RecorderError: writing failed, now or before (`stopped`), or `finishing` began.
        """
        if self._finishing:
            raise RecorderError(self._stop_message())
        if self._queue is None:
            self._write(stats, data, log_time, publish_time)
            return
        self._enqueue((stats, data, log_time, publish_time))

    def _enqueue(self, item: tuple[Any, ...]) -> None:
        if self._failed is not None:
            raise RecorderError(self._failed)
        assert self._queue is not None
        with self._lock:
            self._pending += 1
            self._idle.clear()
        self._queue.put(item)

    def _chunked(self, func: Any, **kwargs: Any) -> Any:
        """Call ``func`` of the mcap writer that adds to the open chunk (a message, schema or
        channel), which writes the chunk when it is full: then everything is in the file."""
        pos = self._file.pos
        out = self._io(func, **kwargs)
        if self._file.pos != pos:
            self._chunks += 1
            self._commit()
        return out

    def _write(self, stats: ChannelStats, data: bytes, log_time: int, publish_time: int
               ) -> None:
        pos = self._file.pos
        self._io(
            self._writer.add_message,
            channel_id=stats.channel_id,
            log_time=log_time,
            publish_time=publish_time,
            data=data,
            sequence=0,
        )
        self._messages += 1
        if stats.count == 0 or log_time < stats.first_log_time:
            stats.first_log_time = log_time
        stats.last_log_time = max(log_time, stats.last_log_time)
        stats.count += 1
        if self._file.pos != pos:  # the chunk (this message its last) is written
            self._chunks += 1
            self._commit()

    def _record_written(self) -> None:
        """A metadata or attachment record is in the file (the open chunk may not be)."""
        self._mark_pos = self._file.pos
        self._marks.records()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside chunks, so it survives a crash once written)."""
        self.sync()
        self._io(self._writer.add_metadata, name=name, data=data)
        self._summary_bytes += 40 + len(name)
        self._record_written()

    def add_attachment(self, name: str, data: bytes, media_type: str, log_time: int) -> None:
        """Write an attachment record (e.g. the blade file)."""
        self.sync()
        self._io(
            self._writer.add_attachment,
            create_time=log_time, log_time=log_time, name=name, media_type=media_type, data=data,
        )
        self._summary_bytes += 80 + len(name) + len(media_type)
        self._record_written()

    def flush(self) -> None:
        """Close the chunk in progress, write it with its message indexes, and flush the Python
        file object to the OS (background mode: queued behind the messages).

        This bounds what a SIGKILL of the writing process loses to the messages written since
        the last flush: once flushed, the bytes are in the kernel's page cache, which outlives
        the process. There is deliberately no fsync: it would only protect against a kernel
        crash or power loss (the kernel writes dirty pages back within seconds anyway), at
        the cost of a disk round trip per flush.

        Raises:
            RecorderError: Writing failed (or had failed before).
        """
        if self._finishing:
            raise RecorderError(self._stop_message())
        if self._queue is not None:
            self._enqueue(())
            return
        self._flush_now()

    def _stop_message(self) -> str:
        if self.failure is not None:
            return (f"writing {self.path} stopped after {self._messages} messages: "
                    f"{self.failure}; the file keeps them")
        return f"{self.path} is being finalized: no more messages"

    def _flush_now(self) -> None:
        pos = self._file.pos
        self._io(self._writer.flush)  # mcap: ends the chunk, writes it, flushes the stream
        if self._file.pos != pos:
            self._chunks += 1
        self._commit()

    @property
    def stopped(self) -> bool:
        """The writer stopped on a write error (`failure`); `close` finalizes what it wrote."""
        return self._failed is not None

    def finishing(self) -> None:
        """The caller writes its closing records now (`add_metadata`, then `close`): the
        space reserved for the end of the file may be used from here on, also after a write
        error stopped the writer (no message is taken any more)."""
        self.sync()
        self._finishing = True
        if self._failed is not None and self._consistent:
            self._failed = None  # `failure` keeps why it stopped: `write` refuses

    def close(self, custom_data: dict[str, str] | None = None) -> None:
        """Write the ``rosbag2`` metadata record and the summary, then close the file.

        After a write error that stopped the writer (`stopped`), the file is finalized with
        what was written before it (`failure` says why it stopped): that is no error.

        Args:
            custom_data: rosbag2 ``custom_data`` entries.

        Raises:
            RecorderError: Finalizing failed (the file is then incomplete: the message names
                it and ``blade record --recover``), or the writer had failed before in a way
                that leaves no complete file.
        """
        if self._closed:
            return
        self.sync()
        if self._queue is not None:
            self._queue.put(None)
            assert self._thread is not None
            self._thread.join()
            self._queue = None
        self.finishing()
        error = self._failed  # set only when the file cannot be finalized
        try:
            if error is None:
                meta = rosbag2_metadata_yaml(
                    self.channels, self.path.name, self.compression, custom_data or {}
                )
                self._io(self._writer.add_metadata, name="rosbag2",
                         data={"serialized_metadata": meta})
                self._io(self._writer.finish)
                self._io(os.fsync, self._file.fileno())
        except RecorderError as exc:
            error = str(exc)
        finally:
            self._closed = True
            try:
                self._file.close()
            except OSError as exc:
                error = error or f"closing {self.path} failed: {exc.strerror or exc}"
        if error is None and self.bag_dir is not None:
            try:  # after the MCAP file gave back its unused reserve
                self._write_bag_metadata(meta)
            except OSError as exc:
                error = (f"writing {self.bag_dir / BAG_METADATA} failed: {exc.strerror or exc}"
                         f" ({self.path} is complete: readers open the file itself)")
        if error is not None:
            self._failed = error
            raise RecorderError(error)


    def _write_bag_metadata(self, serialized: str) -> None:
        """The bag folder's ``metadata.yaml``: the same BagMetadata as the file's ``rosbag2``
        record, inside rosbag2's ``rosbag2_bagfile_information`` key (written after the MCAP
        file is complete, atomically)."""
        assert self.bag_dir is not None
        info = {"rosbag2_bagfile_information": yaml.safe_load(serialized)}
        tmp = self.bag_dir / (BAG_METADATA + ".tmp")
        try:
            with open(tmp, "w") as f:
                yaml.safe_dump(info, f, sort_keys=False)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.bag_dir / BAG_METADATA)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise


#: The loop topics `write_loop_series` writes: (topic, type), in channel order.
LOOP_SERIES_TOPICS = (
    ("/sensor_voltages", "msgs_schema/msg/SensorVoltages"),
    ("/disturbance", "msgs_schema/msg/Disturbance"),
    ("/actuator_command", "msgs_schema/msg/ActuatorCommand"),
    ("/plant_state", "msgs_schema/msg/PlantState"),
    ("/dither", "msgs_schema/msg/ActuatorCommand"),
)


def loop_definitions() -> dict[str, str]:
    """The installed definitions of the `LOOP_SERIES_TOPICS` types, by short type name
    (``SensorVoltages`` ...).

    Raises:
        FileNotFoundError: The msgs_schema definitions are not installed (tools/setup_ros.sh).
    """
    return {t.rsplit("/", 1)[1]: full_definition(t) for _, t in LOOP_SERIES_TOPICS}


def write_loop_series(
    path: Path,
    dt: float,
    us: Any,
    *,
    w: Any = None,
    ua: Any = None,
    node_states: Any = None,
    nodes: Sequence[int] = (),
    dither: Any = None,
    run_metadata: Mapping[str, str] | None = None,
    attachments: Mapping[str, bytes] | None = None,
    library: str = "blade_ros",
) -> Path:
    """Write time series of the loop topics as a rosbag2-layout MCAP, one message per step.

    For recordings that no ROS graph produced (direct-call loop runs, synthetic data, tests):
    step k is published at sim time k·dt (header stamp, log and publish time); the messages
    are encoded by `blade_ros.cdr.flat_encoder` from the installed definitions (string fields
    empty: no design digest, no authentication tag). The file is replaced if it exists.

    Args:
        path: Output file.
        dt: Sampling period (s).
        us: (n, n_sensors) sensor voltages -> ``/sensor_voltages``.
        w: (n, 6 n_elements) disturbance -> ``/disturbance`` (None: topic not written).
        ua: (n, n_actuators) actuator voltages -> ``/actuator_command`` (``ua_dot`` zero).
        node_states: (n, len(nodes), 12) [F, M, V, Omega] per node -> ``/plant_state``.
        nodes: The FE node numbers of ``node_states``.
        dither: (n, n_actuators) dither voltages -> ``/dither`` (``ua``; ``ua_dot`` its rate).
        run_metadata: The ``blade_run`` metadata record.
        attachments: Files to attach, name -> content.
        library: Library string of the MCAP header.

    Returns:
        ``path``.

    Raises:
        FileNotFoundError: The msgs_schema definitions are not installed (tools/setup_ros.sh).
        RecorderError: The file cannot be written.
    """
    import numpy as np

    from blade_ros import topics
    from blade_ros.cdr import flat_encoder, flat_fields

    series = {"/sensor_voltages": us, "/disturbance": w, "/actuator_command": ua,
              "/plant_state": node_states, "/dither": dither}
    defs = loop_definitions()
    flat = {name: flat_encoder(d) for name, d in defs.items()}
    odd = [name for name, e in flat.items() if e is None]
    if odd:
        msg = f"installed definitions of {', '.join(odd)} do not have the flat layout"
        raise ValueError(msg)

    def blank_strings(name: str) -> Any:
        """The encoder of ``name`` with its string fields empty unless given (``design``;
        ``auth``: no authentication outside a ROS graph)."""
        encode = flat[name]
        assert encode is not None
        blanks = {f: "" for t, f in flat_fields(defs[name]) or [] if t == "string"}
        return lambda m: encode({**blanks, **m})

    enc: dict[str, Any] = {name: blank_strings(name) for name in defs}
    out = BagWriter(Path(path), overwrite=True, library=library)
    qos = [topics.qos_settings(topics.QosKind.LOOP)]
    try:
        chans = {}
        for topic, type_name in LOOP_SERIES_TOPICS:
            name = type_name.rsplit("/", 1)[1]
            if series[topic] is not None:
                chans[topic] = out.add_topic(topic, type_name, qos, definition=defs[name],
                                             topic_type_hash="")
        out.add_metadata("blade_run", dict(run_metadata or {}))
        for att_name, data in (attachments or {}).items():
            out.add_attachment(att_name, data, "application/octet-stream", 0)
        n_el = 0 if w is None else w.shape[1] // 6
        ua_dot = None if ua is None else np.zeros(ua.shape[1])
        node_list = list(nodes)
        d_rate = None if dither is None else np.diff(dither, axis=0, prepend=0.0) / dt
        for k in range(us.shape[0]):
            t_ns = round(k * dt * 1e9)
            header = {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
                      "frame_id": ""}
            out.write(chans["/sensor_voltages"],
                      enc["SensorVoltages"]({"header": header, "k": k, "us": us[k], "applied_k": -1,
                                              "applied_ua_dot": () if ua_dot is None else ua_dot,
                                              "design": ""}),
                      t_ns, t_ns)
            if w is not None:
                out.write(chans["/disturbance"], enc["Disturbance"](
                    {"header": header, "k": k, "n_elements": n_el, "w": w[k], "design": ""}),
                    t_ns, t_ns)
            if ua is not None:
                out.write(chans["/actuator_command"], enc["ActuatorCommand"](
                    {"header": header, "k": k, "ua_dot": ua_dot, "ua": ua[k], "design": ""}),
                    t_ns, t_ns)
            if d_rate is not None:
                out.write(chans["/dither"], enc["ActuatorCommand"](
                    {"header": header, "k": k, "ua_dot": d_rate[k], "ua": dither[k],
                     "design": ""}), t_ns, t_ns)
            if node_states is not None:
                x = node_states[k]
                out.write(chans["/plant_state"], enc["PlantState"](
                    {"header": header, "k": k, "nodes": node_list, "f": x[:, 0:3],
                     "m": x[:, 3:6], "v": x[:, 6:9], "omega": x[:, 9:12], "design": ""}),
                    t_ns, t_ns)
    finally:
        out.close()
    return Path(path)

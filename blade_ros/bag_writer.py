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
"""

from __future__ import annotations

import errno
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer

from blade_ros.bag_folder import (
    BAG_METADATA,
    ChannelStats,
    bag_layout,
    qos_yaml,
    rosbag2_metadata_yaml,
)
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

    Raises:
        RecorderError: The file cannot be created or its header cannot be written.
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
        self._messages = 0
        self._failed: str | None = None
        self._closed = False
        self._state = _State()
        if self.bag_dir is not None:
            self._make_bag_dir(self.bag_dir, overwrite)
        self._file = self._open(self.path, overwrite)
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
            enable_crcs=True,
        )
        self._io(self._writer.start, profile="ros2", library=library)
        self._io(self._file.flush)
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
    def _open(path: Path, overwrite: bool) -> IO[bytes]:
        parent = path.parent if str(path.parent) else Path()
        if not parent.is_dir():
            msg = f"cannot create {path}: directory {parent} does not exist"
            raise RecorderError(msg)
        if path.is_dir():
            msg = f"cannot create {path}: it is a directory"
            raise RecorderError(msg)
        try:
            return open(path, "wb" if overwrite else "xb")  # closed in close()
        except FileExistsError:
            msg = f"output {path} already exists (choose another name or overwrite it)"
            raise RecorderError(msg) from None
        except OSError as exc:
            msg = f"cannot create {path}: {exc.strerror or exc}"
            raise RecorderError(msg) from None

    def _io(self, func: Any, *args: Any, **kwargs: Any) -> Any:
        if self._failed is not None:
            raise RecorderError(self._failed)
        if self._closed:
            msg = f"{self.path} is already closed"
            raise RecorderError(msg)
        try:
            return func(*args, **kwargs)
        except OSError as exc:
            what = "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
            self._failed = (
                f"writing {self.path} failed after {self._messages} messages: {what}. "
                "The file is incomplete (no summary); `blade record --recover "
                f"{self.path}` salvages its completed chunks"
            )
            raise RecorderError(self._failed) from None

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
            text = full_definition(type_name) if definition is None else definition
            schema_id = self._io(
                self._writer.register_schema, name=type_name, encoding="ros2msg",
                data=text.encode(),
            )
            self._state.schemas[type_name] = schema_id
        th = type_hash(type_name) if topic_type_hash is None else topic_type_hash
        channel_id = self._io(
            self._writer.register_channel,
            topic=topic,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata={"offered_qos_profiles": qos_yaml(qos_profiles), "topic_type_hash": th},
        )
        stats = ChannelStats(topic, type_name, th, qos_profiles, channel_id)
        self._state.channels[topic] = stats
        self._state.by_id[channel_id] = stats
        return stats

    def write(self, stats: ChannelStats, data: bytes, log_time: int, publish_time: int) -> None:
        """Append one serialized message to its channel (background mode: queue it)."""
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

    def _write(self, stats: ChannelStats, data: bytes, log_time: int, publish_time: int
               ) -> None:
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

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside chunks, so it survives a crash once written)."""
        self.sync()
        self._io(self._writer.add_metadata, name=name, data=data)
        self._io(self._file.flush)

    def add_attachment(self, name: str, data: bytes, media_type: str, log_time: int) -> None:
        """Write an attachment record (e.g. the blade file)."""
        self.sync()
        self._io(
            self._writer.add_attachment,
            create_time=log_time, log_time=log_time, name=name, media_type=media_type, data=data,
        )
        self._io(self._file.flush)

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
        if self._queue is not None:
            self._enqueue(())
            return
        self._flush_now()

    def _flush_now(self) -> None:
        self._io(self._writer.flush)  # mcap: ends the chunk, writes it, flushes the stream
        self._io(self._file.flush)  # explicit, whatever the mcap version does

    def close(self, custom_data: dict[str, str] | None = None) -> None:
        """Write the ``rosbag2`` metadata record and the summary, then close the file.

        Args:
            custom_data: rosbag2 ``custom_data`` entries.

        Raises:
            RecorderError: Finalizing failed (the file is then incomplete) or the writer
                had failed before.
        """
        if self._closed:
            return
        self.sync()
        if self._queue is not None:
            self._queue.put(None)
            assert self._thread is not None
            self._thread.join()
            self._queue = None
        try:
            if self._failed is None:
                meta = rosbag2_metadata_yaml(
                    self.channels, self.path.name, self.compression, custom_data or {}
                )
                self._io(self._writer.add_metadata, name="rosbag2",
                         data={"serialized_metadata": meta})
                self._io(self._writer.finish)
                self._io(self._file.flush)
                self._io(os.fsync, self._file.fileno())
                if self.bag_dir is not None:
                    self._io(self._write_bag_metadata, meta)
        finally:
            self._closed = True
            try:
                self._file.close()
            except OSError as exc:
                if self._failed is None:
                    self._failed = f"closing {self.path} failed: {exc.strerror or exc}"
        if self._failed is not None:
            raise RecorderError(self._failed)


    def _write_bag_metadata(self, serialized: str) -> None:
        """The bag folder's ``metadata.yaml``: the same BagMetadata as the file's ``rosbag2``
        record, inside rosbag2's ``rosbag2_bagfile_information`` key (written after the MCAP
        file is complete, atomically)."""
        assert self.bag_dir is not None
        info = {"rosbag2_bagfile_information": yaml.safe_load(serialized)}
        tmp = self.bag_dir / (BAG_METADATA + ".tmp")
        with open(tmp, "w") as f:
            yaml.safe_dump(info, f, sort_keys=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.bag_dir / BAG_METADATA)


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

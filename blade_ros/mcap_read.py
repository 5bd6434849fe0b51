"""Read recordings of the loop topics (any rosbag2-layout MCAP, complete or truncated).

Message definitions come from the file itself (its ``ros2msg`` schemas), so a recording made
by another build, by ``ros2 bag record`` or by this project's recorder reads the same way, and no
ROS installation is needed: decoding uses ``mcap_ros2`` (its public ``DecoderFactory``), or, in
`Recording.values`, the flat-layout decoder of `blade_ros.cdr` for the loop messages.

A complete file (with a summary) is read through its indexes (``mcap.reader.SeekingReader``):
topics from the summary, messages chunk by chunk, metadata and attachments by their index.

A file whose writer was killed (SIGKILL, power loss) has no summary and no footer; `Recording`
then reads it as a stream and stops at the first incomplete record, so every completed chunk
is returned (`Recording.complete` is False and `Recording.truncation` says where reading
stopped). Opening such a file logs one warning, `Recording.recover_hint`, naming the file and
the fix: ``blade record --recover FILE`` (`recover`) rewrites it as a complete one, which the
indexed readers need (rosbags, mcap_ros2, ``mcap info``: "File end magic is invalid"). Every
error this module raises about an incomplete file names the file; those the rewrite cures
say so with that command.

Example (offline analysis)::

    rec = Recording("run.mcap")
    for m, msg in rec.decoded(["/sensor_voltages"]):
        print(m.log_time, msg.k, list(msg.us))

This module and `blade_ros.bag` are the only ones that open MCAP files.
"""

from __future__ import annotations

import json
import logging
import re
import shlex
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding

from blade_ros.cdr import flat_decoder
from blade_ros.errors import McapReadError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["RecordedMessage", "RecordedTopic", "Recording", "recover", "recover_command"]

_log = logging.getLogger(__name__)
#: The 8 bytes an MCAP file starts and (once finished) ends with.
_MAGIC = b"\x89MCAP0\r\n"
_READ_ERRORS = (McapError, EOFError, ValueError, struct.error)


def recover_command(path: str | Path) -> str:
    """The command that rewrites recording ``path`` as a complete file (shell-quoted)."""
    return f"blade record --recover {shlex.quote(str(path))}"


@dataclass(frozen=True)
class RecordedTopic:
    """A channel of a recording.

    Attributes:
        topic: Topic name.
        type_name: ROS type (schema name), ``pkg/msg/Type``.
        definition: The schema text (concatenated ``.msg`` definitions).
        type_hash: ``topic_type_hash`` channel metadata ("" if absent).
        qos_profiles: ``offered_qos_profiles`` parsed (empty if absent).
        message_encoding: The channel's message encoding (``cdr`` for ROS 2).
    """

    topic: str
    type_name: str
    definition: str
    type_hash: str
    qos_profiles: list[dict[str, Any]]
    message_encoding: str = "cdr"


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded message (still serialized).

    Attributes:
        topic: Topic name.
        type_name: ROS type.
        log_time: Receive time (ns since the epoch).
        publish_time: Send time (ns).
        data: Serialized CDR bytes.
    """

    topic: str
    type_name: str
    log_time: int
    publish_time: int
    data: bytes


class Recording:
    """A recording on disk, read lazily.

    Args:
        path: The ``.mcap`` file.
        quiet: Do not log `recover_hint` when the file is incomplete (`recover` itself).

    Attributes:
        path: The file.
        complete: Whether it has a readable summary (False: read as a stream, see
            `truncation`).
        truncation: Why the file is incomplete and, once read, where reading stopped (None
            for a complete file).

    Raises:
        McapReadError: The file does not exist, is empty, not MCAP, cut inside its header, or
            has no ``ros2`` profile.
    """

    def __init__(self, path: str | Path, *, quiet: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            msg = f"recording {self.path} does not exist or is not a file"
            raise McapReadError(msg)
        self.truncation: str | None = None
        with self.path.open("rb") as f:
            head = f.read(len(_MAGIC))
            size = f.seek(0, 2)
            f.seek(max(0, size - len(_MAGIC)))
            finished = size >= 2 * len(_MAGIC) and f.read() == _MAGIC
            f.seek(0)
            if not head:
                msg = (f"{self.path} is empty: its writer stopped before the MCAP header "
                       "(nothing to recover)")
                raise McapReadError(msg)
            if not _MAGIC.startswith(head):
                msg = f"{self.path} is not an MCAP file (it does not start with the MCAP magic)"
                raise McapReadError(msg)
            try:
                reader = SeekingReader(f)
                header = reader.get_header()
            except _READ_ERRORS as exc:
                if finished:
                    msg = f"{self.path} is not an MCAP file ({type(exc).__name__}: {exc})"
                else:
                    msg = (f"{self.path} ends inside its MCAP header: its writer was killed "
                           "as it started (nothing to recover)")
                raise McapReadError(msg) from None
            if header.profile != "ros2":
                msg = f"{self.path} has MCAP profile {header.profile!r}, expected 'ros2'"
                raise McapReadError(msg)
            summary = None
            if not finished:
                self.truncation = "no footer: its writer was killed or did not finish"
            else:
                try:
                    summary = reader.get_summary()
                except _READ_ERRORS as exc:
                    self.truncation = f"no readable summary ({type(exc).__name__}: {exc})"
        self.complete = summary is not None
        self._summary = summary
        if summary is None and self.truncation is None:
            self.truncation = "no summary section"
        self._missing = self.truncation  # what the file lacks (truncation adds where it ends)
        self._topics: dict[str, RecordedTopic] | None = None
        if not self.complete and not quiet:
            _log.warning("%s", self.recover_hint)

    @property
    def recover_hint(self) -> str | None:
        """One line for an incomplete file: the file, what is missing, and the command that
        rewrites it as a complete one (`recover_command`); None for a complete file."""
        if self.complete:
            return None
        return (f"{self.path} is incomplete ({self.truncation}); run "
                f"`{recover_command(self.path)}` to rewrite it as a complete file (rosbags and "
                "other indexed readers need one; blade_ros reads its completed chunks)")

    def _records(self) -> Iterator[Any]:
        """Every record in file order; stops quietly at a truncated tail (noted in truncation)."""
        with self.path.open("rb") as f:
            reader = StreamReader(f, skip_magic=False)
            it = iter(reader.records)
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    return
                except _READ_ERRORS as exc:
                    # A record cut short raises one of these from the stream parser.
                    if self.complete:
                        msg = f"{self.path} is corrupt: {type(exc).__name__}: {exc}"
                        raise McapReadError(msg) from None
                    self.truncation = (f"{self._missing}; reading stopped at an incomplete "
                                       f"record ({type(exc).__name__})")
                    return
                yield record

    def _topic(self, channel: Channel, schemas: dict[int, Schema]) -> RecordedTopic:
        schema = schemas.get(channel.schema_id)
        if schema is None:
            msg = f"{self.path}: channel {channel.topic} refers to an unknown schema"
            raise McapReadError(msg)
        qos_text = channel.metadata.get("offered_qos_profiles", "")
        qos = yaml.safe_load(qos_text) if qos_text else []
        return RecordedTopic(
            topic=channel.topic,
            type_name=schema.name,
            definition=schema.data.decode(),
            type_hash=channel.metadata.get("topic_type_hash", ""),
            qos_profiles=list(qos or []),
            message_encoding=channel.message_encoding,
        )

    def _scan(self) -> Iterator[tuple[Any, dict[int, RecordedTopic]]]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, RecordedTopic] = {}
        for record in self._records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = self._topic(record, schemas)
            yield record, channels

    def topics(self) -> dict[str, RecordedTopic]:
        """The recorded topics by name (from the summary when the file is complete)."""
        if self._topics is None:
            found: dict[str, RecordedTopic] = {}
            if self._summary is not None:
                for ch in self._summary.channels.values():
                    found.setdefault(ch.topic, self._topic(ch, self._summary.schemas))
            else:
                for _, channels in self._scan():
                    for t in channels.values():
                        found.setdefault(t.topic, t)
            self._topics = found
        return dict(self._topics)

    def _indexed(self, topics: Iterable[str] | None
                 ) -> Iterator[tuple[RecordedTopic, McapMessage]]:
        """(topic, message record) of a complete file, chunk by chunk in file order."""
        assert self._summary is not None
        by_id = {cid: self._topic(ch, self._summary.schemas)
                 for cid, ch in self._summary.channels.items()}
        wanted = None if topics is None else list(topics)
        try:
            with self.path.open("rb") as f:
                reader = SeekingReader(f)
                for _, channel, record in reader.iter_messages(topics=wanted,
                                                               log_time_order=False):
                    yield by_id[channel.id], record
        except (McapError, EOFError, ValueError, struct.error, KeyError) as exc:
            msg = f"{self.path} is corrupt: {type(exc).__name__}: {exc}"
            raise McapReadError(msg) from None

    def _streamed(self, topics: Iterable[str] | None
                  ) -> Iterator[tuple[RecordedTopic, McapMessage]]:
        """(topic, message record) of any file, read as a stream (stops at a truncation)."""
        wanted = None if topics is None else set(topics)
        for record, channels in self._scan():
            if not isinstance(record, McapMessage):
                continue
            ch = channels.get(record.channel_id)
            if ch is None:
                msg = f"{self.path}: message on unknown channel {record.channel_id}"
                raise McapReadError(msg)
            if wanted is not None and ch.topic not in wanted:
                continue
            yield ch, record

    def _records_of(self, topics: Iterable[str] | None
                    ) -> Iterator[tuple[RecordedTopic, McapMessage]]:
        return self._indexed(topics) if self._summary is not None else self._streamed(topics)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """The messages in file (= receive) order, optionally only of ``topics``."""
        for ch, record in self._records_of(topics):
            yield RecordedMessage(
                ch.topic, ch.type_name, record.log_time, record.publish_time, record.data
            )

    def _decoder(self, topic: RecordedTopic) -> Callable[[bytes], Any]:
        """mcap_ros2's decoder of ``topic``'s type, from the definition in the file."""
        from mcap_ros2.decoder import DecoderFactory

        schema = Schema(id=0, name=topic.type_name, encoding=SchemaEncoding.ROS2,
                        data=topic.definition.encode())
        decoder = DecoderFactory().decoder_for(topic.message_encoding, schema)
        if decoder is None:
            msg = (f"{self.path}: topic {topic.topic} has message encoding "
                   f"{topic.message_encoding!r}, not {MessageEncoding.CDR!r}")
            raise McapReadError(msg)
        return decoder

    def decoded(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[RecordedMessage, Any]]:
        """Messages with their decoded value (attribute access, e.g. ``msg.us``).

        Decoding uses mcap_ros2 with the definitions stored in the file.
        """
        decoders: dict[str, Callable[[bytes], Any]] = {}
        for m in self.messages(topics):
            dec = decoders.get(m.type_name)
            if dec is None:
                dec = decoders[m.type_name] = self._decoder(self.topics()[m.topic])
            yield m, dec(m.data)

    def values(self, topics: Iterable[str], *, flat: bool = True) -> Iterator[tuple[str, Any]]:
        """(topic, decoded message) in file order: the fast path of the offline analysis.

        A topic whose definition has the flat layout of the loop messages
        (`blade_ros.cdr.flat_fields`) is decoded by `blade_ros.cdr.flat_decoder` (arrays as
        numpy arrays), any other topic — or a message the flat decoder refuses — by mcap_ros2.

        Args:
            topics: The topics to read.
            flat: Use the flat decoder where it applies (False: mcap_ros2 for every message;
                bench/bench_decode.py compares the two).
        """
        wanted = list(topics)
        info = self.topics()
        fast: dict[str, Callable[[bytes], Any] | None] = {
            t: flat_decoder(info[t].definition) if flat and t in info else None for t in wanted}
        slow: dict[str, Callable[[bytes], Any]] = {}
        for ch, record in self._records_of(wanted):
            dec = fast.get(ch.topic)
            if dec is not None:
                try:
                    yield ch.topic, dec(record.data)
                    continue
                except (ValueError, struct.error):
                    fast[ch.topic] = None
            ros2 = slow.get(ch.topic)
            if ros2 is None:
                ros2 = slow[ch.topic] = self._decoder(ch)
            yield ch.topic, ros2(record.data)

    def series(self, topic: str) -> dict[str, np.ndarray[Any, Any]]:
        """One topic as arrays over its messages (the project's time-series convention).

        Returns ``log_time`` and ``publish_time`` (ns, int64), ``stamp`` (header stamp in s)
        when the type has a header, and one array per numeric field: scalars as ``(n,)``,
        arrays as ``(n, length)`` — or ``(n, rows, cols)`` when the topic table gives the field
        a ``(rows, cols)`` layout (e.g. Disturbance ``w``: ``(n, n_elements, 6)``). Rows are in
        receive order.

        Raises:
            McapReadError: The topic is not recorded, or an array field changes length.
        """
        import numpy as np

        from blade_ros import topics as topic_table

        if topic not in self.topics():
            msg = f"{self.path} has no topic {topic}; it has {', '.join(sorted(self.topics()))}"
            raise McapReadError(msg)
        spec = topic_table.by_resolved_name(topic)
        cols: dict[str, int] = {}
        for name, layout in (spec.layout.items() if spec else ()):
            m = re.match(r"^\(\w+, (\d+)\)", layout)
            if m:
                cols[name] = int(m.group(1))
        rows: dict[str, list[Any]] = {"log_time": [], "publish_time": []}
        for rm, msg_obj in self.decoded([topic]):
            rows["log_time"].append(rm.log_time)
            rows["publish_time"].append(rm.publish_time)
            for field in msg_obj.__slots__:
                value = getattr(msg_obj, field)
                if field == "header":
                    rows.setdefault("stamp", []).append(
                        value.stamp.sec + value.stamp.nanosec * 1e-9)
                elif isinstance(value, (int, float)) or (
                        isinstance(value, (list, tuple)) and all(
                            isinstance(v, (int, float)) for v in value)):
                    rows.setdefault(field, []).append(value)
        out: dict[str, np.ndarray[Any, Any]] = {}
        for field, values in rows.items():
            try:
                arr = np.asarray(values)
            except ValueError:
                msg = f"{topic}.{field} changes length between messages"
                raise McapReadError(msg) from None
            if field in ("log_time", "publish_time"):
                arr = arr.astype(np.int64)
            if field in cols and arr.ndim == 2:
                arr = arr.reshape(arr.shape[0], -1, cols[field])
            out[field] = arr
        return out

    def _by_index(self, what: str) -> list[Any]:
        """The metadata or attachment records of a complete file, through their indexes."""
        try:
            with self.path.open("rb") as f:
                reader = SeekingReader(f)
                return list(reader.iter_metadata() if what == "metadata"
                            else reader.iter_attachments())
        except (McapError, EOFError, ValueError, struct.error) as exc:
            msg = f"{self.path} is corrupt: {type(exc).__name__}: {exc}"
            raise McapReadError(msg) from None

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        if self._summary is not None:
            return {r.name: dict(r.metadata) for r in self._by_index("metadata")}
        return {r.name: dict(r.metadata) for r, _ in self._scan() if isinstance(r, Metadata)}

    def attachments(self) -> dict[str, tuple[str, bytes]]:
        """Attachments by name: (media type, data)."""
        if self._summary is not None:
            return {r.name: (r.media_type, r.data) for r in self._by_index("attachments")}
        return {
            r.name: (r.media_type, r.data) for r, _ in self._scan() if isinstance(r, Attachment)
        }

    def counters(self) -> dict[str, dict[str, int]]:
        """The recorder's per-topic counters (received, gaps, out_of_order, repeats,
        undecodable)."""
        meta = self.metadata().get("blade_recorder")
        if meta is None:
            why = ("it is incomplete: its recorder was killed" if not self.complete
                   else "its recorder did not finalize it, or it is not a blade recording")
            msg = (f"{self.path} has no blade_recorder record ({why}); run "
                   f"`{recover_command(self.path)}` to recompute the counters from its messages")
            raise McapReadError(msg)
        counters: dict[str, dict[str, int]] = json.loads(meta["counters"])
        return counters


def recover(src: str | Path, dst: str | Path, *, overwrite: bool = False) -> dict[str, int]:
    """Rewrite a (possibly truncated) recording as a complete, finalized file.

    Every readable message, metadata record and attachment of ``src`` is copied; the recorder
    counters are recomputed from the messages (received and step gaps) and stored with a
    ``blade_recover`` record that names the source and where reading stopped.

    Args:
        src: The damaged recording.
        dst: The new file (must not exist unless ``overwrite``).
        overwrite: Replace ``dst``.

    Returns:
        Messages copied per topic.

    Raises:
        McapReadError: ``src`` cannot be read.
        RecorderError: ``dst`` cannot be written, or is ``src`` itself.
    """
    from blade_ros.bag import BagWriter
    from blade_ros.cdr import CdrError, stamp_and_step
    from blade_ros.counters import TopicCounter
    from blade_ros.errors import RecorderError

    rec = Recording(src, quiet=True)
    if Path(dst).resolve() == rec.path.resolve():
        msg = f"{dst}: the recovered file cannot replace its source {src}; choose another -o"
        raise RecorderError(msg)
    out = BagWriter(Path(dst), overwrite=overwrite, library="blade_ros.recover")
    stats: dict[str, Any] = {}
    counters: dict[str, TopicCounter] = {}
    try:
        for record, channels in rec._scan():
            if isinstance(record, Metadata) and record.name not in ("rosbag2", "blade_recorder"):
                out.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Attachment):
                out.add_attachment(record.name, record.data, record.media_type, record.log_time)
            elif isinstance(record, McapMessage):
                ch = channels.get(record.channel_id)
                if ch is None:
                    msg = f"{rec.path}: message on unknown channel {record.channel_id}"
                    raise McapReadError(msg)
                st = stats.get(ch.topic)
                if st is None:
                    st = out.add_topic(
                        ch.topic, ch.type_name, ch.qos_profiles or [],
                        definition=ch.definition, topic_type_hash=ch.type_hash,
                    )
                    stats[ch.topic] = st
                    counters[ch.topic] = TopicCounter()
                counter = counters[ch.topic]
                counter.received += 1
                if ch.type_name.startswith("msgs_schema/msg/"):
                    try:
                        counter.step(stamp_and_step(record.data)[1])
                    except CdrError:
                        counter.undecodable += 1
                out.write(st, record.data, record.log_time, record.publish_time)
        summary = {t: c.as_dict() for t, c in counters.items()}
        out.add_metadata("blade_recorder", {"counters": json.dumps(summary),
                                            "recovered": "true"})
        out.add_metadata("blade_recover", {
            "source": str(rec.path), "source_complete": str(rec.complete).lower(),
            "truncation": rec.truncation or "",
        })
    finally:
        out.close()
    return {t: c.received for t, c in counters.items()}

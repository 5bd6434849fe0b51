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

A damaged file (bytes overwritten, not just cut short) is refused with one `McapReadError`,
``FILE: not a readable MCAP recording (what failed, and at which byte)``, never a parser's own
exception: chunks and attachments are checked against their CRCs, the summary against the
footer's (a summary that fails it is not used: the file is then read as a stream, as an
incomplete one). A record that runs past the end of the file is a truncation in a file
without a footer, damage in one with. `recover` keeps what precedes the damage: it stops at
the first chunk that fails its CRC or record it cannot parse (so the messages it keeps have
no hole), and leaves out an attachment that fails its CRC (both noted in its
``blade_recover`` record and logged).

Example (offline analysis)::

    rec = Recording("run.mcap")
    for m, msg in rec.decoded(["/sensor_voltages"]):
        print(m.log_time, msg.k, list(msg.us))

This module and `blade_ros.bag_writer` are the only ones that open MCAP files.
"""

from __future__ import annotations

import json
import logging
import re
import shlex
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding

from blade_ros.bag_folder import resolve_bag
from blade_ros.cdr import flat_decoder
from blade_ros.errors import McapReadError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["RecordedMessage", "RecordedTopic", "Recording", "recover_command"]

_log = logging.getLogger(__name__)
#: The 8 bytes an MCAP file starts and (once finished) ends with.
_MAGIC = b"\x89MCAP0\r\n"
#: Opcode (1 byte) and length (8) in front of every record.
_PREFIX = 9
#: The Footer record (prefix, summary start, summary offset start, summary CRC).
_FOOTER_SIZE = _PREFIX + 20
_OPCODES = frozenset(int(op) for op in Opcode)
#: What mcap (1.5, 1.6: ``mcap.data_stream``, ``records``, ``stream_reader``, ``reader``)
#: raises on bytes that are not a valid record, outside chunks: its own errors (``McapError``:
#: a read past the end, a bad magic, a record longer than its limit), a string that is not
#: UTF-8, a buffer too short for its field (``struct.error``), an absurd length
#: (``OverflowError``, ``MemoryError`` for the read it asks for). Those are what damaged
#: recordings raised, fuzzed here (bytes, bits and runs overwritten, cuts, record lengths
#: blown up; none, zstd and lz4 chunks), besides the chunk errors below.
_RECORD_ERRORS: tuple[type[BaseException], ...] = (
    McapError, UnicodeDecodeError, struct.error, OverflowError, MemoryError)
#: A zstd chunk whose compressed bytes are damaged fails to decompress before its CRC (of the
#: uncompressed records) can be checked.
_DECOMPRESS_ERRORS: tuple[type[BaseException], ...] = ()
try:
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap (its zstd support)
    pass
else:
    _DECOMPRESS_ERRORS = (ZstdError,)
#: ... and opening a chunk: its CRC (``CRCValidationError``), a failed decompression
#: (zstandard's ``ZstdError``; lz4.frame raises ``RuntimeError``).
_CHUNK_ERRORS: tuple[type[BaseException], ...] = (
    *_RECORD_ERRORS, CRCValidationError, *_DECOMPRESS_ERRORS, RuntimeError)
#: What mcap_ros2's decoder raises on bytes that do not fit the definition.
_DECODE_ERRORS = (ValueError, RuntimeError, struct.error, IndexError, KeyError, TypeError,
                  OverflowError, McapError)


def _cause(exc: BaseException) -> str:
    """``Type: message`` of ``exc`` on one line (shortened: a parser may quote whole buffers)."""
    if isinstance(exc, CRCValidationError):
        return (f"the {type(exc.record).__name__} fails its CRC (stored 0x{exc.expected:08x}, "
                f"computed 0x{exc.actual:08x})")
    text = " ".join(str(exc).split())
    if isinstance(exc, _DECOMPRESS_ERRORS):
        return f"a Chunk's compressed data is damaged: it does not decompress ({text[:120]})"
    if len(text) > 160:
        text = text[:157] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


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
        path: The recording: a rosbag2 bag folder (its MCAP file is read, `blade_ros.bag_writer.
            resolve_bag`) or the ``.mcap`` file.
        quiet: Do not log `recover_hint` when the file is incomplete (`recover` itself).

    Attributes:
        path: The MCAP file.
        complete: Whether it has a readable summary (False: read as a stream, see
            `truncation`).
        truncation: Why the file is incomplete and, once read, where reading stopped (None
            for a complete file).
        skipped: The damaged attachments `recover` left out.
        damage: Where `recover` stopped at a damaged record, or None.

    Raises:
        McapReadError: The file does not exist, is not a regular file, cannot be read, is
            empty, not MCAP, cut inside its header, has a damaged header, or has no ``ros2``
            profile; ``FILE: not a readable MCAP recording (why)``. Reading it later raises
            the same for damage found on the way (see the module docstring).
    """

    def __init__(self, path: str | Path, *, quiet: bool = False) -> None:
        self.path = Path(path)
        if not self.path.exists():
            msg = f"{self.path}: recording does not exist"
            raise McapReadError(msg)
        if self.path.is_dir():  # a rosbag2 bag folder: its MCAP file
            self.path = resolve_bag(self.path)
        if not self.path.is_file():
            what = "a directory" if self.path.is_dir() else "not a regular file"
            raise self._unreadable(f"it is {what}, not an .mcap file")
        self.truncation: str | None = None
        self.skipped: list[str] = []
        self.damage: str | None = None
        try:
            summary, finished = self._open()
        except OSError as exc:
            msg = f"{self.path}: cannot read it ({exc.strerror or exc})"
            raise McapReadError(msg) from None
        self.complete = summary is not None
        self._summary = summary
        if summary is None and self.truncation is None:
            self.truncation = ("no summary section" if finished else
                               "no footer: its writer was killed or did not finish")
        self._missing = self.truncation  # what the file lacks (truncation adds where it ends)
        self._topics: dict[str, RecordedTopic] | None = None
        if not self.complete and not quiet:
            _log.warning("%s", self.recover_hint)

    def _unreadable(self, what: str, *, salvageable: bool = False) -> McapReadError:
        """The error for a file that cannot be read: ``FILE: not a readable MCAP recording
        (what)``, naming `recover` when it would keep the rest (``salvageable``)."""
        fix = (f"; `{recover_command(self.path)}` keeps what it can read" if salvageable
               else "")
        return McapReadError(f"{self.path}: not a readable MCAP recording ({what}){fix}")

    def _open(self) -> tuple[Any, bool]:
        """Check magic and header, read the summary if the file has a sound one.

        Returns:
            (the summary or None, whether the file ends with the MCAP magic); sets `truncation`
            when the summary is unusable.
        """
        with self.path.open("rb") as f:
            self._size = size = f.seek(0, 2)
            f.seek(0)
            head = f.read(len(_MAGIC) + _PREFIX)
            f.seek(max(0, size - len(_MAGIC)))
            finished = size >= 2 * len(_MAGIC) and f.read() == _MAGIC
            if not head:
                raise self._unreadable("the file is empty: its writer stopped before the MCAP "
                                       "header; nothing to recover")
            if not _MAGIC.startswith(head[:len(_MAGIC)]):
                raise self._unreadable("it is not an MCAP file: it does not start with the "
                                       "MCAP magic")
            cut = ("it ends inside its MCAP header: its writer was killed as it started; "
                   "nothing to recover")
            if len(head) < len(_MAGIC) + _PREFIX:
                raise self._unreadable(cut)
            opcode, length = struct.unpack("<BQ", head[len(_MAGIC):])
            if opcode != Opcode.HEADER:
                raise self._unreadable(f"byte {len(_MAGIC)} is opcode 0x{opcode:02x}, not the "
                                       "Header record that follows the magic: the file is "
                                       "corrupt")
            if len(head) + length > size:
                raise self._unreadable(
                    cut if not finished else
                    f"its Header record claims {length} bytes, more than the file has")
            f.seek(0)
            try:
                reader = SeekingReader(f)
                header = reader.get_header()
            except _RECORD_ERRORS as exc:
                raise self._unreadable(f"corrupt Header record: {_cause(exc)}") from None
            if header.profile != "ros2":
                msg = f"{self.path} has MCAP profile {header.profile!r}, expected 'ros2'"
                raise McapReadError(msg)
            if not finished:
                return None, False
            fault = self._summary_fault(f, size)
            if fault is not None:
                self.truncation = fault
                return None, True
            try:
                return reader.get_summary(), True
            except _RECORD_ERRORS as exc:
                self.truncation = f"no readable summary ({_cause(exc)})"
                return None, True

    @staticmethod
    def _summary_fault(f: Any, size: int) -> str | None:
        """Why the footer or the summary of a file ending in the magic cannot be trusted (None:
        they can, or there is no summary)."""
        if size < len(_MAGIC) + _FOOTER_SIZE + len(_MAGIC):
            return "no footer (the file is too short for one)"
        f.seek(size - len(_MAGIC) - _FOOTER_SIZE)
        opcode, _, start, _, crc = struct.unpack("<BQQQI", f.read(_FOOTER_SIZE))
        if opcode != Opcode.FOOTER:
            return "no readable footer: the end magic does not follow a Footer record"
        end = size - len(_MAGIC) - 4  # the summary CRC covers the bytes up to its own field
        if start == 0:
            return None
        if not len(_MAGIC) < start < end:
            return f"its footer points to a summary at byte {start}, outside the file"
        if crc:
            f.seek(start)
            if zlib.crc32(f.read(end - start)) != crc:
                return "its summary section fails its CRC"
        return None
    @property
    def recover_hint(self) -> str | None:
        """One line for an incomplete file: the file, what is missing, and the command that
        rewrites it as a complete one (`recover_command`); None for a complete file."""
        if self.complete:
            return None
        return (f"{self.path} is incomplete ({self.truncation}); run "
                f"`{recover_command(self.path)}` to rewrite it as a complete file (rosbags and "
                "other indexed readers need one; blade_ros reads its completed chunks)")

    def _records(self, *, salvage: bool = False) -> Iterator[Any]:
        """Every record of the data section in file order (chunks opened, CRCs checked).

        A truncated tail ends the iteration quietly (noted in `truncation`); damage raises
        `McapReadError`, or with ``salvage`` (`recover`) ends the iteration at a chunk that
        fails its CRC or a record that does not parse (`damage`) and skips an attachment that
        fails its CRC (`skipped`).
        """
        size = self._size
        with self.path.open("rb") as f:
            it = iter(StreamReader(f, skip_magic=False, emit_chunks=True).records)
            start = len(_MAGIC)  # where the next record begins
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    return
                except _RECORD_ERRORS as exc:
                    cut = None if self.complete else self._cut_short(f, start)
                    if cut is not None:
                        where = ("at the end of the file" if start >= size else
                                 f"at byte {start} of {size}, inside {cut} cut short")
                        self.truncation = f"{self._missing}; reading stopped {where}"
                        return
                    where = f"corrupt record at byte {start} of {size}: {_cause(exc)}"
                    if not salvage:
                        raise self._unreadable(where, salvageable=True) from None
                    self._stop(where)
                    return
                at, start = start, f.tell()
                if isinstance(record, (DataEnd, Footer)):
                    return  # the summary section follows: copies and indexes only
                fault = None
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except _CHUNK_ERRORS as exc:
                        fault = f"Chunk record at byte {at}: {_cause(exc)}"
                    else:
                        yield from inner
                        continue
                elif isinstance(record, Attachment):
                    why = self._attachment_fault(record, at)
                    if why is not None:
                        fault = f"Attachment {record.name!r} at byte {at}: it {why}"
                if fault is None:
                    yield record
                elif not salvage:
                    raise self._unreadable(f"corrupt {fault}", salvageable=True)
                elif isinstance(record, Chunk):
                    self._stop(f"corrupt {fault}")
                    return
                else:
                    self.skipped.append(fault)

    def _stop(self, where: str) -> None:
        """`recover` stops reading at damage ``where`` (noted in `damage` and `truncation`)."""
        self.damage = f"reading stopped at a {where}"
        self.truncation = (f"{self._missing}; " if self._missing else "") + self.damage

    def _cut_short(self, f: Any, start: int) -> str | None:
        """The record at byte ``start`` if it runs past the end of the file (a truncation,
        unlike an invalid opcode or a record that fits but does not parse), e.g. "a Chunk
        record of 786571 bytes"; None if it does not."""
        if self._size - start < _PREFIX:
            return "a record"
        f.seek(start)
        opcode, length = struct.unpack("<BQ", f.read(_PREFIX))
        if opcode not in _OPCODES or start + _PREFIX + length <= self._size:
            return None
        name = Opcode(opcode).name.title().replace("_", "")
        return f"{'an' if name[0] in 'AEIOU' else 'a'} {name} record of {length} bytes"

    def _attachment_fault(self, record: Attachment, at: int) -> str | None:
        """Why the attachment record at byte ``at`` is damaged (None: its CRC matches or it has
        none). The mcap parser skips that CRC; this reads the record's bytes again."""
        crc_at = (_PREFIX + 16 + 4 + len(record.name.encode()) + 4
                  + len(record.media_type.encode()) + 8 + len(record.data))
        with self.path.open("rb") as g:
            g.seek(at)
            raw = g.read(crc_at + 4)
        if len(raw) < crc_at + 4:
            return "ends past the end of the file"
        (crc,) = struct.unpack("<I", raw[crc_at:])
        if crc and zlib.crc32(raw[_PREFIX:crc_at]) != crc:
            return "fails its CRC"
        return None

    def _topic(self, channel: Channel, schemas: dict[int, Schema]) -> RecordedTopic:
        schema = schemas.get(channel.schema_id)
        if schema is None:
            msg = f"{self.path}: channel {channel.topic} refers to an unknown schema"
            raise McapReadError(msg)
        qos_text = channel.metadata.get("offered_qos_profiles", "")
        try:
            definition = schema.data.decode()
            qos = yaml.safe_load(qos_text) if qos_text else []
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            raise self._unreadable(f"channel {channel.topic}: {_cause(exc)}",
                                   salvageable=True) from None
        return RecordedTopic(
            topic=channel.topic,
            type_name=schema.name,
            definition=definition,
            type_hash=channel.metadata.get("topic_type_hash", ""),
            qos_profiles=[q for q in qos if isinstance(q, dict)] if isinstance(qos, list) else [],
            message_encoding=channel.message_encoding,
        )

    def _scan(self, *, salvage: bool = False) -> Iterator[tuple[Any, dict[int, RecordedTopic]]]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, RecordedTopic] = {}
        for record in self._records(salvage=salvage):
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
                reader = SeekingReader(f, validate_crcs=True)
                for _, channel, record in reader.iter_messages(topics=wanted,
                                                               log_time_order=False):
                    yield by_id[channel.id], record
        except KeyError as exc:  # from the chunk of a writer that stores no CRCs
            raise self._unreadable(f"a message refers to channel id {exc.args[0]}, which the "
                                   "summary does not have", salvageable=True) from None
        except _CHUNK_ERRORS as exc:
            raise self._unreadable(f"reading its messages: {_cause(exc)}",
                                   salvageable=True) from None

    def _streamed(self, topics: Iterable[str] | None
                  ) -> Iterator[tuple[RecordedTopic, McapMessage]]:
        """(topic, message record) of any file, read as a stream (stops at a truncation)."""
        wanted = None if topics is None else set(topics)
        for record, channels in self._scan():
            if not isinstance(record, McapMessage):
                continue
            ch = channels.get(record.channel_id)
            if ch is None:
                raise self._unreadable(f"a message refers to channel id {record.channel_id}, "
                                       "which no earlier record defines", salvageable=True)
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
        try:
            decoder = DecoderFactory().decoder_for(topic.message_encoding, schema)
        except _DECODE_ERRORS as exc:
            msg = (f"{self.path}: topic {topic.topic}: its recorded definition of "
                   f"{topic.type_name} does not parse ({_cause(exc)})")
            raise McapReadError(msg) from None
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
            yield m, self._decode(dec, m.topic, m.log_time, m.data)

    def _decode(self, dec: Callable[[bytes], Any], topic: str, log_time: int, data: bytes
                ) -> Any:
        """``dec(data)``; a message that does not fit its definition is a `McapReadError`."""
        try:
            return dec(data)
        except _DECODE_ERRORS as exc:
            msg = (f"{self.path}: topic {topic}: the message logged at {log_time} ns does not "
                   f"decode with its recorded definition ({_cause(exc)})")
            raise McapReadError(msg) from None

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
            yield ch.topic, self._decode(ros2, ch.topic, record.log_time, record.data)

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
        assert self._summary is not None
        try:
            with self.path.open("rb") as f:
                reader = SeekingReader(f)
                if what == "metadata":
                    return list(reader.iter_metadata())
                found = list(reader.iter_attachments())
        except _RECORD_ERRORS as exc:
            raise self._unreadable(f"{what}: {_cause(exc)}", salvageable=True) from None
        for record, index in zip(found, self._summary.attachment_indexes, strict=True):
            why = self._attachment_fault(record, index.offset)
            if why is not None:
                raise self._unreadable(f"corrupt Attachment {record.name!r} at byte "
                                       f"{index.offset}: it {why}", salvageable=True)
        return found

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
        try:
            counters: dict[str, dict[str, int]] = json.loads(meta["counters"])
        except (KeyError, ValueError) as exc:
            raise self._unreadable(f"its blade_recorder record: {_cause(exc)}",
                                   salvageable=True) from None
        return counters



"""``blade record --recover``: a recording cut short (a killed recorder, a full disk) rewritten
as a complete one with what can be read (`recover`)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Metadata
from mcap.records import Message as McapMessage

from blade_ros.bag_reader import Recording
from blade_ros.errors import RecorderError

__all__ = ["recover"]

_log = logging.getLogger(__name__)


def recover(src: str | Path, dst: str | Path, *, overwrite: bool = False) -> dict[str, int]:
    """Rewrite a (possibly truncated) recording as a complete, finalized file.

    Every readable message, metadata record and attachment of ``src`` is copied; the recorder
    counters are recomputed from the messages (received and step gaps) and stored with a
    ``blade_recover`` record that names the source and where reading stopped. A damaged file
    keeps what precedes the damage: reading stops at the first chunk failing its CRC or
    record that does not parse, and an attachment failing its CRC is left out (both logged
    as warnings).

    Args:
        src: The damaged recording (bag folder or MCAP file).
        dst: The new recording, a bag folder or a ``.mcap`` file (`blade_ros.bag_writer.BagWriter`;
            must not exist unless ``overwrite``).
        overwrite: Replace ``dst``.

    Returns:
        Messages copied per topic.

    Raises:
        McapReadError: ``src`` cannot be read.
        RecorderError: ``dst`` cannot be written, or is ``src`` itself.
    """
    from blade_ros.bag_folder import bag_layout
    from blade_ros.bag_writer import BagWriter
    from blade_ros.cdr import CdrError, stamp_and_step
    from blade_ros.counters import TopicCounter

    rec = Recording(src, quiet=True)
    if rec.path.resolve() in (Path(dst).resolve(), bag_layout(Path(dst))[1].resolve()) or \
            Path(dst).resolve() == Path(src).resolve():
        msg = f"{dst}: the recovered file cannot replace its source {src}; choose another -o"
        raise RecorderError(msg)
    out = BagWriter(Path(dst), overwrite=overwrite, library="blade_ros.recover")
    stats: dict[str, Any] = {}
    counters: dict[str, TopicCounter] = {}
    try:
        for record, channels in rec._scan(salvage=True):
            if isinstance(record, Metadata) and record.name not in ("rosbag2", "blade_recorder"):
                out.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Attachment):
                out.add_attachment(record.name, record.data, record.media_type, record.log_time)
            elif isinstance(record, McapMessage):
                ch = channels.get(record.channel_id)
                if ch is None:  # damage in a chunk without a CRC
                    rec._stop(f"message on channel id {record.channel_id}, which no earlier "
                              "record defines")
                    break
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
            "truncation": rec.truncation or "", "skipped": "; ".join(rec.skipped),
        })
    finally:
        out.close()
    for what in rec.skipped:
        _log.warning("%s: left out a corrupt %s", rec.path, what)
    if rec.damage is not None:
        _log.warning("%s: %s; kept what precedes it", rec.path, rec.damage)
    return {t: c.received for t, c in counters.items()}

"""The authenticating recorder: which received loop messages a recorder writes
(`RecordAdmission`, made by `admission` from the recorder's parameters), and the recorder's
process entry points with it (``python -m blade_node_base.recording``, `record_main` for
``blade record`` and ``ros2 run blade_recorder record``).

The recorder (`blade_ros.recorder`) writes what its subscriptions receive; with the run's key
(parameter ``auth_key_file``) every message of a loop topic first passes the checks the nodes
make (`blade_node_base.auth`, `blade_node_base.wire.FlatCodec.verify`), in their order:

- a writer banned for an unauthenticated message: ``banned_writer`` (dropped before decoding);
- bytes that are not the topic's message: ``undecodable``;
- no valid tag for the writer it came from: ``unauthenticated`` (the writer is banned);
- a tag of another run than the recorder's (``run_nonce``, else the first authentic
  message's, as a node takes it): ``foreign_run`` (banned too);
- another writer than the pinned one of the topic: ``foreign_writer`` (a second writer with
  the key); the pin is the first writer whose message passed, moved only when the pinned
  writer has left the graph (`blade_node_base.auth.WriterPin`). ``operator_request`` is
  checked but not pinned (any authentic operator, as the nodes take it).

The plant's topics without a tag (``disturbance``, ``plant_state``, ``/clock``) are recorded
only from the participant of the pinned ``sensor_voltages`` writer — the plant (its writers'
GIDs share their participant's 12-byte prefix) — else ``foreign_writer``; until the plant's
first authentic message arrives they are held (at most `HOLD_LIMIT`; what is left at the end,
or beyond it, is ``unverified``). ``/diagnostics`` is recorded as received (every node's
free-form status; it feeds nothing). The recorder does not check steps or designs: what it
records is what the loop's writers sent; the nodes decide what the loop takes.

Rejections are counted per reason (the recorder's summary, ``diagnostics`` and its
``blade_recorder`` record), logged once per burst, and kept apart with ``rejected_output``.
"""

from __future__ import annotations

import os
import sys
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

from blade_loop.checks import Rejections
from blade_ros import topics
from blade_ros.errors import RecorderError
from blade_ros.record_sinks import Decision

from .auth import HOSTILE_REASONS, KEY_ENV, Authenticator, WriterPin, parse_run, read_key
from .errors import NodeConfigError
from .wire import FlatCodec, RunIdentity

__all__ = ["HOLD_LIMIT", "PLANT_TOPICS", "RecordAdmission", "admission", "main",
           "record_main"]

#: The plant's topics without an authentication tag: recorded from the plant's participant.
PLANT_TOPICS = frozenset({topics.DISTURBANCE.name, topics.PLANT_STATE.name, topics.CLOCK.name})
#: Messages of `PLANT_TOPICS` held, at most, until the plant's first authentic message.
HOLD_LIMIT = 4096
#: Authenticated topics whose writer is not pinned (any authentic writer of the run).
UNPINNED = frozenset({topics.OPERATOR_REQUEST.name})
#: Bytes of a writer's GID that name its participant (the RTPS GUID prefix).
PARTICIPANT_BYTES = 12


class RecordAdmission:
    """The checks of a recorder's subscribed messages (see the module docstring).

    Args:
        node: The recorder's node (its log; the graph, for the pins).
        key: The run's key.
        run: The run's identity (None: the first authentic message's).
        specs: The topics the recorder subscribes to.
        quiet: Seconds without a rejection of a reason that end its burst (one log line per
            burst).
    """

    def __init__(self, node: Any, key: bytes, run: bytes | None,
                 specs: Sequence[topics.TopicSpec], quiet: float = 1.0) -> None:
        self.node = node
        self.log = node.get_logger()
        self.rejections = Rejections(self.log.warning, quiet)
        self.run = RunIdentity(run)
        self.codecs: dict[str, FlatCodec] = {}
        self.pins: dict[str, WriterPin] = {}
        for spec in specs:
            if not spec.type_name.startswith("msgs_schema/msg/"):
                continue
            codec = FlatCodec(spec.type_name, Authenticator(key, spec.name), self.run)
            if codec.auth is None:  # no tag on this type
                continue
            self.codecs[spec.name] = codec
            if spec.name not in UNPINNED:
                self.pins[spec.name] = WriterPin(self._writers_of(spec.name))
        sensor = topics.SENSOR_VOLTAGES.name
        names = {s.name for s in specs}
        self.plant_topics = PLANT_TOPICS & names if sensor in self.codecs else frozenset()
        #: the participant (GID prefix) of the pinned sensor_voltages writer: the plant
        self.plant: bytes | None = None
        self.held: deque[tuple[str, bytes, Mapping[str, Any]]] = deque()

    def _writers_of(self, topic: str) -> Any:
        def writers() -> set[bytes]:
            return {bytes(e.endpoint_gid) for e in self.node.get_publishers_info_by_topic(topic)}

        return writers

    # -- the Admission protocol of blade_ros.record_sinks ---------------------------------
    def admit(self, topic: str, data: bytes, info: Mapping[str, Any]) -> list[Decision]:
        """What to do with one received message, and with held ones it decides."""
        gid = info.get("publisher_gid")
        codec = self.codecs.get(topic)
        if codec is not None:
            reason = self._check(codec, topic, data, gid)
            out: list[Decision] = [(topic, data, info, reason)]
            if not reason and topic == topics.SENSOR_VOLTAGES.name and gid is not None:
                first = self.plant is None
                self.plant = bytes(gid[:PARTICIPANT_BYTES])  # follows a re-pinned plant
                if first:
                    out += self._release()
            return out
        if topic in self.plant_topics:
            if self.plant is None:
                self.held.append((topic, data, info))
                if len(self.held) <= HOLD_LIMIT:
                    return []
                t, d, i = self.held.popleft()
                return [(t, d, i, self._unverified(t))]
            return [(topic, data, info, self._from_plant(topic, gid))]
        return [(topic, data, info, "")]

    def close(self) -> list[Decision]:
        """The messages still held: ``unverified`` (no authentic plant message came)."""
        out = [(t, d, i, self._unverified(t)) for t, d, i in self.held]
        self.held.clear()
        return out

    def counters(self) -> dict[str, Any]:
        """Rejections per reason, pinned and banned writers, re-pins, the run, the plant's
        participant and the messages held."""
        return {"rejected": dict(self.rejections.counts),
                "pinned_writers": {t: (p.pinned or b"").hex() for t, p in self.pins.items()},
                "banned_writers": sorted(g.hex() for p in self.pins.values()
                                         for g in p.banned)[:20],
                "repins": sum(p.repins for p in self.pins.values()),
                "run": (self.run.value or b"").hex(),
                "plant_participant": (self.plant or b"").hex(), "held": len(self.held)}

    def hostile(self) -> dict[str, int]:
        """The rejections that mean someone else publishes on the loop topics."""
        return {r: n for r, n in self.rejections.counts.items() if r in HOSTILE_REASONS}

    # -- the checks ------------------------------------------------------------------------
    def _reject(self, reason: str, detail: str) -> str:
        self.rejections.reject(reason, f"recorder: {detail}")
        return reason

    def _check(self, codec: FlatCodec, topic: str, data: bytes, gid: bytes | None) -> str:
        """"" when the message may be recorded, else the reason (counted)."""
        pin = self.pins.get(topic)
        writer = (gid or b"").hex() or "(unknown)"
        if gid is not None and pin is not None and gid in pin.banned:
            return self._reject("banned_writer", f"{topic}: writer {writer} is banned (it sent "
                                "unauthenticated messages)")
        try:
            msg = codec.decode(data)
        except ValueError as exc:  # blade_ros.cdr.CdrError
            return self._reject("undecodable", f"{topic}: {exc}")
        run = codec.verify(data, msg, gid)
        if run is None:
            if pin is not None:
                pin.ban(gid)
            return self._reject("unauthenticated", (
                f"{topic} k={msg.k}: no valid authentication tag for writer {writer} (another "
                "participant publishes or relays on the loop topics); not recorded, its "
                "writer banned"))
        if self.run.value is None:
            self.run.value = run
            self.log.info(f"{topic}: recording run {run.hex()} (writer {writer})")
        elif run != self.run.value:
            if pin is not None:
                pin.ban(gid)
            return self._reject("foreign_run", (
                f"{topic} k={msg.k}: authentic, but of run {run.hex()}, not this run "
                f"{self.run.value.hex()} (a replay of another run, from writer {writer})"))
        return "" if pin is None or gid is None else self._pinned(pin, topic, int(msg.k), gid)

    def _pinned(self, pin: WriterPin, topic: str, k: int, gid: bytes) -> str:
        """"" when authentic message ``k`` of ``gid`` is the pinned writer's (pinning it
        when none is, or when the pinned one left the graph), else ``foreign_writer``."""
        if pin.check(gid) == "foreign_writer":
            return self._reject("foreign_writer", (
                f"{topic} k={k}: authenticated but from writer {gid.hex()}, not the pinned "
                f"{(pin.pinned or b'').hex()} (a second writer with the run key)"))
        if pin.confirm(gid):
            self.log.warning(f"{topic}: the pinned writer left the graph; recording the new "
                             f"writer {gid.hex()} (a restarted node)")
        return ""

    def _from_plant(self, topic: str, gid: bytes | None) -> str:
        if gid is not None and bytes(gid[:PARTICIPANT_BYTES]) == self.plant:
            return ""
        return self._reject("foreign_writer", (
            f"{topic}: from writer {(gid or b'').hex() or '(unknown)'}, not of the plant's "
            f"participant {(self.plant or b'').hex()} (whose sensor messages are "
            "authentic)"))

    def _unverified(self, topic: str) -> str:
        return self._reject("unverified", (
            f"{topic}: held until the plant's first authentic sensor message, which did not "
            f"come (at most {HOLD_LIMIT} held); not recorded"))

    def _release(self) -> list[Decision]:
        out = [(t, d, i, self._from_plant(t, i.get("publisher_gid"))) for t, d, i in self.held]
        self.held.clear()
        return out


def admission(node: Any, params: Mapping[str, Any], specs: Sequence[topics.TopicSpec]
              ) -> RecordAdmission | None:
    """The `RecordAdmission` of a recorder with parameters ``params`` (its key file
    ``auth_key_file``, else `blade_node_base.auth.KEY_ENV`, as a node's; ``run_nonce``;
    ``authenticate``), subscribed to ``specs``; None without a key or with ``authenticate``
    false (the recorder then records everything, unauthenticated, and says so).

    Raises:
        RecorderError: the key file is missing, unsafe or not a key, a bad ``run_nonce``, or
            this process cannot tell the writers' GIDs (rclpy's executors).
    """
    path = str(params.get("auth_key_file", "")) or os.environ.get(KEY_ENV, "")
    if not path or not bool(params.get("authenticate", True)):
        return None
    from blade_ros.executor import EXECUTOR_ENV
    from blade_ros.rcl_compat import gid_take_unavailable_reason

    try:
        key = read_key(path)
        nonce = str(params.get("run_nonce", ""))
        run = parse_run(nonce) if nonce else None
    except NodeConfigError as exc:
        raise RecorderError(str(exc)) from None
    why = gid_take_unavailable_reason() or (
        f"${EXECUTOR_ENV}=rclpy gives none" if os.environ.get(EXECUTOR_ENV) == "rclpy" else "")
    if why:
        msg = (f"auth_key_file: the recorder checks every tag against its writer's GID, "
               f"which this process cannot tell ({why})")
        raise RecorderError(msg)
    return RecordAdmission(node, key, run, specs)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m blade_node_base.recording --ros-args ...``: `blade_ros.recorder.main` with
    `admission` (the recorder process ``blade loop --recorder process`` starts)."""
    from blade_ros.recorder import main as recorder_main

    return recorder_main(argv, admission=admission, prog="blade_node_base.recording")


def record_main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run blade_recorder record [options]``: `blade_ros.cli.record_main` with
    `admission`."""
    from blade_ros.cli import record_main as cli_main

    return cli_main(argv, admission=admission)


if __name__ == "__main__":
    sys.exit(main())

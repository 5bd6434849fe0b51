"""Who may feed the loop: per-run message authentication and writer pinning.

The Fast DDS of this platform has no DDS Security (no SROS2), and the loop messages are
readable by every participant of the domain, digest included. So the loop protects itself:

- **Message authentication.** Every run has a secret key (32 random bytes, a file of hex
  readable by its owner only — `write_key`; ``blade loop`` creates one per run, ``ros2 run``
  nodes get its path as the parameter ``auth_key_file`` or the environment variable
  `KEY_ENV`). Every loop message (``sensor_voltages``, ``modal_estimate``,
  ``actuator_command``, ...) ends with the field ``auth``: ``RUN.TAG``, the run's identity
  (`RUN_BYTES` random bytes in hex, the ``run_nonce`` parameter; ``blade loop`` draws one per
  run, else the plant draws it and the other nodes take the plant's) and the HMAC-SHA256
  (hex) of the topic name, the run, **the GID of the writer that publishes it** and the
  message's serialized bytes before that field — header stamp, step k, every value and the
  design digest. A message without a valid tag is rejected (``unauthenticated``): altering
  any byte invalidates it, and so does relaying authentic bytes from another writer (the
  receiver checks the tag against the GID of the writer it got it from) — a replay of a
  recording, whatever the key, comes from another writer. A tag of another run is rejected
  (``foreign_run``): a key used for several runs does not let one run's messages into
  another. An old message of this run replayed is rejected by the step checks.
- **Writer pinning** (`WriterPin`): each loop subscriber pins the publisher GID of the first
  message on its topic that passes every check (tag, run, design, step) and rejects every
  other writer (``foreign_writer``) — a second node with the key.
  The pin moves only when the pinned writer has left the graph (a restarted node), and says
  so. A writer whose messages fail authentication is banned for the run: its later messages
  are dropped by a set lookup before they are decoded (``banned_writer``), so a flood costs
  little (the pinned GID is never banned: a spoofed GID must not lock the real writer out).

``bench/bench_auth.py`` prints the cost per step (sign + verify + pin) and the lockstep
throughput with and without authentication.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import time
from collections.abc import Callable
from pathlib import Path

from blade_loop.verdict import HOSTILE_REASONS

from .errors import NodeConfigError

__all__ = ["HOSTILE_REASONS", "KEY_BYTES", "KEY_ENV", "REQUEST_WINDOW_S", "RUN_BYTES",
           "Authenticator", "RequestGuard", "WriterPin", "parse_run", "read_key", "write_key"]

#: Environment variable naming the key file (when the parameter ``auth_key_file`` is empty).
KEY_ENV = "BLADE_LOOP_KEY_FILE"
#: Bytes of key.
KEY_BYTES = 32

#: Bytes of a run's identity (the ``run_nonce``).
RUN_BYTES = 16
#: An operator request is acted on only within this many seconds of its stamp (either way).
REQUEST_WINDOW_S = 30.0
_TAG_HEX = 2 * hashlib.sha256().digest_size


def write_key(path: str | os.PathLike[str]) -> Path:
    """Create a new key file at ``path`` (mode 0600, created exclusively: an existing file is
    never overwritten); returns its path.

    Raises:
        FileExistsError: ``path`` exists.
    """
    out = Path(path)
    fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(KEY_BYTES) + "\n")
    return out


def read_key(path: str | os.PathLike[str]) -> bytes:
    """The key in file ``path``.

    Raises:
        NodeConfigError: the file is missing, readable by others than its owner, or not
            `KEY_BYTES` bytes of hex (the message names the file and what was expected).
    """
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text().strip()
    except OSError as exc:
        msg = f"loop key {p}: {exc.strerror or exc}"
        raise NodeConfigError(msg) from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        msg = (f"loop key {p}: mode {stat.S_IMODE(st.st_mode):04o}, must be readable by its "
               f"owner only (chmod 600 {p})")
        raise NodeConfigError(msg)
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        msg = f"loop key {p}: expected {2 * KEY_BYTES} hex characters (`blade keygen FILE`)"
        raise NodeConfigError(msg)
    return key


def parse_run(text: str) -> bytes:
    """The run identity of ``text`` (`RUN_BYTES` bytes in hex).

    Raises:
        NodeConfigError: not that many hex digits.
    """
    try:
        run = bytes.fromhex(text)
    except ValueError:
        run = b""
    if len(run) != RUN_BYTES:
        msg = f"parameter run_nonce={text!r}: expected {2 * RUN_BYTES} hex digits"
        raise NodeConfigError(msg)
    return run


class Authenticator:
    """HMAC-SHA256 tags of one topic's messages under one key, bound to a run and a writer."""

    def __init__(self, key: bytes, topic: str) -> None:
        if len(key) != KEY_BYTES:
            msg = f"key of {len(key)} bytes, expected {KEY_BYTES}"
            raise ValueError(msg)
        self._key = key
        self._topic = topic.encode() + b"\0"

    def tag(self, signed: bytes, run: bytes, writer: bytes) -> str:
        """The tag (hex) of a message of ``run`` from ``writer`` (its GID) whose bytes before
        its ``auth`` field are ``signed``."""
        return hmac.digest(self._key, self._topic + run + writer + signed, "sha256").hex()

    def valid(self, signed: bytes, tag: str, run: bytes, writer: bytes) -> bool:
        """Whether ``tag`` is the tag of ``signed`` of ``run`` from ``writer`` (constant-time
        comparison)."""
        return len(tag) == _TAG_HEX and hmac.compare_digest(self.tag(signed, run, writer), tag)


class WriterPin:
    """The pinned writer of one input topic (see the module docstring).

    Args:
        writers: the GIDs of the topic's publishers in the graph now (called at most every
            ``refresh`` seconds, only when another writer's authenticated message arrives).
    """

    def __init__(self, writers: Callable[[], set[bytes]], refresh: float = 0.5) -> None:
        self.pinned: bytes | None = None
        self.repins = 0
        self.banned: set[bytes] = set()
        self._writers = writers
        self._refresh = refresh
        self._seen: set[bytes] = set()
        self._seen_at = -1e9

    def ban(self, gid: bytes | None) -> None:
        """Ban ``gid`` (its message failed authentication) unless it is the pinned one."""
        if gid is not None and gid != self.pinned:
            self.banned.add(gid)

    def check(self, gid: bytes) -> str:
        """"" when an authenticated message of ``gid`` may pass — the pinned writer's, or any
        while none is pinned or the pinned writer has left the graph (``"repin"``: a restarted
        node) — else ``"foreign_writer"`` (another writer is pinned and present). Nothing is
        pinned here: `confirm` pins once the message passed every check."""
        if gid == self.pinned or self.pinned is None:
            return ""
        now = time.monotonic()
        if now - self._seen_at > self._refresh or self.pinned not in self._seen:
            self._seen, self._seen_at = self._writers(), now
        return "foreign_writer" if self.pinned in self._seen else "repin"

    def confirm(self, gid: bytes) -> bool:
        """Pin ``gid`` (its message passed every check: tag, run, design, step) if no writer
        is pinned, or move the pin to it (counted); whether the pin moved."""
        if gid == self.pinned:
            return False
        moved = self.pinned is not None
        self.pinned = gid
        self.repins += moved
        self.banned.discard(gid)
        return moved


class RequestGuard:
    """Which authenticated operator requests a node acts on: each at most once, fresh.

    A request's ``k`` (its sender's wall clock in µs) must be above every ``k`` acted on
    before — a replay of a captured request is refused — and its stamp within
    ``window`` seconds of this node's wall clock — an old one recorded in another run too.
    """

    def __init__(self, window: float = REQUEST_WINDOW_S) -> None:
        self.window_ns = round(window * 1e9)
        self.last_k = -1

    def admit(self, k: int, stamp_ns: int, now_ns: int) -> str:
        """"" when the request may be acted on (it becomes the newest), else why not."""
        if k <= self.last_k:
            return f"a replay (k {k} is not after {self.last_k}, acted on already)"
        if abs(now_ns - stamp_ns) > self.window_ns:
            return (f"stamped {(now_ns - stamp_ns) * 1e-9:+.1f} s from this node's clock "
                    f"(window ±{self.window_ns * 1e-9:g} s)")
        self.last_k = k
        return ""

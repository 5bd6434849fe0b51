"""The byte stream of a recording and what keeps it finalizable on a full disk.

A recording on a filesystem that fills up must still end as a complete MCAP file (summary,
indexes, footer: readable without ``--recover``). That needs space after the last message,
so the writer keeps it reserved from the start:

- `ReservedStream` is the file the mcap writer writes to, unbuffered (one ``os.write`` per
  call: the mcap writer hands over whole records). Before each write it makes sure that the
  bytes written, plus `ReservedStream.reserve` bytes after them, are allocated on the disk
  (Linux ``fallocate(2)`` with ``FALLOC_FL_KEEP_SIZE``: the blocks are the file's, its size
  stays the bytes written, so a SIGKILLed recorder leaves no trailing garbage). When the disk
  cannot give them, the write is refused (``ENOSPC``) *before* a byte of it is written: the
  file ends at a record boundary, and the space reserved beyond it is still there for the
  end of the file. Where the filesystem cannot preallocate (``EOPNOTSUPP``, a device), there
  is no reserve: a failed write is cut back to where it started.
- `WriterMarks` rolls the mcap writer's summary state (statistics, chunk, metadata and
  attachment indexes) back to what the file holds after such a refusal: the messages of the
  chunk that could not be written are dropped, everything written before stays indexed. It
  reads the writer's private fields (mcap 1.5-1.6 keeps them as name-mangled attributes of
  ``mcap.writer.Writer``); `WriterMarks.supported` says whether this mcap has them (a test
  keeps it true for the installed one; without them a write error leaves the file without
  summary, as before: ``blade record --recover``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import logging
import os
from collections.abc import Callable
from typing import Any

__all__ = ["DISK_FULL", "ReservedStream", "WriterMarks"]

_log = logging.getLogger(__name__)

#: The errnos of a full disk (or quota, or file size limit): the recorder stops, the file is
#: finalized in its reserve.
DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
_FALLOC_FL_KEEP_SIZE = 1
#: Errors of ``fallocate`` that mean the file cannot be preallocated (not a lack of space).
_UNSUPPORTED = frozenset({errno.EOPNOTSUPP, errno.ENOSYS, errno.ENODEV, errno.ESPIPE,
                          errno.EINVAL, errno.EBADF})
#: Allocate this much more than needed at once (fewer system calls).
_STEP = 256 * 1024

_fallocate_fn: Any = None


def _fallocate(fd: int, offset: int, length: int) -> int:
    """``fallocate(fd, FALLOC_FL_KEEP_SIZE, offset, length)``: 0, or the errno."""
    global _fallocate_fn  # noqa: PLW0603 - bound once per process
    if _fallocate_fn is None:
        try:
            fn = ctypes.CDLL(None, use_errno=True).fallocate
        except (OSError, AttributeError):
            _fallocate_fn = False
        else:
            fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
            fn.restype = ctypes.c_int
            _fallocate_fn = fn
    if _fallocate_fn is False:
        return errno.ENOSYS
    if _fallocate_fn(fd, _FALLOC_FL_KEEP_SIZE, offset, length) == 0:
        return 0
    return ctypes.get_errno() or errno.EIO


class ReservedStream:
    """An open file written at its end, keeping ``reserve()`` bytes allocated beyond what is
    written (see the module docstring). What the mcap writer needs of a stream: `write`,
    `tell`, `flush`.

    Args:
        fd: The file, open for writing, at offset 0.
        path: Its path (for messages).
        reserve: The bytes to keep allocated after every write (called at each write; 0: none).
    """

    def __init__(self, fd: int, path: str, reserve: Callable[[], int]) -> None:
        self.fd = fd
        self.path = path
        self.reserve = reserve
        #: Bytes written (the file's size).
        self.pos = 0
        #: Bytes allocated from offset 0 (what `fallocate` got so far).
        self.allocated = 0
        #: Whether the filesystem preallocates; False: no reserve (a failed write is cut).
        self.preallocating = True

    def tell(self) -> int:
        """Bytes written."""
        return self.pos

    def flush(self) -> None:
        """Nothing to do: every write goes to the OS at once."""

    def ensure(self, end: int) -> None:
        """Have bytes ``[0, end)`` allocated.

        Raises:
            OSError: ``ENOSPC`` (or another `DISK_FULL` errno): the disk cannot give them.
        """
        if not self.preallocating or end <= self.allocated:
            return
        for target in (end + _STEP, end):
            err = _fallocate(self.fd, self.allocated, target - self.allocated)
            if err == 0:
                self.allocated = target
                return
            if err in _UNSUPPORTED:
                self.preallocating = False
                if os.path.isfile(self.path):
                    _log.warning("%s: the filesystem cannot reserve space (%s): a full disk "
                                 "will leave this recording without its summary (blade "
                                 "record --recover)", self.path, os.strerror(err))
                return
            if err not in DISK_FULL:
                raise OSError(err, os.strerror(err), self.path)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self.path)

    def write(self, data: Any) -> int:
        """Write ``data`` (bytes-like) at the end, all of it, or nothing.

        Raises:
            OSError: the disk cannot hold it and the reserve after it (nothing was written),
                or the write failed (the file is cut back to its size before the call).
        """
        view = memoryview(data).cast("B")
        n = len(view)
        self.ensure(self.pos + n + self.reserve())
        done = 0
        try:
            while done < n:
                done += os.write(self.fd, view[done:])
        except OSError:
            if done:
                self.truncate(self.pos)
            raise
        self.pos += n
        return n

    def truncate(self, size: int) -> None:
        """Cut the file back to ``size`` bytes (a record boundary) and write on from there.

        Frees what was allocated beyond it, so what `ensure` got is allocated again (best
        effort: the bytes were just freed)."""
        with contextlib.suppress(OSError):
            os.ftruncate(self.fd, size)
            os.lseek(self.fd, size, os.SEEK_SET)
            self.pos = size
            reserved, self.allocated = self.allocated, min(self.allocated, size)
            if self.preallocating and reserved > size:
                self.ensure(reserved)

    def fileno(self) -> int:
        """The file descriptor."""
        return self.fd

    def close(self) -> None:
        """Give back what was allocated beyond the bytes written, and close the file.

        Raises:
            OSError: closing failed.
        """
        try:
            if self.allocated > self.pos:
                with contextlib.suppress(OSError):
                    os.ftruncate(self.fd, self.pos)
        finally:
            os.close(self.fd)


_STATISTICS = "_Writer__statistics"
_CHUNK_BUILDER = "_Writer__chunk_builder"
_LISTS = ("_Writer__chunk_indices", "_Writer__metadata_indexes", "_Writer__attachment_indexes")
_MESSAGE_FIELDS = ("message_count", "message_start_time", "message_end_time", "chunk_count")
_RECORD_FIELDS = ("metadata_count", "attachment_count")


class WriterMarks:
    """What of an mcap writer's summary state the file holds: marked after every write that
    completed (`messages` when nothing is pending in the open chunk, `records` after a
    metadata or attachment record), restored after a write the disk refused (`restore`)."""

    def __init__(self, writer: Any) -> None:
        self._writer = writer
        #: Whether this mcap writer has the fields (else `restore` returns False).
        self.supported = (hasattr(writer, _STATISTICS) and hasattr(writer, _CHUNK_BUILDER)
                          and all(isinstance(getattr(writer, n, None), list) for n in _LISTS)
                          and all(hasattr(getattr(writer, _STATISTICS), f)
                                  for f in (*_MESSAGE_FIELDS, *_RECORD_FIELDS,
                                            "channel_message_counts")))
        self._messages: tuple[Any, ...] = ()
        self._records: tuple[Any, ...] = ()
        if self.supported:
            self.messages()
            self.records()

    def messages(self) -> None:
        """Mark the messages: every one the writer took is in the file (no open chunk)."""
        if not self.supported:
            return
        st = getattr(self._writer, _STATISTICS)
        self._messages = (tuple(getattr(st, f) for f in _MESSAGE_FIELDS),
                          dict(st.channel_message_counts),
                          len(getattr(self._writer, _LISTS[0])))

    def records(self) -> None:
        """Mark the metadata and attachment records (every one written is in the file)."""
        if not self.supported:
            return
        st = getattr(self._writer, _STATISTICS)
        self._records = (tuple(getattr(st, f) for f in _RECORD_FIELDS),
                         len(getattr(self._writer, _LISTS[1])),
                         len(getattr(self._writer, _LISTS[2])))

    def restore(self) -> bool:
        """Roll the writer back to the marks: drop the open chunk and what the last (refused)
        call counted or indexed; whether it could."""
        if not self.supported:
            return False
        w, st = self._writer, getattr(self._writer, _STATISTICS)
        values, counts, chunks = self._messages
        for f, v in zip(_MESSAGE_FIELDS, values, strict=True):
            setattr(st, f, v)
        st.channel_message_counts.clear()
        st.channel_message_counts.update(counts)
        del getattr(w, _LISTS[0])[chunks:]
        values, metadata, attachments = self._records
        for f, v in zip(_RECORD_FIELDS, values, strict=True):
            setattr(st, f, v)
        del getattr(w, _LISTS[1])[metadata:]
        del getattr(w, _LISTS[2])[attachments:]
        getattr(w, _CHUNK_BUILDER).reset()
        return True

"""Take a raw message *with the GID of the publisher that sent it*.

rclpy (Jazzy) hands a subscription callback its message info without the publisher's GID
(``source_timestamp``, ``received_timestamp`` and the sequence numbers only), though rcl's
``rmw_message_info_t`` carries it. The loop nodes pin the writer of each input topic
(:mod:`blade_node_base.auth`), so they take their inputs through rcl directly:
``rcl_take_serialized_message`` on the subscription's rcl handle (``handle.pointer``), by
ctypes, into a per-subscription buffer. The info dict has rclpy's keys plus
``publisher_gid`` (16 bytes: the writer's GUID, the same bytes as ``endpoint_gid`` in
``Node.get_publishers_info_by_topic``).

Cost, measured here (1000 queued 209-byte messages, one process): 4.0 µs per take against
2.5 µs for rclpy's ``take_message(raw=True)`` — 1.5 µs per message for the writer's
identity.

A subscription is taken this way when its attribute `WITH_SOURCE` is true and it is spun by
:class:`blade_ros.executor.LoopExecutor` (or drained with
:func:`blade_ros.executor.take_queued`); under rclpy's own executors the info has no
``publisher_gid`` (the nodes then count the messages as ``unpinned``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
import weakref
from typing import Any

__all__ = ["WITH_SOURCE", "available", "take_with_source"]

#: A raw subscription with this attribute set true is taken by `take_with_source`.
WITH_SOURCE = "blade_with_source"

_GID_SIZE = 16  # RMW_GID_STORAGE_SIZE (rmw/types.h, Jazzy)
_RET_OK = 0
_BUFFER_CAPACITY = 4096  # initial; rmw grows it for larger messages


class _Allocator(ctypes.Structure):  # rcutils_allocator_t
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * _GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64), ("publisher_gid", _Gid),
                ("from_intra_process", ctypes.c_bool)]


class _Rcl:
    """The two libraries' functions this module calls (loaded once per process)."""

    def __init__(self) -> None:
        # rclpy has loaded both already: dlopen by soname returns the loaded copies.
        self.rcl = ctypes.CDLL("librcl.so")
        self.rcutils = ctypes.CDLL("librcutils.so")
        self.rcutils.rcutils_get_default_allocator.restype = _Allocator
        self.rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        self.rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        self.take = self.rcl.rcl_take_serialized_message
        self.take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                              ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        self.take.restype = ctypes.c_int

    def buffer(self) -> _Uint8Array:
        arr = _Uint8Array()
        alloc = self.rcutils.rcutils_get_default_allocator()
        rc = self.rcutils.rcutils_uint8_array_init(ctypes.byref(arr), _BUFFER_CAPACITY,
                                                   ctypes.byref(alloc))
        if rc != _RET_OK:
            msg = f"rcutils_uint8_array_init failed ({rc})"
            raise OSError(msg)
        return arr


_lock = threading.Lock()
_rcl: _Rcl | None = None
_failed: str = ""


def _lib() -> _Rcl | None:
    global _rcl, _failed  # noqa: PLW0603 - one binding per process
    if _rcl is None and not _failed:
        with _lock:
            if _rcl is None and not _failed:
                try:
                    _rcl = _Rcl()
                except (OSError, AttributeError) as exc:
                    _failed = str(exc)
    return _rcl


def available() -> str:
    """Empty when `take_with_source` works in this process, else why not."""
    _lib()
    return _failed


class _State:
    """Per subscription: its take buffer and message info (one take at a time per thread
    that spins it; a subscription is spun by one executor)."""

    def __init__(self, lib: _Rcl) -> None:
        self.arr = lib.buffer()
        self.info = _MessageInfo()
        # Freed with this state (the subscription's): a finalizer keyed on the buffer itself
        # would keep it alive through its own argument until the interpreter exits.
        weakref.finalize(self, lib.rcutils.rcutils_uint8_array_fini, ctypes.byref(self.arr))


def take_with_source(sub: Any) -> tuple[bytes, dict[str, Any]] | None:
    """One queued message of raw subscription ``sub`` and its info (rclpy's keys +
    ``publisher_gid``), or None when nothing is queued.

    Raises:
        rclpy.exceptions.InvalidHandle: the subscription was destroyed.
        OSError: rcl failed (not "nothing to take"), or the binding is unavailable.
    """
    lib = _lib()
    if lib is None:
        raise OSError(f"rcl take with publisher GID unavailable: {_failed}")
    state: _State | None = getattr(sub, "_blade_take_state", None)
    if state is None:
        state = _State(lib)
        sub._blade_take_state = state
    handle = sub.handle
    with handle:
        rc = lib.take(handle.pointer, ctypes.byref(state.arr), ctypes.byref(state.info), None)
    if rc != _RET_OK:
        if rc == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        msg = f"rcl_take_serialized_message failed ({rc}) on {sub.topic_name}"
        raise OSError(msg)
    info = state.info
    data = ctypes.string_at(state.arr.buffer, state.arr.buffer_length)
    return data, {"source_timestamp": info.source_timestamp,
                  "received_timestamp": info.received_timestamp,
                  "publication_sequence_number": info.publication_sequence_number,
                  "reception_sequence_number": info.reception_sequence_number,
                  "publisher_gid": bytes(info.publisher_gid.data)}


_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # rcl/types.h

"""The one module that uses rclpy's and rcl's private names (Jazzy: rclpy 7.1, rmw 7.3).

rclpy's public API has no persistent wait set, no take without an executor and no way to
get the publisher's GID of a message. `blade_ros.executor.LoopExecutor` and the recorder
need all three, so they call this module, and nothing else in the project touches
``rclpy.impl.implementation_singleton`` (``_rclpy``), an entity's ``.handle``,
``Subscription._callback_type``, a timer handle's ``call_timer`` or rcl/rcutils through
ctypes (``tests/architecture/test_layout.py`` checks it):

- `WaitSet`: one rcl wait set over given subscriptions, timers, guard conditions, clients,
  services and waitables, waited on again and again (`WaitSet.wait`), and which of them it
  found ready (`WaitSet.ready_subscriptions`, ...);
- `advance_timer`: advance a timer the wait set reported (its callback is then the caller's);
- `wants_message_info`, `take_message`, `take_messages`: rclpy's take of one / the queued
  messages of a subscription (raw bytes or message objects, with rclpy's info dict);
- `take_with_source`: a raw take whose info also has the ``publisher_gid`` (below), which
  copies no message above a given size into Python and keeps no take buffer at the size of
  the largest message seen (`take_buffer_capacity`); `gid_take_unavailable_reason` says why
  it cannot work in this process (empty: it can);
- `take_response`, `take_request`: a client's response, a service's request.

Every take returns None when nothing is queued *or* the entity was destroyed (by an earlier
callback of the same wake-up): for the callers both mean "nothing to take from it".

**Version gate.** Importing this module checks, before anything of rclpy is imported, that
the installed rclpy is of the series the module is written for (`RCLPY_SERIES`; tested with
`RCLPY_TESTED`, the pin of ``tools/ros-constraints.txt``), and that the installed rmw's
``rmw/types.h`` (next to the ``librmw.so`` this process loads) has ``RMW_GID_STORAGE_SIZE``
`GID_STORAGE_SIZE` and the ``rmw_message_info_t`` / ``rmw_gid_t`` fields this module mirrors
with ctypes (on another release the struct differs, and rcl would write past the mirror).
Otherwise the import raises `blade_ros.errors.RclCompatError` with one line naming what was
expected and what was found; every process entry point (the ``blade`` command, the nodes'
``main``, the recorder's) prints that line and exits 2. For a deliberate test only,
``$BLADE_RCL_COMPAT_EXPECT_RCLPY`` (`EXPECT_RCLPY_ENV`) names another expected rclpy
version or series (``tests/ros/test_rcl_compat.py`` sets it to see the refusal). Moving the
rclpy pin means checking this module against the new release and moving `RCLPY_TESTED` (and
`RCLPY_SERIES`) with it.

**The publisher's GID.** rclpy 7.1 hands a subscription callback its message info without
the publisher's GID (``source_timestamp``, ``received_timestamp`` and the two sequence
numbers only), though rcl's ``rmw_message_info_t`` carries it. The loop nodes pin the writer
of each input topic (:mod:`blade_node_base.auth`), so `take_with_source` calls
``rcl_take_serialized_message`` on the subscription's rcl handle by ctypes, into a buffer of
the subscription's own, and adds ``publisher_gid`` (16 bytes: the writer's GUID, the same
bytes as ``endpoint_gid`` in ``Node.get_publishers_info_by_topic``) to rclpy's keys. The
message info is followed by guard bytes; a take that changes them (rcl wrote past the
struct) raises `RclCompatError`. What the take costs against rclpy's own raw take: run
``python bench/bench_auth.py`` to see.

*When this can go:* up to rclpy 8.0.0 (Rolling, December 2024) ``Subscription::take_message``
(``rclpy/src/rclpy/subscription.cpp``) builds the info dict from ``rmw_message_info_t``
without ``publisher_gid`` (read in ros2/rclpy). ros2/rclpy PR #1466 "add
``MessageInfo.publisher_gid``" (for issue #1465, merged 2025-06-05) adds it; it was released
in rclpy 10.0.0 (Rolling, ros/rosdistro PR #46719) and, backported as PR #1468, in rclpy
9.1.1 (Kilted, ros/rosdistro PR #46806). The PR's diff itself was not read here. Not in
Jazzy as far as checked: the installed 7.1.6 has no ``publisher_gid`` in its info (tested in
``tests/ros/test_rcl_compat.py``), and the changelogs of Jazzy's 7.1.3, 7.1.5, 7.1.7, 7.1.8
and 7.1.11 do not list it (7.1.4, 7.1.9 and 7.1.10 were not read). On Kilted 9.1.1 or later
the nodes can take ``info["publisher_gid"]`` from rclpy's own take and the ctypes part of
this module can go.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.metadata
import os
import re
import sys
import threading
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import RclCompatError

if TYPE_CHECKING:
    from rclpy.context import Context

__all__ = [
    "EXPECTED_GID_FIELDS",
    "EXPECTED_MESSAGE_INFO_FIELDS",
    "EXPECT_RCLPY_ENV",
    "GID_STORAGE_SIZE",
    "KEEP_CAPACITY",
    "RCLPY_SERIES",
    "RCLPY_TESTED",
    "RmwLayout",
    "WaitSet",
    "advance_timer",
    "compatibility_error",
    "gid_take_unavailable_reason",
    "installed_rclpy_version",
    "installed_rmw_layout",
    "publisher_gid",
    "take_buffer_capacity",
    "take_message",
    "take_messages",
    "take_request",
    "take_response",
    "take_with_source",
    "wants_message_info",
]

# -- the version gate --------------------------------------------------------------------------

#: The rclpy release series whose internals this module uses (a version matches when it starts
#: with these components).
RCLPY_SERIES = "7.1"
#: The rclpy release this module was tested with: the pin of ``tools/ros-constraints.txt``.
RCLPY_TESTED = "7.1.6"
#: ``RMW_GID_STORAGE_SIZE`` of ``rmw/types.h`` this module's ctypes mirror is written for.
GID_STORAGE_SIZE = 16
#: For a deliberate test only: another expected rclpy version or series than `RCLPY_SERIES`.
EXPECT_RCLPY_ENV = "BLADE_RCL_COMPAT_EXPECT_RCLPY"
#: Fields of ``rmw_message_info_t`` in ``rmw/types.h``, in order, as ``type name``.
EXPECTED_MESSAGE_INFO_FIELDS = (
    "rmw_time_point_value_t source_timestamp", "rmw_time_point_value_t received_timestamp",
    "uint64_t publication_sequence_number", "uint64_t reception_sequence_number",
    "rmw_gid_t publisher_gid", "bool from_intra_process")
#: Fields of ``rmw_gid_t``.
EXPECTED_GID_FIELDS = ("const char * implementation_identifier",
                       "uint8_t data[RMW_GID_STORAGE_SIZE]")
#: Distributions that carry rclpy, first found wins: the PyPI wheel (its version is the pin),
#: its inner wheel, rclpy's own egg-info (a colcon or /opt/ros install).
_RCLPY_DISTRIBUTIONS = ("ros-jazzy-rclpy", "ros-rclpy", "rclpy")
_TYPES_HEADER = Path("include", "rmw", "rmw", "types.h")


@dataclass(frozen=True)
class RmwLayout:
    """What the installed ``rmw/types.h`` declares (the parts this module mirrors)."""

    header: str
    gid_storage_size: int | None  # None: no RMW_GID_STORAGE_SIZE define found
    message_info_fields: tuple[str, ...]
    gid_fields: tuple[str, ...]


def installed_rclpy_version() -> str:
    """The version of the installed rclpy distribution (see `_RCLPY_DISTRIBUTIONS`).

    Raises:
        RclCompatError: no rclpy distribution is installed.
    """
    for name in _RCLPY_DISTRIBUTIONS:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    msg = ("rclpy is not installed (no distribution " + ", ".join(_RCLPY_DISTRIBUTIONS)
           + "): run tools/setup_ros.sh VENV (./run test does)")
    raise RclCompatError(msg)


def _loaded_library(name: str) -> Path | None:
    """Where the shared library ``name`` this process has mapped lives (Linux /proc)."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return None
    for line in maps.splitlines():
        path = line.rpartition(" ")[2]
        base = os.path.basename(path)
        if base == name or base.startswith(name + "."):
            return Path(path)
    return None


def _types_header() -> Path | None:
    """``rmw/types.h`` of the rmw this process loads (its prefix first), else of the first
    prefix of ``$AMENT_PREFIX_PATH`` or of this Python's prefix that has one."""
    prefixes: list[Path] = []
    with contextlib.suppress(OSError):  # (then: the other prefixes)
        ctypes.CDLL("librmw.so")  # rclpy loads it anyway; dlopen returns the same copy
    lib = _loaded_library("librmw.so")
    if lib is not None:
        prefixes.append(lib.resolve().parent.parent)
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                 if p]
    prefixes.append(Path(sys.prefix))
    for prefix in prefixes:
        if (prefix / _TYPES_HEADER).is_file():
            return prefix / _TYPES_HEADER
    return None


def _struct_fields(text: str, tag: str) -> tuple[str, ...]:
    """The fields of ``typedef struct ... tag { ... }`` in C header ``text`` (no comments),
    as ``type name`` with single spaces; empty when the struct is not there."""
    found = re.search(r"typedef\s+struct\s+(?:\w+\s+)?" + tag + r"\s*\{(.*?)\}", text, re.S)
    if found is None:
        return ()
    fields = (" ".join(f.replace("*", " * ").split()) for f in found.group(1).split(";"))
    return tuple(f for f in fields if f)


def installed_rmw_layout() -> RmwLayout:
    """``RMW_GID_STORAGE_SIZE`` and the mirrored structs' fields of the installed rmw.

    Raises:
        RclCompatError: no ``include/rmw/rmw/types.h`` found.
    """
    header = _types_header()
    if header is None:
        msg = ("cannot check the rmw this process loads: no include/rmw/rmw/types.h next to "
               "librmw.so, on $AMENT_PREFIX_PATH or in " + sys.prefix)
        raise RclCompatError(msg)
    text = header.read_text(errors="replace")
    text = re.sub(r"//[^\n]*", "", re.sub(r"/\*.*?\*/", "", text, flags=re.S))
    size = re.search(r"^\s*#\s*define\s+RMW_GID_STORAGE_SIZE\s+(\d+)[uU]?\s*$", text, re.M)
    return RmwLayout(str(header), None if size is None else int(size.group(1)),
                     _struct_fields(text, "rmw_message_info_s"),
                     _struct_fields(text, "rmw_gid_s"))


def _matches(expected: str, found: str) -> bool:
    want = expected.split(".")
    return found.split(".")[: len(want)] == want


def compatibility_error(rclpy_version: str, layout: RmwLayout, *,
                        expected_rclpy: str = RCLPY_SERIES) -> str:
    """Why this module cannot work with ``rclpy_version`` and ``layout`` (one line), or ""."""
    problems = []
    if not _matches(expected_rclpy, rclpy_version):
        series = "" if expected_rclpy.count(".") > 1 else ".x"
        source = "" if expected_rclpy == RCLPY_SERIES else f" (${EXPECT_RCLPY_ENV})"
        problems.append(f"rclpy {expected_rclpy}{series} expected{source}, found rclpy "
                        f"{rclpy_version}")
    if layout.gid_storage_size != GID_STORAGE_SIZE:
        problems.append(f"RMW_GID_STORAGE_SIZE {GID_STORAGE_SIZE} expected, found "
                        f"{layout.gid_storage_size or 'none'} in {layout.header}")
    for struct, want, have in (
            ("rmw_message_info_t", EXPECTED_MESSAGE_INFO_FIELDS, layout.message_info_fields),
            ("rmw_gid_t", EXPECTED_GID_FIELDS, layout.gid_fields)):
        if have != want:
            problems.append(f"{struct} {{{'; '.join(want)}}} expected, found "
                            f"{{{'; '.join(have) or 'no such struct'}}} in {layout.header}")
    if not problems:
        return ""
    return ("blade_ros.rcl_compat (written for rclpy " + RCLPY_SERIES + ".x, tested with "
            + RCLPY_TESTED + ") cannot use this ROS 2 installation: " + "; ".join(problems)
            + " (see tools/ros-constraints.txt)")


def _gate() -> None:
    expected = os.environ.get(EXPECT_RCLPY_ENV) or RCLPY_SERIES
    why = compatibility_error(installed_rclpy_version(), installed_rmw_layout(),
                              expected_rclpy=expected)
    if why:
        raise RclCompatError(why)


_gate()

# Only past the gate: rclpy's internals as the series checked above has them.
from rclpy.exceptions import InvalidHandle  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.subscription import Subscription  # noqa: E402

_WITH_INFO = Subscription.CallbackType.WithMessageInfo

# -- the wait set ------------------------------------------------------------------------------


def _handles(entities: Iterable[Any]) -> list[tuple[Any, Any, int]]:
    """(entity, its handle, the handle's pointer) of the entities not yet destroyed."""
    out = []
    for e in entities:
        try:
            handle = e.handle
            out.append((e, handle, handle.pointer))
        except InvalidHandle:
            continue
    return out


class WaitSet:
    """One rcl wait set over fixed entities, waited on repeatedly.

    Args:
        context: The rclpy context of the entities.
        subscriptions, timers, guards, clients, services: rclpy entities (destroyed ones are
            left out); a new `WaitSet` is needed when the set of entities changes.
        waitables: rclpy waitables (QoS event handlers ...), sized by their own counts.
    """

    def __init__(self, context: Context, *, subscriptions: Sequence[Any] = (),
                 timers: Sequence[Any] = (), guards: Sequence[Any] = (),
                 clients: Sequence[Any] = (), services: Sequence[Any] = (),
                 waitables: Sequence[Any] = ()) -> None:
        self._context: Any = context.handle
        self._subs = _handles(subscriptions)
        self._timers = _handles(timers)
        self._guards = _handles(guards)
        self._clients = _handles(clients)
        self._services = _handles(services)
        self._waitables = list(waitables)
        sizes = [len(self._subs), len(self._guards), len(self._timers), len(self._clients),
                 len(self._services), 0]
        for w in self._waitables:
            e = w.get_num_entities()
            sizes[0] += e.num_subscriptions
            sizes[1] += e.num_guard_conditions
            sizes[2] += e.num_timers
            sizes[3] += e.num_clients
            sizes[4] += e.num_services
            sizes[5] += e.num_events
        self._ws = _rclpy.WaitSet(*sizes, self._context)

    def wait(self, timeout_sec: float | None) -> None:
        """Wait up to ``timeout_sec`` (None or negative: forever, 0: not at all) until one of
        the entities is ready (or the context shuts down)."""
        ws = self._ws
        ws.clear_entities()
        for _, h, _ in self._subs:
            ws.add_subscription(h)
        for _, h, _ in self._timers:
            ws.add_timer(h)
        for _, h, _ in self._guards:
            ws.add_guard_condition(h)
        for _, h, _ in self._clients:
            ws.add_client(h)
        for _, h, _ in self._services:
            ws.add_service(h)
        for w in self._waitables:
            w.add_to_wait_set(ws)
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9)
        with self._context:
            ws.wait(timeout_ns)

    def _ready(self, entries: list[tuple[Any, Any, int]], kind: str) -> list[Any]:
        if not entries:
            return []
        ready = self._ws.get_ready_entities(kind)
        if not ready:
            return []
        pointers = set(ready)
        return [e for e, _, p in entries if p in pointers]

    def ready_waitables(self) -> list[Any]:
        """The waitables the last wait found ready (in the order given)."""
        return [w for w in self._waitables if w.is_ready(self._ws)]

    def ready_timers(self) -> list[Any]:
        """The timers rcl reported ready (a cancelled one can be among them: `advance_timer`)."""
        return self._ready(self._timers, "timer")

    def ready_subscriptions(self) -> list[Any]:
        """The subscriptions with messages queued at the last wait."""
        return self._ready(self._subs, "subscription")

    def ready_guards(self) -> list[Any]:
        """The guard conditions triggered (rcl resets them by the wait)."""
        return self._ready(self._guards, "guard_condition")

    def ready_clients(self) -> list[Any]:
        """The clients with a response queued."""
        return self._ready(self._clients, "client")

    def ready_services(self) -> list[Any]:
        """The services with a request queued."""
        return self._ready(self._services, "service")


# -- timers, clients, services -----------------------------------------------------------------


def advance_timer(timer: Any) -> bool:
    """Advance rclpy ``timer`` to its next period if it is due now; True when it was (run its
    callback then), False when it is not (cancelled: rcl can report those ready) or was
    destroyed."""
    try:
        handle = timer.handle
        with handle:
            if not handle.is_timer_ready():
                return False
            handle.call_timer()
    except InvalidHandle:
        return False
    return True


def take_response(client: Any) -> tuple[int, Any] | None:
    """The sequence number of the request answered and the response queued on rclpy
    ``client``, or None (nothing queued, or destroyed)."""
    try:
        handle = client.handle
        with handle:
            header, response = handle.take_response(client.srv_type.Response)
    except InvalidHandle:
        return None
    if header is None:
        return None
    return int(header.request_id.sequence_number), response


def take_request(service: Any) -> tuple[Any, Any] | None:
    """A request queued on rclpy ``service`` and its header (for ``service.send_response``),
    or None (nothing queued, or destroyed)."""
    try:
        handle = service.handle
        with handle:
            request, header = handle.service_take_request(service.srv_type.Request)
    except InvalidHandle:
        return None
    if header is None:
        return None
    return request, header


# -- subscriptions -----------------------------------------------------------------------------


def wants_message_info(sub: Any) -> bool:
    """Whether rclpy subscription ``sub``'s callback takes ``(message, info)``."""
    return sub._callback_type is _WITH_INFO


def take_message(sub: Any) -> tuple[Any, dict[str, Any]] | None:
    """One message queued on rclpy subscription ``sub`` (bytes for a raw one) and rclpy's
    info dict, or None (nothing queued, or destroyed)."""
    try:
        handle = sub.handle
        with handle:
            taken: tuple[Any, dict[str, Any]] | None = handle.take_message(sub.msg_type, sub.raw)
    except InvalidHandle:
        return None
    return taken


def take_messages(sub: Any, limit: int) -> list[tuple[Any, dict[str, Any]]]:
    """What is queued on ``sub`` now, as `take_message` gives it, at most ``limit``."""
    out: list[tuple[Any, dict[str, Any]]] = []
    try:
        handle = sub.handle
        msg_type, raw = sub.msg_type, sub.raw
        with handle:
            for _ in range(limit):
                taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                out.append(taken)
    except InvalidHandle:
        pass
    return out


# -- the take with the publisher's GID ---------------------------------------------------------

_RET_OK = 0
_RET_SUBSCRIPTION_TAKE_FAILED = 401  # rcl/types.h: nothing to take
_BUFFER_CAPACITY = 4096  # initial; rmw grows it for larger messages
#: A take buffer that rmw grew beyond this many bytes is shrunk back to `_BUFFER_CAPACITY`
#: once the subscription is drained (`take_with_source`): no buffer keeps the largest
#: message ever seen.
KEEP_CAPACITY = 64 * 1024
_SEQUENCE_UNSUPPORTED = 2**64 - 1  # RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED: rclpy's None
_GUARD = b"\xa5" * 32  # after the message info: a take must leave it as it is


class _Allocator(ctypes.Structure):  # rcutils_allocator_t
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t (EXPECTED_GID_FIELDS)
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * GID_STORAGE_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t (EXPECTED_MESSAGE_INFO_FIELDS)
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64), ("publisher_gid", _Gid),
                ("from_intra_process", ctypes.c_bool)]


class _Rcl:
    """The functions of librcl and librcutils called here (bound once per process)."""

    def __init__(self) -> None:
        # rclpy has loaded both already: dlopen by soname returns the loaded copies.
        self.rcl = ctypes.CDLL("librcl.so")
        self.rcutils = ctypes.CDLL("librcutils.so")
        self.rcutils.rcutils_get_default_allocator.restype = _Allocator
        self.rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        self.rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        self.rcutils.rcutils_uint8_array_resize.argtypes = [ctypes.POINTER(_Uint8Array),
                                                            ctypes.c_size_t]
        self.rcutils.rcutils_uint8_array_resize.restype = ctypes.c_int
        self.take = self.rcl.rcl_take_serialized_message
        self.take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                              ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        self.take.restype = ctypes.c_int
        try:  # glibc's; None elsewhere (musl frees to the kernel itself)
            self.malloc_trim: Any = ctypes.CDLL(None).malloc_trim
            self.malloc_trim.argtypes = [ctypes.c_size_t]
            self.malloc_trim.restype = ctypes.c_int
        except AttributeError:
            self.malloc_trim = None
        self.rmw_handle = self.rcl.rcl_publisher_get_rmw_handle
        self.rmw_handle.argtypes = [ctypes.c_void_p]
        self.rmw_handle.restype = ctypes.c_void_p
        self._gid_for_publisher: Any = None

    def gid_for_publisher(self, rmw_publisher: int, gid: _Gid) -> int:
        """``rmw_get_gid_for_publisher`` of the RMW rcl runs on (its library, loaded already:
        rcl links the implementation itself, librmw only declares the function)."""
        if self._gid_for_publisher is None:
            from rclpy.utilities import get_rmw_implementation_identifier

            name = f"lib{get_rmw_implementation_identifier()}.so"
            try:
                fn = ctypes.CDLL(name).rmw_get_gid_for_publisher
            except AttributeError:
                msg = f"{name} has no rmw_get_gid_for_publisher"
                raise OSError(msg) from None
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
            fn.restype = ctypes.c_int
            self._gid_for_publisher = fn
        rc: int = self._gid_for_publisher(rmw_publisher, ctypes.byref(gid))
        return rc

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
_failed = ""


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


def gid_take_unavailable_reason() -> str:
    """Why `take_with_source` cannot work in this process (librcl / librcutils not bound);
    empty when it can."""
    _lib()
    return _failed


def publisher_gid(pub: Any) -> bytes:
    """The GID (`GID_STORAGE_SIZE` bytes) of rclpy publisher ``pub``: what a subscriber's
    message info names as the ``publisher_gid`` of its messages (the writer of this process,
    whatever other participants call their nodes).

    Raises:
        OSError: rmw failed, or the binding is unavailable (`gid_take_unavailable_reason`).
    """
    lib = _lib()
    if lib is None:
        msg = f"publisher GID unavailable: {_failed}"
        raise OSError(msg)
    gid = _Gid()
    with pub.handle:
        rmw = lib.rmw_handle(pub.handle.pointer)
        rc = lib.gid_for_publisher(rmw, gid) if rmw else -1
    if rc != _RET_OK:
        msg = f"rmw_get_gid_for_publisher failed ({rc}) on {pub.topic_name}"
        raise OSError(msg)
    return bytes(gid.data)


def _shrink(lib: _Rcl, state: _TakeState, topic: str) -> None:
    """Shrink ``state``'s take buffer back to `_BUFFER_CAPACITY`, and hand what the C heap
    keeps of the large blocks freed to the kernel (``malloc_trim``: glibc keeps freed blocks
    below its mmap threshold, which a few large frees raise, for reuse)."""
    rc = lib.rcutils.rcutils_uint8_array_resize(ctypes.byref(state.arr), _BUFFER_CAPACITY)
    if rc != _RET_OK:
        msg = f"rcutils_uint8_array_resize failed ({rc}) on {topic}"
        raise OSError(msg)
    if lib.malloc_trim is not None:
        lib.malloc_trim(0)


class _TakeState:
    """Per subscription: its serialized-message buffer and its message info, followed by
    `_GUARD` (one take at a time: a subscription is spun by one executor)."""

    def __init__(self, lib: _Rcl) -> None:
        self.arr = lib.buffer()
        size = ctypes.sizeof(_MessageInfo)
        self.raw = ctypes.create_string_buffer(size + len(_GUARD))
        ctypes.memmove(ctypes.addressof(self.raw) + size, _GUARD, len(_GUARD))
        self.info = _MessageInfo.from_buffer(self.raw)
        self.guard_at = ctypes.addressof(self.raw) + size
        # Freed with this state (the subscription's): a finalizer keyed on the buffer itself
        # would keep it alive through its own argument until the interpreter exits.
        weakref.finalize(self, lib.rcutils.rcutils_uint8_array_fini, ctypes.byref(self.arr))


def take_with_source(sub: Any, max_bytes: int | None = None
                     ) -> tuple[bytes, dict[str, Any]] | None:
    """One message queued on raw subscription ``sub`` and its info: rclpy's keys and
    ``publisher_gid`` (`GID_STORAGE_SIZE` bytes); None when nothing is queued or ``sub`` was
    destroyed.

    A message of more than ``max_bytes`` serialized bytes (None: no limit) is not copied
    into Python: the data is ``b""`` and the info has ``oversized``, its size in bytes (the
    caller drops and counts it). rmw copies every message it hands over into the
    subscription's take buffer, growing the buffer as needed; a buffer grown beyond
    `KEEP_CAPACITY` is shrunk back by the take that finds the subscription drained (the
    executor's drain of every wake-up ends with one), so a burst of large messages grows it
    once, and no buffer keeps the largest message's size past the burst.

    Raises:
        OSError: rcl failed (not "nothing to take"), the take buffer could not be shrunk, or
            the binding is unavailable (`gid_take_unavailable_reason`).
        RclCompatError: rcl wrote past the message info (a layout this module does not know).
    """
    lib = _lib()
    if lib is None:
        msg = f"rcl take with publisher GID unavailable: {_failed}"
        raise OSError(msg)
    state: _TakeState | None = getattr(sub, "_blade_take_state", None)
    if state is None:
        state = _TakeState(lib)
        sub._blade_take_state = state
    try:
        handle = sub.handle
        with handle:
            rc = lib.take(handle.pointer, ctypes.byref(state.arr), ctypes.byref(state.info),
                          None)
    except InvalidHandle:
        return None
    if ctypes.string_at(state.guard_at, len(_GUARD)) != _GUARD:
        msg = (f"rcl_take_serialized_message on {sub.topic_name} wrote past the "
               f"rmw_message_info_t of blade_ros.rcl_compat ({ctypes.sizeof(_MessageInfo)} "
               "bytes): the installed rmw's struct is larger")
        raise RclCompatError(msg)
    if rc != _RET_OK:
        if rc == _RET_SUBSCRIPTION_TAKE_FAILED:
            if state.arr.buffer_capacity > KEEP_CAPACITY:  # drained: give the memory back
                _shrink(lib, state, sub.topic_name)
            return None
        msg = f"rcl_take_serialized_message failed ({rc}) on {sub.topic_name}"
        raise OSError(msg)
    info, arr = state.info, state.arr
    length = int(arr.buffer_length)
    oversized = max_bytes is not None and length > max_bytes
    data = b"" if oversized else ctypes.string_at(arr.buffer, length)
    pub_seq = info.publication_sequence_number
    rec_seq = info.reception_sequence_number
    out = {"source_timestamp": info.source_timestamp,
           "received_timestamp": info.received_timestamp,
           "publication_sequence_number": None if pub_seq == _SEQUENCE_UNSUPPORTED else pub_seq,
           "reception_sequence_number": None if rec_seq == _SEQUENCE_UNSUPPORTED else rec_seq,
           "publisher_gid": bytes(info.publisher_gid.data)}
    if oversized:
        out["oversized"] = length
    return data, out


def take_buffer_capacity(sub: Any) -> int:
    """The capacity (bytes) of the take buffer `take_with_source` keeps for ``sub`` (0 before
    its first take)."""
    state: _TakeState | None = getattr(sub, "_blade_take_state", None)
    return 0 if state is None else int(state.arr.buffer_capacity)

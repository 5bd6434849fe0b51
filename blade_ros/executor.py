"""`LoopExecutor`: a lean single-threaded executor for the loop's processes.

rclpy's ``SingleThreadedExecutor.spin_once`` rebuilds everything on every call: a new rcl
timer for the timeout, a new ``WaitSet``, an ``ExitStack`` entering every handle, a ``Task``
and a coroutine per callback, and it runs at most one callback per wait. Profiled here
(cProfile, 3 loop processes + recorder, lockstep): that machinery took about as much CPU as
the nodes' own work.

`LoopExecutor` keeps one wait set (`blade_ros.rcl_compat.WaitSet`) over the nodes' entities,
built again whenever rclpy reports a change (`wake`: timers, subscriptions ... created or
destroyed in a callback take effect at the next wait, as with rclpy), waits with the timeout
given to rcl directly, and then runs **every** ready callback of that wait: timers,
subscriptions (each drained of what is already queued, at most `DRAIN_LIMIT` messages),
guard conditions, clients (futures are completed), services (requests answered) and
waitables (QoS event handlers), in rclpy's order per node. What it needs of rclpy's and
rcl's internals is in `blade_ros.rcl_compat` (imported when an executor is made or a
subscription marked, so importing this module stays free of rclpy).

rclpy's own ``rclpy.experimental.EventsExecutor`` (in the pinned rclpy 7.1.6) does not run
the loop: it refuses guard conditions ("Guard conditions not supported"; the lockstep plant
pumps its steps with one) and raises ``SystemError`` in ``spin_once`` for a raw subscription
whose callback takes the message info (the loop nodes' and the recorder's kind). Run
``python bench/bench_executor.py`` to see that, and both executors side by side on a bare
3-process ring of typed subscriptions; `make_executor` offers ``loop`` (the default) and
``rclpy`` only.

Semantics kept: callbacks run in the calling thread one at a time (callback groups need no
arbitration); an exception raised in a callback propagates out of `spin_once`; entities
destroyed by an earlier callback of the same wake-up are skipped. Not supported: coroutine
callbacks that await (``async def`` callbacks that finish without suspending do run) and
``spin_until_future_complete``; the loop's nodes use neither.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Coroutine, Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

__all__ = [
    "DRAIN_LIMIT",
    "EXECUTORS",
    "EXECUTOR_ENV",
    "PROFILE_ENV",
    "LoopExecutor",
    "make_executor",
    "mark_subscription",
    "profiled",
    "take_queued",
]

#: Most messages one subscription hands over per wake-up (the others keep their turn).
DRAIN_LIMIT = 100
#: Attributes `mark_subscription` sets on a subscription (read by `LoopExecutor` and
#: `take_queued`).
_POLL_ONLY = "blade_poll_only"
_WITH_SOURCE = "blade_with_source"
_MAX_BYTES = "blade_max_bytes"


def mark_subscription(sub: Any, *, with_source: bool = False, poll_only: bool = False,
                      max_bytes: int | None = None) -> None:
    """How `LoopExecutor` and `take_queued` treat rclpy subscription ``sub``.

    Args:
        sub: A subscription (``with_source``: a raw one whose callback takes the info).
        with_source: Take its messages with the publisher's GID in the info
            (`blade_ros.rcl_compat.take_with_source`), when that works in this process
            (`blade_ros.rcl_compat.gid_take_unavailable_reason`); under rclpy's own executors
            the info has no ``publisher_gid``.
        poll_only: Do not wait on it: its node takes the queued messages itself
            (`take_queued`) when it needs them. The realtime plant reads its commands at each
            tick, so a command's arrival costs no wake-up of its own.
        max_bytes: With ``with_source``: a message of more serialized bytes is not copied
            into Python; its callback gets ``b""`` and ``info["oversized"]`` (its size), to
            drop and count it (`blade_ros.topics.max_message_bytes` gives a loop topic's
            bound). Under rclpy's own executors there is no such check.
    """
    setattr(sub, _WITH_SOURCE, with_source)
    setattr(sub, _POLL_ONLY, poll_only)
    setattr(sub, _MAX_BYTES, max_bytes)


def _run_to_end(result: Any) -> None:
    """Finish a coroutine that must not suspend (a waitable's ``execute``, an async callback)."""
    if not isinstance(result, Coroutine):
        return
    try:
        result.send(None)
    except StopIteration:
        return
    result.close()
    msg = "LoopExecutor: a coroutine callback awaited; use rclpy's executors for those"
    raise RuntimeError(msg)


class LoopExecutor:
    """A SingleThreadedExecutor replacement that runs all ready callbacks per wait (see the
    module docstring). API: `add_node`, `remove_node`, `get_nodes`, `spin_once`, `spin`,
    `wake`, `shutdown`; `messages_taken` counts the subscription messages it has taken.

    Raises:
        blade_ros.errors.RclCompatError: the installed rclpy / rmw is not the one
            `blade_ros.rcl_compat` is written for (its version gate).
    """

    def __init__(self, *, context: Context) -> None:
        from . import rcl_compat

        self.context = context
        self._compat = rcl_compat
        self._nodes: list[Node] = []
        self._wait_set: Any = None
        self._dirty = True  # the wait set must be built again (see `wake`)
        self._is_shutdown = False
        self.messages_taken = 0  # subscription messages taken, since the start

    # -- nodes -----------------------------------------------------------------------------
    def add_node(self, node: Node) -> bool:
        """Manage ``node``'s callbacks (also sets ``node.executor``, as rclpy does)."""
        if node in self._nodes:
            return False
        self._nodes.append(node)
        self._dirty = True
        anode: Any = node
        anode.executor = self  # the setter calls add_node again: already listed, returns
        return True

    def remove_node(self, node: Node) -> None:
        """Stop managing ``node``'s callbacks (no-op if it is not listed)."""
        if node in self._nodes:
            self._nodes.remove(node)
            self._dirty = True

    def get_nodes(self) -> list[Node]:
        """The nodes of this executor."""
        return list(self._nodes)

    def wake(self) -> None:
        """Called by rclpy whenever a node of this executor creates or destroys an entity:
        the wait set is built again before the next wait."""
        self._dirty = True

    def shutdown(self, timeout_sec: float | None = None) -> bool:  # noqa: ARG002 - rclpy's API
        """Stop spinning and drop the wait set (the nodes stay alive)."""
        self._is_shutdown = True
        for node in list(self._nodes):
            anode: Any = node
            if anode.executor is self:
                anode.executor = None
        self._nodes.clear()
        self._wait_set = None
        return True

    # -- spinning --------------------------------------------------------------------------
    def spin(self) -> None:
        """Run :meth:`spin_once` until the context shuts down or :meth:`shutdown` is called."""
        while self.context.ok() and not self._is_shutdown:
            self.spin_once()

    def _refresh(self) -> None:
        """Build the wait set over the nodes' entities (rclpy's order: node by node)."""
        self._dirty = False
        subs: list[Any] = []
        timers: list[Any] = []
        guards: list[Any] = []
        clients: list[Any] = []
        services: list[Any] = []
        waitables: list[Any] = []
        for node in self._nodes:
            subs += [s for s in node.subscriptions if not getattr(s, _POLL_ONLY, False)]
            timers += node.timers
            guards += node.guards
            clients += node.clients
            services += node.services
            waitables += node.waitables
        self._wait_set = self._compat.WaitSet(
            self.context, subscriptions=subs, timers=timers, guards=guards, clients=clients,
            services=services, waitables=waitables)

    def spin_once(self, timeout_sec: float | None = None) -> int:
        """Wait up to ``timeout_sec`` (None: forever) for work and run every ready callback.

        Returns:
            The number of callbacks run (0: timed out, or shut down).
        """
        if self._is_shutdown or not self.context.ok():
            return 0
        if self._dirty:
            self._refresh()
        ws = self._wait_set
        ws.wait(timeout_sec)
        if not self.context.ok():
            return 0
        compat = self._compat
        ran = 0
        for w in ws.ready_waitables():
            _run_to_end(w.execute(w.take_data()))
            ran += 1
        # Every kind's ready list is read before any callback of this wake-up runs.
        timers = ws.ready_timers()
        subs = ws.ready_subscriptions()
        guards = ws.ready_guards()
        clients = ws.ready_clients()
        services = ws.ready_services()
        for t in timers:
            if compat.advance_timer(t):
                _run_to_end(t.callback())
                ran += 1
        for s in subs:
            taken = take_queued(s)
            self.messages_taken += taken
            ran += taken
        for g in guards:
            g.callback()
            ran += 1
        for c in clients:
            ran += self._client(c)
        for v in services:
            ran += self._service(v)
        return ran

    def _client(self, client: Any) -> int:
        taken = self._compat.take_response(client)
        if taken is None:
            return 0
        sequence, response = taken
        try:
            future = client.get_pending_request(sequence)
        except KeyError:  # the request was cancelled
            return 0
        future.set_result(response)
        return 1

    def _service(self, service: Any) -> int:
        taken = self._compat.take_request(service)
        if taken is None:
            return 0
        request, header = taken
        response = service.callback(request, service.srv_type.Response())
        service.send_response(response, header)
        return 1


def take_queued(sub: Any, limit: int = DRAIN_LIMIT) -> int:
    """Run ``sub``'s callback on each message already queued on it (at most ``limit``);
    returns how many (what the executor does for a ready subscription). A raw subscription
    marked ``with_source`` (`mark_subscription`) gets the publisher's GID in its info, and
    no message above its ``max_bytes`` (``info["oversized"]``, the data empty).

    Raises:
        blade_ros.errors.RclCompatError: `blade_ros.rcl_compat`'s version gate refused.
    """
    from . import rcl_compat

    info = rcl_compat.wants_message_info(sub)
    take: Any
    if (info and getattr(sub, _WITH_SOURCE, False)
            and not rcl_compat.gid_take_unavailable_reason()):
        take = functools.partial(rcl_compat.take_with_source,
                                 max_bytes=getattr(sub, _MAX_BYTES, None))
    else:
        take = rcl_compat.take_message
    ran = 0
    for _ in range(limit):
        taken = take(sub)
        if taken is None:
            break
        _run_to_end(sub.callback(*taken) if info else sub.callback(taken[0]))
        ran += 1
    return ran


#: Environment variable naming a directory: `profiled` spin loops write ``<name>.prof`` there.
PROFILE_ENV = "BLADE_PROFILE_DIR"


@contextlib.contextmanager
def profiled(name: str) -> Iterator[None]:
    """Run the block under cProfile if ``$BLADE_PROFILE_DIR`` is set (the spin loop of a
    process, not its start-up), writing ``$BLADE_PROFILE_DIR/<name>.prof``.

    The profile counts the thread's CPU time (``time.thread_time``), not wall time: time
    blocked in a wait is not CPU the loop spends."""
    folder = os.environ.get(PROFILE_ENV)
    if not folder:
        yield
        return
    import cProfile
    import time

    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        prof.dump_stats(os.path.join(folder, f"{name}.prof"))


#: Environment variable choosing the executor of the loop processes: ``loop`` (default,
#: `LoopExecutor`) or ``rclpy`` (rclpy's SingleThreadedExecutor, for comparisons; rclpy's
#: EventsExecutor does not run the loop, see the module docstring).
EXECUTOR_ENV = "BLADE_EXECUTOR"


EXECUTORS = ("loop", "rclpy")


def make_executor(context: Context, kind: str | None = None) -> Any:
    """The executor of a loop process: ``kind`` (one of `EXECUTORS`), by default
    ``$BLADE_EXECUTOR`` (`EXECUTOR_ENV`), else ``loop``.

    Raises:
        ValueError: an unknown kind.
    """
    kind = os.environ.get(EXECUTOR_ENV, "loop") if kind is None else kind
    if kind == "loop":
        return LoopExecutor(context=context)
    if kind == "rclpy":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    msg = f"executor {kind!r} (${EXECUTOR_ENV}): expected 'loop' or 'rclpy'"
    raise ValueError(msg)

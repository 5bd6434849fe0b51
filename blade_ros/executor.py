"""`LoopExecutor`: a lean single-threaded executor for the loop's processes.

rclpy's ``SingleThreadedExecutor.spin_once`` rebuilds everything on every call: a new rcl
timer for the timeout, a new ``WaitSet``, an ``ExitStack`` entering every handle, a ``Task``
and a coroutine per callback, and it runs at most one callback per wait. Profiled here
(cProfile, 3 loop processes + recorder, lockstep): that machinery took about as much CPU as
the nodes' own work.

`LoopExecutor` keeps one ``_rclpy.WaitSet`` and the nodes' entity lists, read again whenever
rclpy reports a change (`wake`: timers, subscriptions ... created or destroyed in a callback
take effect at the next wait, as with rclpy), waits
with the timeout given to rcl directly, and then runs **every** ready callback of that wait:
timers, subscriptions (each drained of what is already queued, at most `DRAIN_LIMIT`
messages), guard conditions, clients (futures are completed), services (requests answered)
and waitables (QoS event handlers), in rclpy's order per node.

Semantics kept: callbacks run in the calling thread one at a time (callback groups need no
arbitration); an exception raised in a callback propagates out of `spin_once`; entities
destroyed by an earlier callback of the same wake-up are skipped. Not supported: coroutine
callbacks that await (``async def`` callbacks that finish without suspending do run) and
``spin_until_future_complete``; the loop's nodes use neither.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Coroutine, Iterator
from typing import TYPE_CHECKING, Any

from .sourcetake import WITH_SOURCE, available, take_with_source

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

__all__ = [
    "DRAIN_LIMIT",
    "EXECUTORS",
    "EXECUTOR_ENV",
    "POLL_ONLY",
    "PROFILE_ENV",
    "LoopExecutor",
    "make_executor",
    "profiled",
    "take_queued",
]

#: Most messages one subscription hands over per wake-up (the others keep their turn).
DRAIN_LIMIT = 100
#: A subscription with this attribute set true is not waited on by `LoopExecutor`: its node
#: takes the queued messages itself (`take_queued`) when it needs them — the realtime plant
#: reads its commands at each tick, so a command's arrival costs no wake-up of its own.
POLL_ONLY = "blade_poll_only"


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
    `wake`, `shutdown`."""

    def __init__(self, *, context: Context) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self.context = context
        self._rclpy = rclpy_implementation
        self._nodes: list[Node] = []
        self._wait_set: Any = None
        self._dirty = True  # the entity lists must be read again (see `wake`)
        self._entities: tuple[list[Any], ...] = ([], [], [], [], [], [])
        self._is_shutdown = False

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
        the entity lists are read again before the next wait."""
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
        """Read the nodes' entity lists and size the wait set for them."""
        self._dirty = False
        subs: list[Any] = []
        timers: list[Any] = []
        guards: list[Any] = []
        clients: list[Any] = []
        services: list[Any] = []
        waitables: list[Any] = []
        for node in self._nodes:
            subs += [s for s in node.subscriptions if not getattr(s, POLL_ONLY, False)]
            timers += node.timers
            guards += node.guards
            clients += node.clients
            services += node.services
            waitables += node.waitables
        sizes = [len(subs), len(guards), len(timers), len(clients), len(services), 0]
        for w in waitables:
            e = w.get_num_entities()
            sizes[0] += e.num_subscriptions
            sizes[1] += e.num_guard_conditions
            sizes[2] += e.num_timers
            sizes[3] += e.num_clients
            sizes[4] += e.num_services
            sizes[5] += e.num_events
        self._entities = (subs, timers, guards, clients, services, waitables)
        self._wait_set = self._rclpy.WaitSet(*sizes, self.context.handle)

    def spin_once(self, timeout_sec: float | None = None) -> int:
        """Wait up to ``timeout_sec`` (None: forever) for work and run every ready callback.

        Returns:
            The number of callbacks run (0: timed out, or shut down).
        """
        if self._is_shutdown or not self.context.ok():
            return 0
        if self._dirty:
            self._refresh()
        subs, timers, guards, clients, services, waitables = self._entities
        ws = self._wait_set
        ws.clear_entities()
        for s in subs:
            ws.add_subscription(s.handle)
        for t in timers:
            ws.add_timer(t.handle)
        for g in guards:
            ws.add_guard_condition(g.handle)
        for c in clients:
            ws.add_client(c.handle)
        for v in services:
            ws.add_service(v.handle)
        for w in waitables:
            w.add_to_wait_set(ws)
        if timeout_sec is None or timeout_sec < 0:
            timeout_ns = -1
        else:
            timeout_ns = int(timeout_sec * 1e9)
        ctx: Any = self.context.handle
        with ctx:
            ws.wait(timeout_ns)
        if not self.context.ok():
            return 0
        ran = 0
        for w in waitables:
            if w.is_ready(ws):
                _run_to_end(w.execute(w.take_data()))
                ran += 1
        ready_t = ws.get_ready_entities("timer") if timers else None
        ready_s = ws.get_ready_entities("subscription") if subs else None
        ready_g = ws.get_ready_entities("guard_condition") if guards else None
        ready_c = ws.get_ready_entities("client") if clients else None
        ready_v = ws.get_ready_entities("service") if services else None
        if ready_t:
            ran += self._timers(timers, set(ready_t))
        if ready_s:
            ran += self._subscriptions(subs, set(ready_s))
        if ready_g:
            for g in guards:
                if g.handle.pointer in ready_g:
                    g.callback()
                    ran += 1
        if ready_c:
            ran += self._clients(clients, set(ready_c))
        if ready_v:
            ran += self._services(services, set(ready_v))
        return ran

    @staticmethod
    def _timers(timers: list[Any], ready: set[int]) -> int:
        from rclpy.exceptions import InvalidHandle

        ran = 0
        for t in timers:
            try:
                with t.handle:
                    if t.handle.pointer not in ready or not t.handle.is_timer_ready():
                        continue  # (a cancelled timer can be reported ready by rcl)
                    t.handle.call_timer()
            except InvalidHandle:  # destroyed by an earlier callback of this wake-up
                continue
            _run_to_end(t.callback())
            ran += 1
        return ran

    @staticmethod
    def _subscriptions(subs: list[Any], ready: set[int]) -> int:
        from rclpy.exceptions import InvalidHandle

        ran = 0
        for s in subs:
            try:
                if s.handle.pointer not in ready:
                    continue
            except InvalidHandle:
                continue
            ran += take_queued(s)
        return ran

    @staticmethod
    def _clients(clients: list[Any], ready: set[int]) -> int:
        from rclpy.exceptions import InvalidHandle

        ran = 0
        for c in clients:
            try:
                with c.handle:
                    if c.handle.pointer not in ready:
                        continue
                    header, response = c.handle.take_response(c.srv_type.Response)
            except InvalidHandle:
                continue
            if header is None:
                continue
            try:
                future = c.get_pending_request(header.request_id.sequence_number)
            except KeyError:  # the request was cancelled
                continue
            future.set_result(response)
            ran += 1
        return ran

    @staticmethod
    def _services(services: list[Any], ready: set[int]) -> int:
        from rclpy.exceptions import InvalidHandle

        ran = 0
        for v in services:
            try:
                with v.handle:
                    if v.handle.pointer not in ready:
                        continue
                    request, header = v.handle.service_take_request(v.srv_type.Request)
            except InvalidHandle:
                continue
            if header is None:
                continue
            response = v.callback(request, v.srv_type.Response())
            v.send_response(response, header)
            ran += 1
        return ran



def take_queued(sub: Any, limit: int = DRAIN_LIMIT) -> int:
    """Run ``sub``'s callback on each message already queued on it (at most ``limit``);
    returns how many (what the executor does for a ready subscription). A raw subscription
    with `blade_ros.sourcetake.WITH_SOURCE` set gets the publisher's GID in its info."""
    from rclpy.exceptions import InvalidHandle
    from rclpy.subscription import Subscription

    handle = sub.handle
    info = sub._callback_type is Subscription.CallbackType.WithMessageInfo
    source = info and getattr(sub, WITH_SOURCE, False) and not available()
    ran = 0
    for _ in range(limit):
        try:
            if source:  # the publisher's GID too (blade_ros.sourcetake)
                taken = take_with_source(sub)
            else:
                with handle:
                    taken = handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:  # destroyed by an earlier callback
            break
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
#: `LoopExecutor`) or ``rclpy`` (rclpy's SingleThreadedExecutor, for comparisons).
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

"""Operator requests to a running node (`blade rearm`): `OperatorRequests`.

A running node's parameters are read-only; what an operator may change is this short list of
requests, each authenticated with the run's key (the codec's tag), meant for this node and
design, acted on at most once and only while fresh (:class:`blade_node_base.auth.RequestGuard`),
logged and counted. A request that fails a check is rejected and counted like any hostile
input.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from blade_ros import topics

from .auth import RequestGuard
from .node import LoopNode
from .wire import stamp_ns

__all__ = ["OperatorRequests"]


class OperatorRequests:
    """The ``operator_request`` input of ``node``: ``handlers`` maps a request name to what
    acting on it does (it returns "" when done, else why nothing was done).

    Attributes:
        acted: requests acted on, by name.
        declined: requests that passed every check but had nothing to act on, by name.
    """

    def __init__(self, node: LoopNode, handlers: dict[str, Callable[[], str]]) -> None:
        spec = topics.OPERATOR_REQUEST
        self.node, self.handlers = node, handlers
        self.codec = node.make_codec(spec)
        self.guard = RequestGuard()
        self.acted: dict[str, int] = {}
        self.declined: dict[str, int] = {}
        self.last = ""  # what became of the newest request acted on or declined
        node.subscribe_pinned(spec, self._on_request, pinned=False)

    def _on_request(self, data: bytes, info: dict[str, Any]) -> None:
        node, name = self.node, topics.OPERATOR_REQUEST.name
        msg = node.decode(self.codec, name, data)
        if msg is None:
            return
        reject = node.rejections.reject
        run = self.codec.verify(data, msg, info.get("publisher_gid"))
        if self.codec.auth is None or run != node.run.value:
            reject("unauthenticated" if run is None else "foreign_run",
                   f"{name} {msg.request!r}: no valid authentication tag of this run "
                   "(requests need the run's key)")
            return
        if msg.node != node.get_name():
            return  # another node's
        if msg.design != node.design.digest:
            reject("foreign_design", f"{name} {msg.request!r}: for design {msg.design[:12]}, "
                   f"this node runs {node.design.digest[:12]}")
            return
        why = self.guard.admit(int(msg.k), stamp_ns(msg.header.stamp), time.time_ns())
        if why:
            reject("stale_request", f"{name} {msg.request!r} refused: {why}")
            return
        handler = self.handlers.get(str(msg.request))
        if handler is None:
            reject("unknown_request", f"{name} {msg.request!r}: this node acts on "
                   f"{', '.join(sorted(self.handlers)) or 'no request'}")
            return
        why = handler()
        book = self.declined if why else self.acted
        book[msg.request] = book.get(msg.request, 0) + 1
        self.last = f"{msg.request}: " + (f"nothing done, {why}" if why else "done")
        node.log.warning(f"operator request {self.last}")
        node.publish_diagnostics()

    def counters(self) -> dict[str, Any]:
        """The requests acted on and declined, by name."""
        return {"operator_requests": self.acted, "operator_requests_declined": self.declined,
                "operator_last_request": self.last}

"""An operator's requests to a running loop (`blade rearm`): `send_request`.

The request goes out on ``operator_request`` signed with the run's key
(:class:`blade_node_base.requests.OperatorRequests` checks it); the answer is read from the
node's ``/diagnostics`` (its counters of requests acted on and declined), so the operator
learns whether anything was done.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from typing import Any

__all__ = ["OPERATOR_NODE", "Operator", "RequestOutcome", "send_request"]


@dataclass(frozen=True)
class RequestOutcome:
    """What became of a request: ``done`` (acted on), ``declined`` (checked, nothing to do:
    ``detail`` says why) or neither (no answer: ``detail`` says what was seen)."""

    done: bool
    declined: bool
    detail: str


def _counters(status: Any) -> dict[str, Any]:
    out = {}
    for kv in status.values:
        try:
            out[kv.key] = json.loads(kv.value)
        except ValueError:
            out[kv.key] = kv.value
    return out


#: The operator's node name (one profile in the SROS2 policy: ``/blade_operator``).
OPERATOR_NODE = "blade_operator"


class Operator:
    """The operator's node on ``context``: it reads ``/diagnostics`` and may publish
    ``operator_request`` (nothing else)."""

    def __init__(self, context: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
        from rclpy.node import Node

        from blade_node_base.wire import pub_options
        from blade_ros import topics

        spec = topics.OPERATOR_REQUEST
        self.node = Node(OPERATOR_NODE, context=context)
        self.seen: dict[str, dict[str, Any]] = {}  # node name -> its newest counters
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name,
                                      self._on_diagnostics,
                                      topics.qos_profile(topics.DIAGNOSTICS.qos))
        self.pub = self.node.create_publisher(topics.message_class(spec.type_name), spec.name,
                                              topics.qos_profile(spec.qos), **pub_options())
        from blade_ros.rcl_compat import publisher_gid

        #: the GID of its request publisher (the requests' tags carry it)
        self.gid = publisher_gid(self.pub)

    def _on_diagnostics(self, msg: Any) -> None:
        for st in msg.status:
            name = st.name.split(":", 1)[0]
            self.seen[name] = {**_counters(st), "digest": st.hardware_id}


def send_request(key: bytes, request: str, node: str = "lqr", timeout: float = 10.0
                 ) -> RequestOutcome:
    """Send ``request`` to the running node ``node`` (its name) of the loop on this process's
    ROS domain, authenticated with the run's ``key``, and wait up to ``timeout`` s for its
    diagnostics to say what it did."""
    from blade_node_base.auth import Authenticator
    from blade_node_base.wire import FlatCodec, RunIdentity, header_at
    from blade_ros import topics
    from blade_ros.session import ros_session

    spec = topics.OPERATOR_REQUEST
    with ros_session(["blade_rearm"]) as (context, stop):
        from rclpy.executors import SingleThreadedExecutor

        op = Operator(context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(op.node)
        pub = op.pub
        try:
            end = time.monotonic() + timeout
            while not stop["signal"] and time.monotonic() < end and not (
                    node in op.seen and pub.get_subscription_count()):
                executor.spin_once(timeout_sec=0.1)
            if node not in op.seen:
                return RequestOutcome(False, False, f"no diagnostics of a node {node!r} within "
                                      f"{timeout:g} s (ROS_DOMAIN_ID="
                                      f"{os.environ.get('ROS_DOMAIN_ID', '0')})")
            before = op.seen[node]
            codec = FlatCodec(spec.type_name, Authenticator(key, spec.name),
                              RunIdentity(bytes.fromhex(str(before.get("run") or ""))))
            codec.writer = op.gid
            acted = dict(before.get("operator_requests") or {})
            declined = dict(before.get("operator_requests_declined") or {})
            now = time.time_ns()
            pub.publish(codec.encode({"header": header_at(now), "k": now // 1000,
                                      "request": request, "node": node,
                                      "design": str(before["digest"])}))
            while not stop["signal"] and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.1)
                seen = op.seen[node]
                if (seen.get("operator_requests") or {}).get(request, 0) > acted.get(request, 0):
                    return RequestOutcome(True, False, str(seen.get("operator_last_request")))
                if ((seen.get("operator_requests_declined") or {}).get(request, 0)
                        > declined.get(request, 0)):
                    return RequestOutcome(False, True, str(seen.get("operator_last_request")))
            rejected = op.seen[node].get("rejected") or {}
            return RequestOutcome(False, False, f"{node} did not act on the request within "
                                  f"{timeout:g} s (its rejections: {rejected}; is the key the "
                                  "run's?)")
        finally:
            executor.shutdown()
            op.node.destroy_node()  # type: ignore[no-untyped-call]

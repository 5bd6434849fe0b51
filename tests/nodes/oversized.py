"""A keyless peer that sends oversized loop messages, in its own process.

For ``tests/nodes/test_oversized.py`` and ``bench/bench_oversized.py``::

    python -m tests.nodes.oversized --count N --doubles M [--topics a,b] [--start K]

Once the plant has published step ``--start`` and every loop reader of the chosen topics is
matched, it publishes ``--count`` messages per topic whose first array field holds ``--doubles``
float64 (10**7 doubles: 80 MB a message), the right design digest (``--digest``) and no
authentication tag (it has no key), each topic from a writer of its own with the loop's
lockstep QoS (reliable); then it waits until every reader acknowledged them (or
``--timeout``), prints one JSON line of what it sent and exits.

``--pace burst`` (default) publishes a topic's messages back to back (its writer keeps them
all: KEEP_LAST ``--count``), ``--pace acked`` waits for each to be acknowledged before the
next.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

#: The loop topics and the node reading each in the three-node set.
READERS = {"sensor_voltages": "estimator", "actuator_command": "blade_sim",
           "modal_estimate": "lqr"}


def _fields(topic: str, k: int, doubles: int, digest: str) -> dict[str, Any]:
    import numpy as np

    t = round(k * 1e6)  # lockstep sim time of step k at 1 kHz (ns)
    header = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""}
    big = np.full(doubles, 1e-3)
    if topic == "sensor_voltages":
        return {"header": header, "k": k, "us": big, "applied_k": -1, "applied_ua_dot": [],
                "design": digest}
    if topic == "actuator_command":
        return {"header": header, "k": k, "ua_dot": big, "ua": [], "design": digest}
    return {"header": header, "k": k, "x_hat": big, "innovation_norm": 0.0,
            "covariance_trace": 0.0, "design": digest}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--digest", required=True)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--doubles", type=int, default=10**7)
    ap.add_argument("--topics", default="sensor_voltages,actuator_command,modal_estimate")
    ap.add_argument("--start", type=int, default=200)
    ap.add_argument("--pace", choices=("burst", "acked"), default="burst")
    ap.add_argument("--timeout", type=float, default=300.0)
    args = ap.parse_args()
    names = [t for t in args.topics.split(",") if t]

    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from blade_node_base.wire import FlatCodec
    from blade_ros import topics

    rclpy.init()
    node = Node("oversized_peer")
    end = time.monotonic() + args.timeout
    specs = {n: topics.by_name(n) for n in names}
    depth = args.count if args.pace == "burst" else 1
    qos = QoSProfile(depth=depth,  # type: ignore[no-untyped-call]
                     reliability=ReliabilityPolicy.RELIABLE)
    pubs = {n: node.create_publisher(topics.message_class(s.type_name), n, qos)
            for n, s in specs.items()}
    seen = {"k": -1}

    def on_sensor(data: bytes) -> None:
        seen["k"] = max(seen["k"], FlatCodec(topics.SENSOR_VOLTAGES.type_name).decode(data).k)

    node.create_subscription(topics.message_class(topics.SENSOR_VOLTAGES.type_name),
                             "sensor_voltages", on_sensor,
                             topics.qos_profile(topics.SENSOR_VOLTAGES.qos), raw=True)

    def matched(topic: str) -> bool:
        subs = node.get_subscriptions_info_by_topic(topic)
        return (any(e.node_name == READERS[topic] for e in subs)
                and pubs[topic].get_subscription_count() >= len(subs))

    while time.monotonic() < end and (seen["k"] < args.start
                                      or not all(matched(n) for n in names)):
        rclpy.spin_once(node, timeout_sec=0.01)
    k = max(seen["k"], 0)
    sent: dict[str, Any] = {"count": args.count, "doubles": args.doubles, "from_step": k,
                            "bytes": {}, "sent": {}, "acked": {}}
    t0 = time.monotonic()
    for n, spec in specs.items():
        data = FlatCodec(spec.type_name).encode(_fields(n, k + 1, args.doubles, args.digest))
        sent["bytes"][n] = len(data)
        sent["sent"][n] = 0
        for _ in range(args.count):
            pubs[n].publish(data)
            sent["sent"][n] += 1
            if args.pace == "acked":
                pubs[n].wait_for_all_acked(Duration(
                    seconds=max(end - time.monotonic(), 0.0)))
        del data
    for n in names:
        sent["acked"][n] = bool(pubs[n].wait_for_all_acked(Duration(
            seconds=max(end - time.monotonic(), 0.0))))
    sent["seconds"] = round(time.monotonic() - t0, 3)
    sent["finished_at"] = time.time()
    print(json.dumps(sent), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A keyless relay on the loop's domain, in its own process: it subscribes to the loop topics
and publishes every message it receives again, byte for byte, from its own writers
(``python -m tests.nodes.relay --seconds S``). The bytes are authentic; the writer is not.

Prints one JSON line: messages relayed per topic.
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from typing import Any

TOPICS = ("sensor_voltages", "modal_estimate", "actuator_command")


def main() -> int:
    import rclpy
    from rclpy.node import Node

    from blade_ros import topics

    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    rclpy.init()
    node = Node("relay")
    relayed = dict.fromkeys(TOPICS, 0)
    for name in TOPICS:
        spec = topics.by_name(name)
        assert spec is not None
        cls = topics.message_class(spec.type_name)
        pub = node.create_publisher(cls, name, topics.qos_profile(spec.qos))

        def forward(data: bytes, pub: Any = pub, name: str = name) -> None:
            pub.publish(data)
            relayed[name] += 1

        node.create_subscription(cls, name, forward, topics.qos_profile(spec.qos), raw=True)
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda signum, _frame: stop.append(signum))
    end = time.monotonic() + args.seconds
    while time.monotonic() < end and not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(relayed), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

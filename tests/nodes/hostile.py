"""A hostile peer for the multi-process tests: another process on the loop's domain that
attacks the loop topics with real rclpy publishers (``python -m tests.nodes.hostile``).

Phases, started once the plant has published step ``--start``:

1. ``forge`` (``--forge-seconds``): answers every sensor step k with an
   ``actuator_command`` of step k at 1e7 V/s, the right design digest, and a made-up
   authentication tag (no key);
2. ``poison``, once the estimator and the plant are matched readers of its keyed writers:
   with the run key if given (``--key``: an insider, which also reads the run's identity off
   the plant's messages and signs as its own writers), one sensor message of step k + 500,
   one of a foreign design, one command of a foreign design;
3. ``flood`` (``--flood N`` messages in ``--flood-seconds``): stale commands with the right
   digest, as fast as asked.

It prints one JSON line of what it sent, then exits.
"""

from __future__ import annotations

import argparse
import json
import struct
import time
from typing import Any


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--digest", required=True)
    ap.add_argument("--key", default=None)
    ap.add_argument("--start", type=int, default=50)
    ap.add_argument("--forge-seconds", type=float, default=1.0)
    ap.add_argument("--flood", type=int, default=20000)
    ap.add_argument("--flood-seconds", type=float, default=2.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()

    import rclpy
    from rclpy.node import Node

    from blade_node_base.auth import Authenticator, read_key
    from blade_node_base.wire import FlatCodec, RunIdentity
    from blade_ros import topics
    from blade_ros.rcl_compat import publisher_gid

    rclpy.init()
    node = Node("intruder")
    key = None if args.key is None else read_key(args.key)
    specs = {s.name: s for s in (topics.SENSOR_VOLTAGES, topics.ACTUATOR_COMMAND)}
    def writers() -> dict[str, Any]:
        return {n: node.create_publisher(topics.message_class(s.type_name), n,
                                         topics.qos_profile(s.qos)) for n, s in specs.items()}

    pubs, pubs_keyed = writers(), writers()  # the keyed phases from other writers (GIDs)
    plain = {n: FlatCodec(s.type_name) for n, s in specs.items()}
    run = RunIdentity()  # the run's identity, read off the plant's messages (it is no secret)
    keyed = {n: FlatCodec(s.type_name, None if key is None else Authenticator(key, n), run)
             for n, s in specs.items()}
    for n, codec in keyed.items():
        codec.writer = publisher_gid(pubs_keyed[n])
    seen: dict[str, Any] = {"k": -1, "stamp": None}
    sent = {"forged": 0, "poison": 0, "flood": 0}
    forge_until = [0.0]

    def header(k: int) -> dict[str, Any]:
        t = round(k * 1e6)  # lockstep sim time of step k at 1 kHz (ns)
        return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""}

    def command(k: int, rate: float, digest: str, codec: FlatCodec) -> bytes:
        data = codec.encode({"header": header(k), "k": k, "ua_dot": [rate] * 24,
                             "ua": [0.0] * 24, "design": digest})
        if codec.auth is None:  # a made-up tag in place of the empty one
            tag = b"f" * 64 + b"\0"
            data = data[:-5] + struct.pack("<I", len(tag)) + tag
        return data

    def on_sensor(data: bytes) -> None:
        msg = plain["sensor_voltages"].decode(data)
        k = int(msg.k)
        if run.value is None and "." in str(msg.auth):
            run.value = bytes.fromhex(str(msg.auth).split(".", 1)[0])
        seen["k"] = max(seen["k"], k)
        if time.monotonic() < forge_until[0]:
            pubs["actuator_command"].publish(command(k, 1e7, args.digest,
                                                    plain["actuator_command"]))
            sent["forged"] += 1

    node.create_subscription(topics.message_class(topics.SENSOR_VOLTAGES.type_name),
                             "sensor_voltages", on_sensor,
                             topics.qos_profile(topics.SENSOR_VOLTAGES.qos), raw=True)
    end = time.monotonic() + args.timeout
    while seen["k"] < args.start and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    forge_until[0] = time.monotonic() + args.forge_seconds
    while time.monotonic() < forge_until[0]:
        rclpy.spin_once(node, timeout_sec=0.01)
    # the keyed writers send only once the loop's readers are in the graph and matched: on
    # a loaded machine this process can discover the estimator seconds after the plant
    readers = {"sensor_voltages": "estimator", "actuator_command": "blade_sim"}

    def matched(topic: str) -> bool:
        subs = node.get_subscriptions_info_by_topic(topic)
        return (any(e.node_name == readers[topic] for e in subs)
                and pubs_keyed[topic].get_subscription_count() >= len(subs))

    while time.monotonic() < end and not all(matched(n) for n in readers):
        rclpy.spin_once(node, timeout_sec=0.01)
    k = seen["k"]
    sv = keyed["sensor_voltages"]
    for kk, digest in ((k + 500, args.digest), (k + 1, "0" * 64)):
        pubs_keyed["sensor_voltages"].publish(sv.encode({
            "header": header(kk), "k": kk, "us": [1e-3] * 24, "applied_k": -1,
            "applied_ua_dot": [0.0] * 24, "design": digest}))
        sent["poison"] += 1
    pubs_keyed["actuator_command"].publish(command(k + 1, 1e7, "0" * 64,
                                                   keyed["actuator_command"]))
    sent["poison"] += 1
    stale = command(max(k - 1, 0), 1e7, args.digest, keyed["actuator_command"])
    t0 = time.monotonic()
    for i in range(args.flood):
        pubs_keyed["actuator_command"].publish(stale)
        lag = t0 + (i + 1) * args.flood_seconds / args.flood - time.monotonic()
        if lag > 0.001:
            time.sleep(lag)
    sent["flood"] = args.flood
    sent["flood_seconds"] = round(time.monotonic() - t0, 3)
    print(json.dumps(sent), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

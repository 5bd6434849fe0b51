"""A keyless peer on the loop's domain, in its own process: it calls ``set_parameters`` on
every declared parameter of every loop node it finds (each with a new value of its type),
and sets ``monitor_reset`` (the parameter that re-armed the monitor once) again and again.

    python -m tests.nodes.peer --seconds S

Prints one JSON line: per node, the parameters tried and how many sets succeeded.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

NODES = ("blade_sim", "estimator", "lqr")


def _other(value: Any) -> Any:
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value * 2 + 1
    if isinstance(value, str):
        return value + "x"
    if isinstance(value, list):
        return value[:1] * 2
    return value


def main() -> int:
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
    from rclpy.parameter import Parameter, parameter_value_to_python

    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("peer")

    def call(cli: Any, req: Any) -> Any:
        if not cli.wait_for_service(timeout_sec=1.0):
            return None
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
        return fut.result()

    out: dict[str, Any] = {}
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        for name in NODES:
            listed = call(node.create_client(ListParameters, f"/{name}/list_parameters"),
                          ListParameters.Request())
            if listed is None:
                continue
            names = list(listed.result.names)
            setter = node.create_client(SetParameters, f"/{name}/set_parameters")
            params = [Parameter("monitor_reset", value=True)]
            if name not in out:  # every declared parameter, once
                got = call(node.create_client(GetParameters, f"/{name}/get_parameters"),
                           GetParameters.Request(names=names))
                values = [parameter_value_to_python(v) for v in got.values] if got else []
                params += [Parameter(n, value=_other(v)) for n, v in zip(names, values,
                                                                          strict=True)]
            req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
            res = call(setter, req)
            entry = out.setdefault(name, {"declared": len(names), "tried": 0, "succeeded": 0})
            entry["tried"] += len(params)
            entry["succeeded"] += sum(bool(r.successful) for r in (res.results if res else []))
        time.sleep(0.2)
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

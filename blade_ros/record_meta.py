"""What a recording says about its run besides the messages: the software that made it
(`software_info`), the media type of an attachment (`media_type`), the QoS its topics'
publishers offer (`offered_qos`) and the other nodes' parameters at the end
(`snapshot_node_parameters`)."""

from __future__ import annotations

import json
import platform
import time
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from blade_model import provenance
from blade_ros.bag_folder import INFINITE_DURATION
from blade_ros.topics import TopicSpec, qos_settings

__all__ = ["media_type", "offered_qos", "snapshot_node_parameters", "software_info"]


def software_info() -> dict[str, str]:
    """Versions of this software and of its ROS stack, and the git commit if available
    (`blade_model.provenance`)."""
    info = {"python": platform.python_version(), "host": platform.node(),
            f"version.{provenance.DISTRIBUTION}": provenance.version()}
    for dist in ("ros-jazzy-rclpy", "mcap"):
        try:
            info[f"version.{dist}"] = importlib_metadata.version(dist)
        except importlib_metadata.PackageNotFoundError:
            info[f"version.{dist}"] = "not installed"
    git = provenance.git_commit()
    if git is None:
        info["git.commit"] = "unknown"
    else:
        info["git.commit"] = git[0]
        info["git.dirty"] = "true" if git[1] else "false"
    return info


def media_type(path: Path) -> str:
    """The media type of an attached file, from its suffix."""
    return {
        ".yaml": "application/yaml", ".yml": "application/yaml", ".json": "application/json",
        ".txt": "text/plain", ".csv": "text/csv",
    }.get(path.suffix.lower(), "application/octet-stream")


def snapshot_node_parameters(node: Any, executor: Any, timeout: float
                             ) -> dict[str, dict[str, str]]:
    """Parameters of the other nodes in ``node``'s graph (name -> value as YAML), best
    effort, asked through their parameter services while spinning ``executor``."""
    from rcl_interfaces.srv import (  # type: ignore[import-untyped]
        GetParameters,
        ListParameters,
    )
    from rclpy.parameter import parameter_value_to_python

    def call(client: Any, request: Any) -> Any:
        future = client.call_async(request)
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return future.result() if future.done() else None

    own = node.get_fully_qualified_name()
    deadline = time.monotonic() + timeout
    result: dict[str, dict[str, str]] = {}
    for name, ns in node.get_node_names_and_namespaces():
        fqn = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
        if fqn == own or name.startswith("_"):
            continue
        values: dict[str, str] = {}
        list_cli = node.create_client(ListParameters, f"{fqn}/list_parameters")
        get_cli = node.create_client(GetParameters, f"{fqn}/get_parameters")
        try:
            if not list_cli.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                result[fqn] = {"_error": "parameter services not available"}
                continue
            names = call(list_cli, ListParameters.Request())
            if names is None:
                result[fqn] = {"_error": "list_parameters timed out"}
                continue
            req = GetParameters.Request(names=list(names.result.names))
            got = call(get_cli, req)
            if got is None:
                result[fqn] = {"_error": "get_parameters timed out"}
                continue
            for pname, pvalue in zip(req.names, got.values, strict=True):
                values[pname] = json.dumps(parameter_value_to_python(pvalue), default=str)
            result[fqn] = values
        finally:
            node.destroy_client(list_cli)
            node.destroy_client(get_cli)
    return result


def offered_qos(node: Any, topic: str, spec: TopicSpec) -> list[dict[str, Any]]:
    """The QoS profiles ``topic``'s publishers offer now, as rosbag2 v9 dicts (the table's
    profile when none is in ``node``'s graph)."""
    from rclpy.duration import Infinite

    def duration(d: Any) -> dict[str, int]:
        ns = int(d.nanoseconds)
        if ns >= Infinite.nanoseconds:
            return dict(INFINITE_DURATION)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    profiles = []
    for info in node.get_publishers_info_by_topic(topic):
        q = info.qos_profile
        profiles.append({
            "history": q.history.name.lower(), "depth": q.depth,
            "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": duration(q.deadline), "lifespan": duration(q.lifespan),
            "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": duration(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
        })
    return profiles or [qos_settings(spec.qos)]

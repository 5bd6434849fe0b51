"""SROS2 policy files of the loop's node set, and the commands that turn them into a keystore.

The Fast DDS of this platform's PyPI ROS 2 wheels is built without DDS Security, so SROS2
cannot run here; on a stock ROS 2 install (DDS Security enabled) these files secure the node
set. They are SROS2 *policy* files (``<policy version="0.2.0">``, the input of
``ros2 security create_permission`` and ``generate_artifacts -p``; schema:
``sros2/policy/schemas/policy.xsd`` of the sros2 package), one enclave per node process:

- ``/blade_sim``: the plant node ``blade_sim``, and the recorder ``blade_recorder`` that
  ``blade loop --record`` composes into the plant's process (an enclave belongs to the
  process, its rclpy context, so a composed node shares the plant's);
- ``/estimator``, ``/lqr``: the controller nodes;
- ``/blade_recorder``: the recorder as a process of its own (``ros2 run blade_recorder
  record``, ``blade loop --recorder process``).

Each node may publish and subscribe exactly the topics it uses (names from
`blade_ros.topics`; who uses which is read from the nodes' code, `ENDPOINTS`), plus what every
rclpy node of the set uses: ``/rosout`` and ``/parameter_events`` (published), ``/clock``
(subscribed by rclpy's time source with ``use_sim_time:=true``) and its own parameter and
type-description services (served); the recorder also calls the other nodes'
``list_parameters`` and ``get_parameters`` (its end-of-run parameter snapshot). Topic names
are relative, so the profiles' ``ns`` (``--namespace``) places the whole set; ``~/`` is the
node's own name. sros2 adds the ``ros_discovery_info`` topic for rmw_fastrtps_cpp itself.

Files written to OUT_DIR (default ``tools/sros2/``; the checked-in ones are regenerated and
compared by tests/ros/test_sros2_policy.py):

- ``policy.xml``: both topologies (what ``blade loop --topology auto`` may start);
- ``policy.three-node.xml``: plant, estimator, LQR (the LQR subscribes ``modal_estimate``);
- ``policy.fused.xml``: plant and the fused controller (the LQR subscribes
  ``sensor_voltages`` and may publish ``modal_estimate``; no estimator enclave).

Then it prints (never runs) the stock ROS 2 commands: keystore, enclaves, permissions, the
security environment variables and the ``ros2 run ... --ros-args --enclave`` lines.

    python tools/sros2_policy.py [OUT_DIR] [--namespace NS] [--keystore DIR] [--quiet]
"""

from __future__ import annotations

import argparse
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

try:
    from blade_ros import topics
except ImportError:  # run from a checkout without the project installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from blade_ros import topics

__all__ = [
    "ENCLAVES",
    "ENDPOINTS",
    "FILES",
    "PLANT_LOCAL_TOPICS",
    "POLICY_VERSION",
    "TOPOLOGIES",
    "Profile",
    "Use",
    "commands",
    "enclaves",
    "main",
    "policy_xml",
    "render",
]

#: The policy format version sros2's schema fixes (``policy.xsd``: ``fixed="0.2.0"``).
POLICY_VERSION = "0.2.0"
#: The node topologies, and the policy file of each ("both": their union).
TOPOLOGIES = ("both", "three-node", "fused")
FILES = {"both": "policy.xml", "three-node": "policy.three-node.xml",
         "fused": "policy.fused.xml"}

PLANT, ESTIMATOR, LQR, RECORDER = "blade_sim", "estimator", "lqr", "blade_recorder"
#: The operator's tool (``blade rearm``; blade_bringup.operator.OPERATOR_NODE).
OPERATOR = "blade_operator"
#: Recorder composed into the plant's process (``blade loop --record``, ``record_output``).
COMPOSED_RECORDER = "blade_recorder (composed)"

#: Enclave of each node process -> the nodes in it (node name, key into `ENDPOINTS`).
ENCLAVES: dict[str, tuple[tuple[str, str], ...]] = {
    "/blade_sim": ((PLANT, PLANT), (RECORDER, COMPOSED_RECORDER)),
    "/estimator": ((ESTIMATOR, ESTIMATOR),),
    "/lqr": ((LQR, LQR),),
    "/blade_recorder": ((RECORDER, RECORDER),),
    "/blade_operator": ((OPERATOR, OPERATOR),),
}
#: The package and executable of each enclave's process (``ros2 run PKG EXE``).
EXECUTABLES = {"/blade_sim": ("blade_sim_node", "blade_sim"),
               "/estimator": ("estimator_node", "estimator"),
               "/lqr": ("lqr_node", "lqr"),
               "/blade_recorder": ("blade_recorder", "record")}
#: Enclaves of processes that are no ``ros2 run`` executable: how they are started (the
#: enclave then comes from ``ROS_SECURITY_ENCLAVE_OVERRIDE``).
TOOLS = {"/blade_operator": "blade rearm --key KEY"}

#: Every rclpy node: rcl's rosout logger and rclpy's parameter-event publisher.
COMMON_PUBLISH = ("/rosout", "/parameter_events")
#: rclpy's time source subscribes ``/clock`` when the node runs with ``use_sim_time:=true``.
COMMON_SUBSCRIBE = (topics.CLOCK.name,)
#: rclpy's parameter services (``start_parameter_services``) and the type-description
#: service rcl serves in Jazzy (``start_type_description_service``, default true).
COMMON_REPLY = ("~/describe_parameters", "~/get_parameter_types", "~/get_parameters",
                "~/list_parameters", "~/set_parameters", "~/set_parameters_atomically",
                "~/get_type_description")
#: The services of the other nodes the recorder calls at the end (``node_parameters``).
RECORDER_CALLS = ("list_parameters", "get_parameters")
#: The topics a recorder composed into the plant's process gets from the plant directly,
#: without subscribing (``blade_sim_node.node.LOCAL_TOPICS``; the test keeps them equal).
PLANT_LOCAL_TOPICS = (topics.SENSOR_VOLTAGES.name, topics.DISTURBANCE.name,
                      topics.PLANT_STATE.name, topics.ACTUATOR_COMMAND.name, topics.CLOCK.name)


@dataclass(frozen=True)
class Use:
    """The loop topics one node publishes and subscribes (besides `COMMON_PUBLISH` etc.).

    Attributes:
        publish: Topic names it creates publishers on.
        subscribe: Topic names it creates subscriptions on.
    """

    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()


_DIAG = topics.DIAGNOSTICS.name
_ALL = tuple(s.name for s in topics.TOPICS)
#: Topology -> node (or `COMPOSED_RECORDER`) -> the loop topics it uses, from the code:
#: blade_sim_node/node.py (_make_endpoints), estimator_node/node.py and
#: blade_node_base/estimate.py (EstimatePublisher), lqr_node/node.py (topology:=three-node |
#: fused; ``dither`` when its dither is on; ``operator_request``,
#: blade_node_base/requests.py),
#: blade_node_base/node.py (diagnostics), blade_ros/recorder.py (every table topic unless
#: local, diagnostics).
ENDPOINTS: dict[str, dict[str, Use]] = {
    "three-node": {
        PLANT: Use(publish=(topics.SENSOR_VOLTAGES.name, topics.DISTURBANCE.name,
                            topics.PLANT_STATE.name, topics.CLOCK.name, _DIAG),
                   subscribe=(topics.ACTUATOR_COMMAND.name,)),
        ESTIMATOR: Use(publish=(topics.MODAL_ESTIMATE.name, _DIAG),
                       subscribe=(topics.SENSOR_VOLTAGES.name,)),
        LQR: Use(publish=(topics.ACTUATOR_COMMAND.name, topics.DITHER.name, _DIAG),
                 subscribe=(topics.MODAL_ESTIMATE.name, topics.OPERATOR_REQUEST.name)),
    },
    "fused": {
        PLANT: Use(publish=(topics.SENSOR_VOLTAGES.name, topics.DISTURBANCE.name,
                            topics.PLANT_STATE.name, topics.CLOCK.name, _DIAG),
                   subscribe=(topics.ACTUATOR_COMMAND.name,)),
        LQR: Use(publish=(topics.ACTUATOR_COMMAND.name, topics.MODAL_ESTIMATE.name,
                          topics.DITHER.name, _DIAG),
                 subscribe=(topics.SENSOR_VOLTAGES.name, topics.OPERATOR_REQUEST.name)),
    },
    "recorder": {
        OPERATOR: Use(publish=(topics.OPERATOR_REQUEST.name,), subscribe=(_DIAG,)),
        RECORDER: Use(publish=(_DIAG,), subscribe=_ALL),
        COMPOSED_RECORDER: Use(publish=(_DIAG,),
                               subscribe=tuple(n for n in _ALL if n not in PLANT_LOCAL_TOPICS)),
    },
}


@dataclass(frozen=True)
class Profile:
    """One ``<profile>``: what a node may publish, subscribe, serve and call.

    Attributes:
        node: Node name (the profile's ``node``; ``~/`` names expand to it).
        publish: Topic names it may publish.
        subscribe: Topic names it may subscribe to.
        reply: Service names it may serve.
        request: Service names it may call.
    """

    node: str
    publish: tuple[str, ...]
    subscribe: tuple[str, ...]
    reply: tuple[str, ...]
    request: tuple[str, ...]


def _ordered(*groups: tuple[str, ...]) -> tuple[str, ...]:
    """The names of ``groups`` in order of first appearance, each once."""
    return tuple(dict.fromkeys(name for group in groups for name in group))


def _use(topology: str, key: str) -> Use | None:
    """The union of a node's uses over ``topology`` ("both": every topology); None: unused."""
    keys = ("three-node", "fused") if topology == "both" else (topology,)
    uses = [ENDPOINTS[t][key] for t in keys if key in ENDPOINTS[t]]
    uses += [ENDPOINTS["recorder"][key]] if key in ENDPOINTS["recorder"] else []
    if not uses:
        return None
    return Use(_ordered(*(u.publish for u in uses)), _ordered(*(u.subscribe for u in uses)))


def enclaves(topology: str) -> dict[str, tuple[Profile, ...]]:
    """The enclaves of a topology: path -> profiles (enclaves without a node left out).

    Args:
        topology: One of `TOPOLOGIES`.

    Raises:
        ValueError: An unknown topology.
    """
    if topology not in TOPOLOGIES:
        msg = f"topology {topology!r}: expected one of {', '.join(TOPOLOGIES)}"
        raise ValueError(msg)
    out: dict[str, tuple[Profile, ...]] = {}
    for path, members in ENCLAVES.items():
        profiles = []
        for node, key in members:
            use = _use(topology, key)
            if use is None:
                continue
            others = [PLANT, ESTIMATOR, LQR] if topology != "fused" else [PLANT, LQR]
            calls = (tuple(f"{n}/{s}" for n in others for s in RECORDER_CALLS)
                     if node == RECORDER else ())
            profiles.append(Profile(
                node=node,
                publish=_ordered(use.publish, COMMON_PUBLISH),
                subscribe=_ordered(use.subscribe, COMMON_SUBSCRIBE),
                reply=COMMON_REPLY,
                request=calls))
        if profiles:
            out[path] = tuple(profiles)
    return out


def _rule(parent: ET.Element, tag: str, qualifier: str, item: str,
          names: tuple[str, ...]) -> None:
    if names:
        rule = ET.SubElement(parent, tag, {qualifier: "ALLOW"})
        for name in names:
            ET.SubElement(rule, item).text = name


def policy_xml(topology: str, namespace: str = "/") -> str:
    """The SROS2 policy of a topology as XML text (deterministic: regenerating gives the same).

    Args:
        topology: One of `TOPOLOGIES`.
        namespace: The nodes' namespace (the profiles' ``ns``), absolute.

    Raises:
        ValueError: An unknown topology or a relative namespace.
    """
    if not namespace.startswith("/"):
        msg = f"namespace {namespace!r} must be absolute"
        raise ValueError(msg)
    root = ET.Element("policy", {"version": POLICY_VERSION})
    encl = ET.SubElement(root, "enclaves")
    for path, profiles in enclaves(topology).items():
        enclave = ET.SubElement(encl, "enclave", {"path": path})
        group = ET.SubElement(enclave, "profiles")
        for p in profiles:
            prof = ET.SubElement(group, "profile", {"ns": namespace, "node": p.node})
            _rule(prof, "topics", "publish", "topic", p.publish)
            _rule(prof, "topics", "subscribe", "topic", p.subscribe)
            _rule(prof, "services", "reply", "service", p.reply)
            _rule(prof, "services", "request", "service", p.request)
    ET.indent(root, space="  ")
    what = {"both": "both topologies (three-node and fused)",
            "three-node": "the three-node topology", "fused": "the fused topology"}[topology]
    head = ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f"<!-- SROS2 policy of the blade loop's node set, {what}; generated by "
            "tools/sros2_policy.py\n     from blade_ros.topics: do not edit, regenerate. -->\n")
    return head + ET.tostring(root, encoding="unicode") + "\n"


def render(namespace: str = "/") -> dict[str, str]:
    """Every policy file: file name -> XML text."""
    return {FILES[t]: policy_xml(t, namespace) for t in TOPOLOGIES}


def commands(policy: Path, keystore: str = "~/blade_keystore", namespace: str = "/",
             topology: str = "both") -> list[str]:
    """The stock ROS 2 (Jazzy) commands that secure the node set with ``policy`` (not run).

    Args:
        policy: The policy file.
        keystore: The keystore directory.
        namespace: The nodes' namespace.
        topology: The policy's topology (which enclaves it has).
    """
    paths = list(enclaves(topology))
    ns = [] if namespace == "/" else ["-r", f"__ns:={namespace}"]
    lines = [
        "# On a stock ROS 2 Jazzy install with DDS Security (not this platform's wheels):",
        "# sros2 writes ROS_DOMAIN_ID into governance.xml and permissions.xml: set the run's.",
        "export ROS_DOMAIN_ID=0",
        f"ros2 security create_keystore {keystore}",
        *(f"ros2 security create_enclave {keystore} {p}" for p in paths),
        *(f"ros2 security create_permission {keystore} {p} {policy}" for p in paths),
        f"# (or all of the above at once: ros2 security generate_artifacts -k {keystore} "
        f"-p {policy})",
        f"export ROS_SECURITY_KEYSTORE={keystore}",
        "export ROS_SECURITY_ENABLE=true",
        "export ROS_SECURITY_STRATEGY=Enforce",
        "# one terminal each (the same environment); D.npz from `blade design -o D.npz`:",
    ]
    runs = {
        "/blade_sim": "-p design_file:=D.npz",
        "/estimator": "-p design_file:=D.npz",
        "/lqr": "-p design_file:=D.npz" + (" -p topology:=fused"
                                            if topology == "fused" else ""),
        "/blade_recorder": "-p output:=run.mcap",
    }
    for p in paths:
        if p in TOOLS:
            lines.append(f"ROS_SECURITY_ENCLAVE_OVERRIDE={p} {TOOLS[p]}")
            continue
        pkg, exe = EXECUTABLES[p]
        args = " ".join(["--ros-args", "--enclave", p, *ns, runs[p]])
        lines.append(f"ros2 run {pkg} {exe} {args}")
    if topology == "both":
        lines.append("# fused instead of the estimator: the lqr line with "
                     "-p topology:=fused")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Write the policy files and print the commands; returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir", nargs="?", type=Path,
                    default=Path(__file__).resolve().parent / "sros2",
                    help="directory to write the policy files to (default tools/sros2/)")
    ap.add_argument("--namespace", default="/", help="the nodes' namespace (default /)")
    ap.add_argument("--keystore", default="~/blade_keystore",
                    help="keystore directory in the printed commands")
    ap.add_argument("--quiet", action="store_true", help="write the files, print nothing")
    args = ap.parse_args(argv)
    try:
        files = render(args.namespace)
    except ValueError as exc:
        print(f"sros2_policy: {exc}", file=sys.stderr)
        return 2
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (args.out_dir / name).write_text(text)
    if not args.quiet:
        rel = os.path.relpath(args.out_dir)
        shown = Path(rel) if not rel.startswith("..") else args.out_dir
        print(f"wrote {', '.join(str(shown / n) for n in files)}")
        print("\n".join(commands(shown / FILES["both"], args.keystore, args.namespace)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

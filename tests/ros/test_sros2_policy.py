"""The SROS2 policy files (tools/sros2/*.xml, written by tools/sros2_policy.py).

They must be what the script writes now, follow sros2's policy schema (checked by hand here;
against sros2's own ``policy.xsd`` too where sros2 is installed: a stock ROS 2 install), and
allow every node exactly the topics and services it uses: the nodes are built here (one rclpy
context per process, as ``blade loop`` runs them) and their endpoints read from the ROS graph.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from blade_ros import topics

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "sros2_policy.py"
POLICY_DIR = ROOT / "tools" / "sros2"

#: What one (enclave, node) does or may do: kind (publish, subscribe, reply, request) -> names.
Perms = dict[str, set[str]]
KINDS = ("publish", "subscribe", "reply", "request")


def _load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("sros2_policy", SCRIPT)
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sros2_policy"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def script() -> ModuleType:
    return _load_script()


def _resolve(name: str, ns: str, node: str) -> str:
    """A policy expression as a fully qualified name (sros2's permissions.xsl rules)."""
    base = ns.rstrip("/") + "/"
    if name.startswith("/"):
        return name
    if name.startswith("~"):
        return base + node + name[1:]
    return base + name


def _allowed(root: ET.Element) -> dict[tuple[str, str], Perms]:
    """(enclave, node) -> the fully qualified names each kind allows."""
    out: dict[tuple[str, str], Perms] = {}
    for enclave in root.iter("enclave"):
        for prof in enclave.iter("profile"):
            perms = out.setdefault((enclave.attrib["path"], prof.attrib["node"]),
                                   {k: set() for k in KINDS})
            for rule in prof:
                for kind in KINDS:
                    if rule.get(kind) == "ALLOW":
                        perms[kind] |= {_resolve(e.text or "", prof.attrib["ns"],
                                                 prof.attrib["node"]) for e in rule}
    return out


# -- the files are the script's ---------------------------------------------------------


@pytest.mark.multiprocess
def test_checked_in_files_are_what_the_script_writes(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], capture_output=True,
                         text=True, check=True, timeout=120)
    written = {p.name: p.read_text() for p in tmp_path.iterdir()}
    checked_in = {p.name: p.read_text() for p in POLICY_DIR.glob("*.xml")}
    assert sorted(written) == sorted(checked_in) == sorted(
        ["policy.xml", "policy.three-node.xml", "policy.fused.xml"])
    for name, text in written.items():
        assert checked_in[name] == text, (
            f"tools/sros2/{name} is stale: run .venv/bin/python tools/sros2_policy.py")
    assert "ros2 security create_keystore" in out.stdout


def test_printed_commands_are_the_stock_ros2_ones(script: ModuleType) -> None:
    policy = Path("tools/sros2/policy.xml")
    text = "\n".join(script.commands(policy, "KS"))
    assert "ros2 security create_keystore KS" in text
    for path in ("/blade_sim", "/estimator", "/lqr", "/blade_recorder"):
        assert f"ros2 security create_enclave KS {path}\n" in text
        assert f"ros2 security create_permission KS {path} {policy}\n" in text
        assert f"--ros-args --enclave {path} " in text
    assert f"ros2 security generate_artifacts -k KS -p {policy}" in text
    for var in ("ROS_SECURITY_KEYSTORE=KS", "ROS_SECURITY_ENABLE=true",
                "ROS_SECURITY_STRATEGY=Enforce", "ROS_DOMAIN_ID="):
        assert f"export {var}" in text
    assert "ros2 run blade_sim_node blade_sim --ros-args --enclave /blade_sim" in text
    assert "ros2 run blade_recorder record --ros-args --enclave /blade_recorder" in text
    fused = "\n".join(script.commands(policy, "KS", topology="fused"))
    assert "/estimator" not in fused
    assert "-p topology:=fused" in fused
    ns = "\n".join(script.commands(policy, "KS", namespace="/blade"))
    assert "--enclave /lqr -r __ns:=/blade " in ns


def test_namespace_goes_to_the_profiles(script: ModuleType) -> None:
    root = ET.fromstring(script.policy_xml("both", "/blade"))
    assert {p.attrib["ns"] for p in root.iter("profile")} == {"/blade"}
    allowed = _allowed(root)
    assert "/blade/sensor_voltages" in allowed[("/estimator", "estimator")]["subscribe"]
    assert "/clock" in allowed[("/estimator", "estimator")]["subscribe"]
    assert "/blade/lqr/get_parameters" in allowed[("/blade_recorder", "blade_recorder")][
        "request"]
    with pytest.raises(ValueError, match="absolute"):
        script.policy_xml("both", "blade")


# -- the schema -------------------------------------------------------------------------


def _check_rules(prof: ET.Element, where: str) -> None:
    """A profile's children as policy.xsd's ``Profile`` wants them."""
    lists = {"topics": ("topic", {"publish", "subscribe"}),
             "services": ("service", {"reply", "request"}),
             "actions": ("action", {"call", "execute"})}
    for rule in prof:
        assert rule.tag in lists, f"{where}: <{rule.tag}> is not topics/services/actions"
        item, qualifiers = lists[rule.tag]
        assert rule.attrib, f"{where}: <{rule.tag}> grants nothing"
        assert set(rule.attrib) <= qualifiers, f"{where}: <{rule.tag}> {rule.attrib}"
        assert set(rule.attrib.values()) <= {"ALLOW", "DENY"}, where
        assert len(rule) >= 1, f"{where}: empty <{rule.tag}>"
        for e in rule:
            assert e.tag == item, (where, e.tag)
            assert e.text, where
            assert e.text.strip() == e.text, where
            assert not list(e), where
            assert not e.attrib, where


def test_structure_follows_the_sros2_policy_schema() -> None:
    """By hand, element by element, what sros2's policy.xsd (version 0.2.0) requires."""
    for path in sorted(POLICY_DIR.glob("*.xml")):
        root = ET.parse(path).getroot()
        assert root.tag == "policy", path.name
        assert root.attrib == {"version": "0.2.0"}, path.name
        assert [c.tag for c in root] == ["enclaves"], path.name
        enclaves = list(root[0])
        assert enclaves, path.name
        assert all(e.tag == "enclave" for e in enclaves), path.name
        paths = [e.attrib.get("path") for e in enclaves]
        assert len(set(paths)) == len(paths), path.name
        for enclave in enclaves:
            assert set(enclave.attrib) == {"path"}, path.name
            assert enclave.attrib["path"].startswith("/"), path.name
            assert len(enclave), path.name
            assert all(c.tag == "profiles" for c in enclave), path.name
            for profiles in enclave:
                tags = [c.tag for c in profiles]
                assert tags[:1] == ["profile"], path.name
                assert tags.count("metadata") <= 1, path.name
                assert set(tags) <= {"profile", "metadata"}, path.name
                for prof in profiles.iter("profile"):
                    assert set(prof.attrib) == {"ns", "node"}, path.name
                    assert prof.attrib["ns"].startswith("/"), path.name
                    _check_rules(prof, f"{path.name} {enclave.attrib['path']} "
                                       f"{prof.attrib['node']}")


def test_valid_against_sros2s_own_schema() -> None:
    """sros2's loader (XInclude, then ``policy.xsd``), where sros2 is installed."""
    policy = pytest.importorskip("sros2.policy", reason="sros2 is not installed here (it "
                                 "comes with a stock ROS 2 install)")
    for path in sorted(POLICY_DIR.glob("*.xml")):
        tree = policy.load_policy(path)
        assert tree.getroot().tag == "policy"


# -- every node may do exactly what it does ---------------------------------------------


def _graph_perms(node: Any) -> Perms:
    """The endpoints ``node`` has in the ROS graph (its own participant's view: immediate)."""
    name, ns = node.get_name(), node.get_namespace()
    return {
        "publish": {t for t, _ in node.get_publisher_names_and_types_by_node(name, ns)},
        "subscribe": {t for t, _ in node.get_subscriber_names_and_types_by_node(name, ns)},
        "reply": {s for s, _ in node.get_service_names_and_types_by_node(name, ns)},
        "request": {s for s, _ in node.get_client_names_and_types_by_node(name, ns)},
    }


def _recorder_calls(rec: Any, graph: list[tuple[str, str]],
                    monkeypatch: pytest.MonkeyPatch) -> set[str]:
    """The services the recorder's end-of-run parameter snapshot calls, with ``graph`` as
    the other nodes (no service answers: only the clients' names are of interest)."""
    names: set[str] = set()

    class _Client:
        def wait_for_service(self, timeout_sec: float | None = None) -> bool:  # noqa: ARG002
            return False

    def create_client(_type: Any, srv_name: str, **_kw: Any) -> _Client:
        names.add(srv_name)
        return _Client()

    with monkeypatch.context() as m:
        m.setattr(rec.node, "get_node_names_and_namespaces",
                  lambda: [*graph, (rec.node.get_name(), "/")])
        m.setattr(rec.node, "create_client", create_client)
        m.setattr(rec.node, "destroy_client", lambda _c: True)
        rec.snapshot_node_parameters(timeout=0.0)
    return names


def _destroy(node: Any) -> None:
    node.destroy_node()


@contextmanager
def _processes(count: int) -> Iterator[list[Any]]:
    """``count`` rclpy contexts (one per node process), all with ``use_sim_time:=true`` as a
    process argument (so a composed node follows it too: the /clock subscription of
    rclpy's time source); destroyed with their nodes afterwards."""
    import rclpy
    from rclpy.context import Context

    contexts = []
    try:
        for _ in range(count):
            c = Context()
            rclpy.init(args=["test", "--ros-args", "-p", "use_sim_time:=true"], context=c)
            contexts.append(c)
        yield contexts
    finally:
        for c in contexts:
            if c.ok():
                rclpy.shutdown(context=c)


@pytest.fixture(scope="module")
def observed(atr_design_file_default: Path, tmp_path_factory: pytest.TempPathFactory
             ) -> dict[str, dict[tuple[str, str], Perms]]:
    """Topology -> (enclave, node) -> the endpoints the real nodes create: the plant with
    its composed recorder, the estimator, the LQR (topology:=three-node | fused; its
    dither on, so that it has its ``dither`` publisher), the
    recorder process, and the recorder's parameter-snapshot clients.

    One node set at a time: the graph is asked by node name, and the LQR (or the recorder)
    of another set would answer for it.
    """
    from rclpy.parameter import Parameter

    from blade_ros.recorder import create_recorder
    from blade_sim_node.node import BladeSimNode
    from estimator_node.node import EstimatorNode
    from lqr_node.node import LqrNode

    tmp = tmp_path_factory.mktemp("sros2-nodes")
    mp = pytest.MonkeyPatch()

    def params(**extra: Any) -> list[Any]:
        values = {"design_file": str(atr_design_file_default), "authenticate": False, **extra}
        return [Parameter(k, value=v) for k, v in values.items()]  # type: ignore[no-untyped-call]

    graphs = {"three-node": [("blade_sim", "/"), ("estimator", "/"), ("lqr", "/")],
              "fused": [("blade_sim", "/"), ("lqr", "/")]}
    out: dict[str, dict[tuple[str, str], Perms]] = {"three-node": {}, "fused": {}}
    composed_key = ("/blade_sim", "blade_recorder")
    recorder_key = ("/blade_recorder", "blade_recorder")
    try:
        for topology in ("three-node", "fused"):
            internal = topology == "fused"
            with _processes(3) as (c_plant, c_est, c_lqr):
                plant = BladeSimNode(c_plant, parameter_overrides=params(
                    record_output=str(tmp / f"composed-{topology}.mcap")))
                lqr = LqrNode(c_lqr, parameter_overrides=params(  # the dither on: its topic
                    topology="fused" if internal else "three-node", dither_amplitude=1.0))
                seen = out[topology]
                seen[("/blade_sim", "blade_sim")] = _graph_perms(plant)
                seen[("/lqr", "lqr")] = _graph_perms(lqr)
                if not internal:
                    estimator = EstimatorNode(c_est, parameter_overrides=params())
                    seen[("/estimator", "estimator")] = _graph_perms(estimator)
                    _destroy(estimator)
                composed = plant.companions[0]
                seen[composed_key] = _graph_perms(composed.node)
                seen[composed_key]["request"] |= _recorder_calls(composed, graphs[topology],
                                                                 mp)
                composed.finalize()
                _destroy(composed.node)
                _destroy(plant)
                _destroy(lqr)
        with _processes(1) as (c_op,):  # blade rearm's node
            from blade_bringup.operator import Operator

            op = Operator(c_op)
            for topology in ("three-node", "fused"):
                out[topology][("/blade_operator", "blade_operator")] = _graph_perms(op.node)
            _destroy(op.node)
        with _processes(1) as (c_rec,):
            recorder = create_recorder(c_rec, {"output": str(tmp / "process.mcap")})
            process = _graph_perms(recorder.node)
            for topology in ("three-node", "fused"):
                perms = {k: set(v) for k, v in process.items()}
                perms["request"] |= _recorder_calls(recorder, graphs[topology], mp)
                out[topology][recorder_key] = perms
            recorder.finalize()
            _destroy(recorder.node)
    finally:
        mp.undo()
    both: dict[tuple[str, str], Perms] = {}
    for seen in list(out.values()):
        for key, perms in seen.items():
            acc = both.setdefault(key, {k: set() for k in KINDS})
            for kind in KINDS:
                acc[kind] |= perms[kind]
    out["both"] = both
    return out


@pytest.mark.parametrize("topology", ["both", "three-node", "fused"])
def test_every_node_may_do_exactly_what_it_does(
        topology: str, observed: dict[str, dict[tuple[str, str], Perms]],
        script: ModuleType) -> None:
    allowed = _allowed(ET.parse(POLICY_DIR / script.FILES[topology]).getroot())
    seen = observed[topology]
    assert sorted(allowed) == sorted(seen)
    for key, perms in seen.items():
        for kind in KINDS:
            assert allowed[key][kind] == perms[kind], (
                f"{topology} {key} {kind}: missing {sorted(perms[kind] - allowed[key][kind])}"
                f", not used {sorted(allowed[key][kind] - perms[kind])}")


@pytest.mark.parametrize("topology", ["both", "three-node", "fused"])
def test_each_table_topic_for_exactly_its_users(
        topology: str, observed: dict[str, dict[tuple[str, str], Perms]],
        script: ModuleType) -> None:
    """Per topic of `blade_ros.topics.TOPICS`: who may publish / subscribe = who does."""
    allowed = _allowed(ET.parse(POLICY_DIR / script.FILES[topology]).getroot())
    seen = observed[topology]
    for spec in topics.TOPICS:
        name = topics.resolve(spec.name)
        for kind in ("publish", "subscribe"):
            may = {key for key, p in allowed.items() if name in p[kind]}
            does = {key for key, p in seen.items() if name in p[kind]}
            assert may == does, f"{topology} {spec.name} {kind}: allowed {may}, used {does}"
            if kind == "publish":
                assert may, f"{topology}: nobody may publish {spec.name}"


def test_publishers_agree_with_the_topic_table() -> None:
    """The table's ``publisher`` column names the packages of the nodes allowed to publish."""
    packages = {"blade_sim": "blade_sim_node", "estimator": "estimator_node",
                "lqr": "lqr_node", "blade_recorder": "blade_recorder",
                "blade_operator": "blade rearm"}
    allowed = _allowed(ET.parse(POLICY_DIR / "policy.xml").getroot())
    for spec in topics.TOPICS:
        name = topics.resolve(spec.name)
        nodes = {node for (_, node), p in allowed.items() if name in p["publish"]}
        if spec.publisher == "every node":  # of the loop (the operator's tool publishes none)
            assert nodes == set(packages) - {"blade_operator"}, spec.name
        else:
            named = {n for n, pkg in packages.items() if pkg in spec.publisher}
            assert nodes == named, f"{spec.name}: table says {spec.publisher!r}, policy {nodes}"


def test_composed_recorder_local_topics_are_the_plants(script: ModuleType) -> None:
    from blade_sim_node.node import LOCAL_TOPICS

    assert tuple(script.PLANT_LOCAL_TOPICS) == tuple(LOCAL_TOPICS)

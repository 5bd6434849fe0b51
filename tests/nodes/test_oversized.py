"""Oversized messages: every loop message's size is bounded by the design, a larger one is
dropped before it is copied into Python (``oversized``, hostile, its writer banned), and a
keyless peer in another process sending ten 80 MB messages on each loop topic costs no node
memory and changes nothing in the run (`tests.nodes.oversized`)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_node_base.wire import FlatCodec
from blade_ros import topics

REPO = Path(__file__).resolve().parents[2]
DIMS = {"n_sensors": 24, "n_actuators": 24, "n_x": 216, "n_elements": 12, "n_state_nodes": 13}


def _largest(spec: topics.TopicSpec, dims: dict[str, int], extra: int = 0) -> dict[str, Any]:
    """A message of ``spec`` with every array at its bound (+ ``extra`` elements) and every
    string as long as `topics.STRING_BYTES` allows."""
    from blade_ros.cdr import flat_fields
    from blade_ros.msgdefs import full_definition

    text = "x" * (topics.STRING_BYTES - 1)
    fields: dict[str, Any] = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": text},
                              "k": 2**63}
    for typ, name in flat_fields(full_definition(spec.type_name)) or []:
        if typ == "string":
            fields[name] = text
        elif typ.endswith("[]"):
            factor, _, dim = spec.bounds[name].rpartition("*")
            fields[name] = np.ones(int(factor or 1) * dims[dim] + extra)
        else:
            fields[name] = 1
    return fields


@pytest.mark.parametrize("spec", [s for s in topics.TOPICS if s.has_step_index],
                         ids=lambda s: s.name)
def test_the_bound_holds_every_message_of_the_design_and_no_larger_one(
        spec: topics.TopicSpec) -> None:
    codec = FlatCodec(spec.type_name)
    bound = topics.max_message_bytes(spec, DIMS)
    largest = len(codec._encode(_largest(spec, DIMS)))
    assert largest <= bound <= largest + 8 * (len(spec.bounds) + 4) + 8
    # what the loop's own nodes send: the real strings, far below it
    assert bound - largest < 200
    # a few elements more still fit the strings' margin (the loop layer rejects their
    # length), a message of 10x the arrays does not
    assert len(codec._encode(_largest(spec, {k: 10 * v for k, v in DIMS.items()}))) > bound


def test_a_bound_needs_its_dimensions() -> None:
    with pytest.raises(KeyError):
        topics.max_message_bytes(topics.SENSOR_VOLTAGES, {"n_sensors": 24})
    bad = topics.TopicSpec("x", topics.SENSOR_VOLTAGES.type_name, topics.QosKind.LOOP, "",
                           "", bounds={"us": "n**2", "applied_ua_dot": "n_actuators"})
    with pytest.raises(ValueError, match="expected 'n' or 'c\\*n'"):
        topics.max_message_bytes(bad, DIMS)
    assert topics.max_message_bytes(topics.OPERATOR_REQUEST, {}) > 4 * topics.STRING_BYTES


def test_an_oversized_message_is_dropped_unread_counted_and_its_writer_banned(
        context: Any, atr_design_file_default: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A real publisher in this process: the estimator takes a message of 2 MB (its bound
    is about 1.2 kB) through rcl with the executor's take (`take_queued`), and its callback
    never sees it; the next message, of the right size, reaches the loop layer."""
    from rclpy.parameter import Parameter

    from blade_model.designfile import load_design
    from blade_ros import rcl_compat
    from blade_ros.executor import take_queued
    from estimator_node.node import EstimatorNode

    spec = topics.SENSOR_VOLTAGES
    node = EstimatorNode(context, parameter_overrides=[
        Parameter("design_file",  # type: ignore[no-untyped-call]
                  value=str(atr_design_file_default)),
        Parameter("authenticate", value=False)])  # type: ignore[no-untyped-call]
    cls, qos = topics.message_class(spec.type_name), topics.loop_qos(spec, "lockstep")
    hostile, other = (node.create_publisher(cls, spec.name, qos) for _ in range(2))
    try:
        sub = next(s for s in node.subscriptions if s.topic_name == "/" + spec.name)
        end = time.monotonic() + 5
        while min(hostile.get_subscription_count(),
                  other.get_subscription_count()) < 1 and time.monotonic() < end:
            time.sleep(0.01)
        codec = FlatCodec(spec.type_name)
        digest = load_design(atr_design_file_default).digest
        header = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
        good = codec.encode({"header": header, "k": 0, "us": np.zeros(24), "applied_k": -1,
                             "applied_ua_dot": np.zeros(24), "design": digest})
        big = codec.encode({"header": header, "k": 0, "us": np.ones(250_000), "applied_k": -1,
                            "applied_ua_dot": [], "design": digest})
        assert len(big) > 2_000_000
        # what reaches the loop layer: the estimator's start gate holds it, or releases it
        # when a subscriber of its estimates has matched (one of a node an earlier test
        # SIGKILLed stays in discovery until its DDS lease runs out)
        submitted: list[Any] = []
        submit = node.gate.submit
        monkeypatch.setattr(node.gate, "submit",
                            lambda item: (submitted.append(item), submit(item))[1])
        hostile.publish(big)
        time.sleep(0.3)
        other.publish(good)
        time.sleep(0.3)
        assert take_queued(sub) == 2
        assert node.rejections.counts == {"oversized": 1}
        # the right-sized message of another writer went on to the loop layer
        assert len(submitted) == 1
        assert rcl_compat.take_buffer_capacity(sub) <= rcl_compat.KEEP_CAPACITY
        # the oversized message's writer is banned: its next message, however good, too
        hostile.publish(good)
        time.sleep(0.3)
        assert take_queued(sub) == 1
        assert node.rejections.counts == {"oversized": 1, "banned_writer": 1}
        level, message = node.status()
        assert level == 2
        assert "1 oversized" in message
        counters = node.counters()
        assert counters["rejected"]["oversized"] == 1
        assert counters["rss_mb"] > 0
        assert counters["peak_rss_mb"] >= counters["rss_mb"]
    finally:
        node.destroy_node()  # type: ignore[no-untyped-call]


def test_oversized_rejections_make_the_run_degraded() -> None:
    from blade_bringup.summary import LoopSummary

    sim = {"steps": 10, "requested_steps": 10, "mode": "lockstep", "open_loop": False,
           "rejected": {}}
    est = {"rejected": {"oversized": 10}, "banned_writers": ["ab" * 16]}
    verdict, reasons = LoopSummary(sim, est, {"rejected": {}}, 1.0).verdict()
    assert verdict == "DEGRADED"
    assert any("'oversized': 10" in r and "ab" * 16 in r for r in reasons), reasons


def _norm(v: list[float]) -> float:
    return float(sum(x * x for x in v) ** 0.5)


@pytest.mark.slow
@pytest.mark.multiprocess
def test_ten_80_mb_messages_on_every_loop_topic_cost_no_memory(
        atr_design_file_default: Path, tmp_path: Path) -> None:
    """The acceptance of issue 27 item 6: a keyless peer in another process sends ten
    messages of 10**7 doubles on sensor_voltages, actuator_command and modal_estimate during
    a lockstep three-node run. Every node's resident memory at its end is within 20 MB of a
    clean run's (same seed; before the fix: +760 MB), each node counted its ten as
    ``oversized`` and the verdict is DEGRADED. Nothing of the peer got in, but its 2.4 GB
    delay the loop's own messages: the run is the clean one bit for bit unless the LQR
    decided steps without their estimate (its ``estimate_timeout``), and then the verdict
    names them (as for any stall in lockstep)."""
    from blade_bringup import LoopConfig, run_processes
    from blade_model.designfile import load_design
    from blade_node_base.auth import write_key

    steps, seed, count = 12000, 3, 10
    key = write_key(tmp_path / "loop.key")

    def config() -> LoopConfig:
        return LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=seed,
                          log_level="warn", key_file=str(key))

    clean = run_processes(config())
    peer = subprocess.Popen(
        [sys.executable, "-m", "tests.nodes.oversized", "--digest",
         load_design(atr_design_file_default).digest, "--count", str(count),
         "--doubles", str(10**7)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        attacked = run_processes(config())
        ended = time.time()
    finally:
        out, err = peer.communicate(timeout=600)
    assert peer.returncode == 0, err
    sent = json.loads(out.strip().splitlines()[-1])
    print(f"\npeer sent {sent}; RSS (MB) clean / attacked: " + ", ".join(
        f"{n} {clean.nodes()[n]['rss_mb']} / {c['rss_mb']} (peak {c['peak_rss_mb']})"
        for n, c in attacked.nodes().items()))
    assert all(sent["acked"].values()), sent
    assert sent["finished_at"] < ended
    assert min(sent["bytes"].values()) > 8 * 10**7
    readers = {"blade_sim": "actuator_command", "estimator": "sensor_voltages",
               "lqr": "modal_estimate"}
    for name, c in attacked.nodes().items():
        before = clean.nodes()[name]
        # every message was dropped unread, counted with its reason
        assert c["rejected"] == {"oversized": count}, (name, readers[name], c["rejected"])
        # the messages did reach the process (rmw copies each into the take buffer) ...
        assert c["peak_rss_mb"] > before["peak_rss_mb"] + 80.0, (name, c, before)
        # ... and none of their memory stays
        assert c["rss_mb"] <= before["rss_mb"] + 20.0, (name, c["rss_mb"], before["rss_mb"])
    s = attacked.sim
    assert s["steps"] == steps
    assert _norm(s["rms"]["F"]) > 0
    lqr = attacked.lqr
    assert lqr is not None
    assert lqr["watchdog_trips"] == 0
    verdict, reasons = attacked.verdict()
    assert verdict == "DEGRADED"
    assert any("'oversized': 10" in r for r in reasons), reasons
    without = lqr["stale_commands"] + lqr["fallback_commands"]
    same = all(s["rms"][q] == clean.sim["rms"][q] for q in ("F", "M", "V", "Omega"))
    print(f"commands without their estimate {without}, RMS bit-identical {same}")
    if without == 0:  # nothing got in: the run is the clean one, bit for bit
        assert same
    else:  # the peer's traffic delayed estimates past the timeout: said, with the steps
        steps_named = [str(k) for k in lqr["without_estimate_steps"][:3]]
        assert any(f"{without} commands decided without their estimate" in r
                   and all(k in r for k in steps_named) for r in reasons), reasons
    assert clean.verdict() == ("OK", [])

"""The dither through the ROS loop: `blade loop --dither AMP[@LO-HI]` makes
the LQR node add a multisine to its commands and publish it on ``dither``; off by default.

The reference is :func:`blade_loop.direct.run_direct` with the same dither, computed in
a child process with the node processes' BLAS threading (as `reference_in_child`): the
lockstep recordings equal it bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from blade_model.dither import Dither, DitherSpec, parse_dither
from blade_ros.bag_reader import Recording

from ..commands import BLADE

STEPS, SEED, DITHER = 300, 3, "50@10-300"
SPEC = dataclasses.replace(parse_dither(DITHER), seed=SEED)  # `blade loop` seeds it so

_REFERENCE = """
import sys, numpy as np
from blade_model.designfile import load_design
from blade_loop.direct import run_direct
from blade_model.noise import NoiseSpec
from blade_model.dither import DitherSpec
from blade_model.plant import build_plant
df = load_design(sys.argv[1])
steps, seed = int(sys.argv[2]), int(sys.argv[3])
spec = DitherSpec(*(float(x) for x in sys.argv[5:8]), seed=seed)
noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)  # the nodes' default noise
plant = build_plant(df.blade)
on = run_direct(plant, df, steps, seed, noise=noise, dither=spec)
off = run_direct(plant, df, steps, seed, noise=noise)
# the loop is linear and draws the same noise with and without the dither: the difference of
# the node states is the dither's own response; and the noise's predicted RMS (the sim node's)
from blade_model.sampled_loop import predicted_rms
part = np.sqrt(np.mean((on.node_states[:, 0] - off.node_states[:, 0]) ** 2, axis=0))
pred = predicted_rms(df, plant, "linear", df.params.structural_damping, df.filter, noise, steps,
                     df.dt, df.params.modes, 6)
np.savez(sys.argv[4], us=on.us, ua_dot=on.ua_dot, dither=on.dither, us_off=off.us,
         ua_dot_off=off.ua_dot, rms_dither_part=part,
         rms_on=np.sqrt(np.mean(on.node_states[:, 0] ** 2, axis=0)),
         predicted_noise=np.concatenate([pred[k] for k in ("F", "M", "V", "Omega")]))
"""

QUANTITIES = ("F", "M", "V", "Omega")


def _flat(rms: dict[str, list[float]]) -> np.ndarray[Any, Any]:
    return np.concatenate([np.asarray(rms[k], dtype=float) for k in QUANTITIES])


def _check_prediction(summary: dict[str, Any], ref: dict[str, Any]) -> None:
    """The plant node's prediction includes the dither.

    Its part is the run's own dither response (exact: the run is run_direct's, linear, and
    the dither's part over the run from rest is computed exactly); the total is noise and
    dither in quadrature. The total against the measured RMS is printed, not asserted: 300
    steps are one short noise realization, whose RMS is 5-25 % off the noise's expectation.
    """
    part = summary["predicted_rms_node6_dither"]
    assert {k: len(v) for k, v in part.items()} == dict.fromkeys(QUANTITIES, 3)
    np.testing.assert_allclose(_flat(part), ref["rms_dither_part"], rtol=1e-7)
    total = _flat(summary["predicted_rms_node6"])
    np.testing.assert_allclose(total, np.hypot(ref["predicted_noise"], _flat(part)),
                               rtol=1e-9)
    np.testing.assert_allclose(_flat(summary["rms_node6"]), ref["rms_on"], rtol=1e-9)
    for k, sl in zip(QUANTITIES, (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)),
                     strict=True):
        pt, m = float(np.linalg.norm(total[sl])), float(np.linalg.norm(ref["rms_on"][sl]))
        pd = float(np.linalg.norm(_flat(part)[sl]))
        print(f"|{k}|: predicted {pt:.4g} (dither {pd:.4g}), measured {m:.4g}")


def _env() -> dict[str, str]:
    """The node processes' environment (single-threaded BLAS), for in-process runs too."""
    from blade_bringup import child_environment

    return child_environment()


@pytest.fixture(scope="module")
def reference(atr_design_file_default: Path,
              tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """run_direct of `STEPS` steps, `SEED`, with `SPEC` and without a dither."""
    out = tmp_path_factory.mktemp("dither-ref") / "ref.npz"
    subprocess.run([sys.executable, "-c", _REFERENCE, str(atr_design_file_default), str(STEPS),
                    str(SEED), str(out), str(SPEC.amplitude), str(SPEC.f_lo), str(SPEC.f_hi)],
                   check=True, env=_env(), timeout=300)
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def _loop(design: Path, out: Path, *extra: str) -> dict[str, Any]:
    t0 = time.monotonic()
    res = subprocess.run([BLADE, "loop", "--duration", str(STEPS / 1000), "--seed", str(SEED),
                          "--design", str(design), "--record", str(out), "--json", *extra],
                         capture_output=True, text=True, timeout=600, check=False, env=_env())
    assert res.returncode == 0, res.stderr
    summary: dict[str, Any] = json.loads(res.stdout)
    print(f"\nblade loop {' '.join(extra)}: {time.monotonic() - t0:.1f} s wall")
    return summary


def _series(path: Path) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """Per topic the decoded messages in file order (lockstep re-sends, byte-identical
    repeats, left out), and the run's ``blade_run`` metadata."""
    out: dict[str, list[Any]] = {}
    last: dict[str, bytes] = {}
    rec = Recording(path)
    for m, msg in rec.decoded():
        if last.get(m.topic) == m.data:
            continue
        last[m.topic] = m.data
        out.setdefault(m.topic, []).append(msg)
    return out, rec.metadata()["blade_run"]


def _array(msgs: list[Any], field: str) -> np.ndarray[Any, Any]:
    return np.array([np.asarray(getattr(m, field), dtype=float) for m in msgs])


def _check_dithered(path: Path, summary: dict[str, Any], ref: dict[str, Any],
                    topology: str) -> None:
    rec, meta = _series(path)
    dither, cmd = rec["/dither"], rec["/actuator_command"]
    assert [int(m.k) for m in dither] == list(range(STEPS))  # one message per step
    assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in dither] == [
        (m.header.stamp.sec, m.header.stamp.nanosec) for m in cmd]
    assert {m.design for m in dither} == {m.design for m in cmd}
    ua = _array(dither, "ua")
    np.testing.assert_array_equal(ua, Dither(SPEC, ua.shape[1], 1e-3).voltages(STEPS))
    np.testing.assert_array_equal(ua, ref["dither"])
    rate = _array(dither, "ua_dot")  # the rate that adds d_k (d_-1 = 0)
    np.testing.assert_allclose(rate, np.diff(ua, axis=0, prepend=0.0) / 1e-3, rtol=1e-12)
    # the loop is run_direct with the dither, bit for bit
    np.testing.assert_array_equal(_array(rec["/sensor_voltages"], "us"), ref["us"])
    np.testing.assert_array_equal(_array(cmd, "ua_dot"), ref["ua_dot"])
    assert not np.array_equal(ref["ua_dot"], ref["ua_dot_off"])
    assert summary["verdict"] == "OK", summary["reasons"]
    _check_prediction(summary, ref)
    assert summary["dither"] == {"description": SPEC.describe(), "amplitude": 50.0,
                                 "f_lo": 10.0, "f_hi": 300.0, "tilt": 0.0, "seed": SEED,
                                 "messages": STEPS}
    assert meta["user.loop.topology"] == topology
    assert meta["user.loop.dither"] == SPEC.describe()
    assert [meta[f"user.loop.dither_{k}"] for k in ("amplitude", "f_lo", "f_hi", "tilt",
                                                     "seed")] == ["50", "10", "300", "0",
                                                                  str(SEED)]


# slow since the default run's 6 min budget; covered there (the same plant and controller
# steps) by test_dithered_fused_in_process_recording_is_run_direct_with_the_dither
@pytest.mark.slow
@pytest.mark.multiprocess
def test_dithered_three_node_recording_is_run_direct_with_the_dither(
        atr_design_file_default: Path, tmp_path: Path, reference: dict[str, Any]) -> None:
    """Three processes, lockstep, recorded: ``dither`` has one message per step, its ``ua``
    is the dither's table, the sensor voltages and commands are run_direct's with it."""
    out = tmp_path / "dithered.mcap"
    summary = _loop(atr_design_file_default, out, "--dither", DITHER, "--topology", "three-node")
    _check_dithered(out, summary, reference, "three-node")


@pytest.mark.multiprocess
def test_dithered_fused_in_process_recording_is_run_direct_with_the_dither(
        atr_design_file_default: Path, tmp_path: Path, reference: dict[str, Any]) -> None:
    """The fused controller, every node in one process: the same numbers."""
    out = tmp_path / "fused.mcap"
    summary = _loop(atr_design_file_default, out, "--dither", DITHER, "--topology", "fused",
                    "--in-process")
    _check_dithered(out, summary, reference, "fused")


@pytest.mark.multiprocess
def test_without_dither_there_is_no_dither_topic(atr_design_file_default: Path, tmp_path: Path,
                                                 reference: dict[str, Any]) -> None:
    """Off by default: no ``dither`` topic, the commands are the undithered run_direct's."""
    out = tmp_path / "plain.mcap"
    summary = _loop(atr_design_file_default, out, "--in-process")
    rec, meta = _series(out)
    assert "/dither" not in rec
    assert "/actuator_command" in rec
    np.testing.assert_array_equal(_array(rec["/actuator_command"], "ua_dot"),
                                  reference["ua_dot_off"])
    np.testing.assert_array_equal(_array(rec["/sensor_voltages"], "us"), reference["us_off"])
    assert summary["dither"] is None
    assert summary["predicted_rms_node6_dither"] is None
    assert meta["user.loop.dither"] == "off"
    assert meta["user.loop.dither_amplitude"] == "0"


def _blade(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([BLADE, *args], capture_output=True, text=True, timeout=120,
                          check=False)


@pytest.mark.multiprocess
def test_open_loop_refuses_the_dither() -> None:
    res = _blade("loop", "--open-loop", "--dither", "50")
    assert res.returncode == 2, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, res.stderr
    assert "--dither" in lines[0]
    assert "--open-loop" in lines[0]


@pytest.mark.multiprocess
def test_a_malformed_dither_names_the_expected_form() -> None:
    res = _blade("loop", "--dither", "abc")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert "--dither" in res.stderr
    assert "expected AMP" in res.stderr
    assert "AMP@LO-HI" in res.stderr


def test_loop_config_gives_the_lqr_its_dither_and_the_recorder_its_topic() -> None:
    spec = DitherSpec(50.0, 10.0, 300.0, 7, tilt=0.4)
    for topology in ("three-node", "fused"):
        cfg = dataclasses.replace(_cfg(topology=topology, record="x.mcap"), dither=spec)
        lqr = cfg.node_parameters()["lqr"]
        assert (lqr["dither_amplitude"], lqr["dither_f_lo"], lqr["dither_f_hi"],
                lqr["dither_tilt"], lqr["dither_seed"], lqr["expected_dither_subscribers"]) == (
                    50.0, 10.0, 300.0, 0.4, 7, 1)
        assert "dither" in cfg.recorder_parameters()["topics"]
        sim = cfg.node_parameters()["blade_sim"]  # the same dither, for its prediction
        assert {k: sim[k] for k in ("dither_amplitude", "dither_f_lo", "dither_f_hi",
                                    "dither_tilt", "dither_seed")} == cfg.dither_parameters()
    off = _cfg(record="x.mcap")
    assert "dither_amplitude" not in off.node_parameters()["blade_sim"]
    assert off.node_parameters()["lqr"]["dither_amplitude"] == 0.0
    assert off.node_parameters()["lqr"]["expected_dither_subscribers"] == 0
    assert "dither" not in off.recorder_parameters()["topics"]
    assert _cfg().node_parameters()["lqr"]["expected_dither_subscribers"] == 0
    with pytest.raises(ValueError, match="closed loop"):
        _cfg(open_loop=True, dither=spec)


def _cfg(**kw: Any) -> Any:
    from blade_bringup import LoopConfig

    return LoopConfig("design.npz", **kw)


def test_lqr_node_refuses_a_bad_dither_naming_its_parameters(atr_design_file_default: Path) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from blade_node_base.errors import NodeConfigError
    from lqr_node.node import LqrNode

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        values = {"design_file": str(atr_design_file_default), "authenticate": False,
                  "dither_amplitude": 50.0, "dither_f_lo": 600.0}  # above Nyquist (500 Hz)
        with pytest.raises(NodeConfigError, match=r"dither_amplitude=50, dither_f_lo=600"):
            LqrNode(ctx, parameter_overrides=[
                Parameter(k, value=v)  # type: ignore[no-untyped-call]
                for k, v in values.items()])
    finally:
        rclpy.shutdown(context=ctx)


def test_lqr_node_publishes_each_commands_dither_and_zeros_in_the_safe_state(
        atr_design_file_default: Path) -> None:
    """Node level: after command k, ``dither`` of step k with the command's stamp, signed
    for its own topic; ``ua`` = d_k (with x̂ = 0 the command is the dither alone); the stale
    command of a step without estimate carries that step's dither; the safe state none."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from blade_node_base.auth import RUN_BYTES, Authenticator
    from blade_node_base.wire import FlatCodec
    from blade_ros import topics
    from lqr_node.node import LqrNode

    ctx = Context()
    rclpy.init(context=ctx)
    node: Any = None
    try:
        values = {"design_file": str(atr_design_file_default), "dither_amplitude": 50.0,
                  "dither_f_lo": 10.0, "dither_f_hi": 300.0, "dither_seed": SEED,
                  "expected_subscribers": 0}
        node = LqrNode(ctx, parameter_overrides=[
            Parameter(k, value=v)  # type: ignore[no-untyped-call]
            for k, v in values.items()])
        node.run.value = bytes(range(RUN_BYTES))  # the run (else the plant's first message's)
        sent: dict[str, list[bytes]] = {"cmd": [], "dither": []}
        node.pub.publish = sent["cmd"].append
        node.dither_pub.publish = sent["dither"].append
        for k in range(3):
            node._outcome(k, SimpleNamespace(sec=7, nanosec=k * 1_000_000),
                          node.step.estimated(k, np.zeros(node.step.n_x), 0.0, 0.0), {})
        node._without_estimate(3)  # stale: the last estimate, step 3's dither
        node.step.monitor.tripped = True
        node._without_estimate(4)  # the safe state: no dither
        assert node.key is not None
        codec = FlatCodec(topics.DITHER.type_name, Authenticator(node.key, topics.DITHER.name))
        other = FlatCodec(topics.DITHER.type_name,
                          Authenticator(node.key, topics.ACTUATOR_COMMAND.name))
        dither = [codec.decode(d) for d in sent["dither"]]
        cmds = [codec.decode(d) for d in sent["cmd"]]
        assert [int(m.k) for m in dither] == [int(m.k) for m in cmds] == [0, 1, 2, 3, 4]
        assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in dither] == [
            (m.header.stamp.sec, m.header.stamp.nanosec) for m in cmds]
        writer = bytes.fromhex(node.own_writers[topics.DITHER.name])
        assert all(codec.verify(d, m, writer) == node.run.value
                   for d, m in zip(sent["dither"], dither, strict=True))
        assert not any(other.verify(d, m, writer)
                       for d, m in zip(sent["dither"], dither, strict=True))
        d = Dither(SPEC, node.step.ctl.K.shape[0], node.design.dt).voltages(4)
        np.testing.assert_array_equal([m.ua for m in dither[:4]], d)
        np.testing.assert_allclose([m.ua for m in cmds[:4]], d, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(dither[4].ua, 0.0)
        np.testing.assert_array_equal(dither[4].ua_dot, 0.0)
        c = node.counters()
        assert (c["dither_on"], c["dither"], c["dither_messages"]) == (True, SPEC.describe(), 5)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_summary_text_gives_the_prediction_with_the_dither() -> None:
    """The text summary: predicted (noise + dither) vs measured, and the dither's share
    (noise alone -> with the dither); without the plant node's part it says it is left
    out."""
    from blade_bringup import LoopSummary

    def rms(f: list[float], m: list[float]) -> dict[str, list[float]]:
        return {"F": f, "M": m, "V": [0.0, 0.0, 0.0], "Omega": [0.0, 0.0, 0.0]}

    total, part = rms([3.0, 4.0, 0.0], [0.0, 0.0, 0.5]), rms([0.0, 4.0, 0.0], [0.0, 0.0, 0.3])
    sim = {"mode": "lockstep", "open_loop": False, "steps": STEPS, "seed": SEED,
           "design": "0123456789abcdef", "delay_steps": 0, "wall_time_s": 1.0,
           "steps_per_s": 300.0, "deadline_misses": 0, "clamp_count": 0, "rejected": {},
           "latency_us": {"p50": 10.0, "p99": 20.0, "p99.9": 30.0, "max": 40.0},
           "rms": rms([3.0, 4.5, 0.0], [0.0, 0.0, 0.49]), "rms_node": 6,
           "predicted_rms": {"closed": total}, "predicted_rms_dither": {"closed": part},
           "predicted_dither": SPEC.describe()}
    lqr = {"rate_limited": 0, "voltage_limited": 0, "watchdog_trips": 0, "rejected": {},
           "dither_on": True, "dither": SPEC.describe(), "dither_amplitude": 50.0,
           "dither_messages": STEPS}
    summary = LoopSummary(sim, None, lqr, 1.0)
    lines = summary.text().splitlines()
    assert "RMS node 6 predicted (noise + dither) vs measured: |F| 5 / 5.408 N  |M| 0.5 / " \
        "0.49 N m" in "\n".join(lines)
    share = [line for line in lines if line.startswith("dither's predicted share")]
    assert share == ["dither's predicted share of the node 6 RMS (noise alone -> with the "
                     "dither): F 3 -> 5 N, M 0.4 -> 0.5 N m"]
    assert summary.as_json()["predicted_rms_node6_dither"] == part
    assert "leaves it out" not in summary.text()
    bare = LoopSummary({**sim, "predicted_rms_dither": None}, None, lqr, 1.0)
    assert "the predicted RMS leaves it out" in bare.text()
    assert "dither's predicted share" not in bare.text()
    assert bare.as_json()["predicted_rms_node6_dither"] is None

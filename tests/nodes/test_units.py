"""Node plumbing without a running loop: burst logging, the wire frame, parameters."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from blade_loop.checks import Rejections
from blade_node_base.errors import NodeConfigError
from blade_node_base.wire import FlatCodec
from blade_ros import topics


def test_burst_log_logs_once_per_burst() -> None:
    logged: list[str] = []
    log = Rejections(logged.append, quiet=0.2)
    for _ in range(50):
        log.reject("non_finite", "x has NaN")
    assert len(logged) == 1
    log.reject("wrong_length", "x has 3 entries")  # another reason: its own burst
    assert len(logged) == 2
    time.sleep(0.3)
    log.reject("non_finite", "x has NaN")  # a new burst, reporting the suppressed ones
    assert len(logged) == 3
    assert "49 more in the previous burst" in logged[-1]
    assert log.counts == {"non_finite": 51, "wrong_length": 1}


def test_flat_codec_round_trips_through_rclpy() -> None:
    """The plant's bytes (FlatCodec) are what rclpy reads, and rclpy's bytes what it reads:
    every field of the new layout (design digest, applied command) on both sides."""
    import numpy as np
    from rclpy.serialization import deserialize_message, serialize_message

    from blade_node_base.wire import f64

    cls = topics.message_class(topics.SENSOR_VOLTAGES.type_name)
    codec = FlatCodec(topics.SENSOR_VOLTAGES.type_name)
    digest = "ab" * 32
    us, rate = np.arange(24) * 0.5, np.arange(24) - 3.0
    data = codec.encode({"header": {"stamp": {"sec": 3, "nanosec": 500}, "frame_id": ""},
                         "k": 8, "us": us, "applied_k": 5, "applied_ua_dot": rate,
                         "design": digest})
    msg = deserialize_message(data, cls)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.k) == (3, 500, 8)
    assert (msg.applied_k, msg.design, msg.header.frame_id) == (5, digest, "")
    np.testing.assert_array_equal(msg.us, us)
    np.testing.assert_array_equal(msg.applied_ua_dot, rate)
    msg.applied_k, msg.k, msg.applied_ua_dot = -1, 9, f64([])
    back = codec.decode(serialize_message(msg))
    assert (back.k, back.applied_k, back.design, len(back.applied_ua_dot)) == (9, -1, digest, 0)
    np.testing.assert_array_equal(back.us, us)


def test_parameters_have_descriptions_and_params_file_and_remap_work(
        context: Any, atr_design_file_default: Path, tmp_path: Path) -> None:
    from lqr_node.node import LqrNode

    params = tmp_path / "p.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    watchdog_periods: 7\n"
                      f"    design_file: {atr_design_file_default}\n")
    node = LqrNode(context, cli_args=["--ros-args", "--params-file", str(params), "-r",
                                      "__node:=lqr2", "-p", "rate_limit:=2.5e5"])
    try:
        assert node.get_name() == "lqr2"
        assert node.step.watchdog.periods == 7
        assert node.step.ctl.rate_max == 2.5e5
        from blade_node_base.design import DESIGN_PARAMETERS
        from lqr_node.node import LQR_PARAMETERS

        names = [*DESIGN_PARAMETERS, *LQR_PARAMETERS]
        for d in node.describe_parameters(names):
            assert d.description, d.name
        assert node.has_parameter("use_sim_time")
    finally:
        node.destroy_node()  # type: ignore[no-untyped-call]


def test_design_parameters_must_match_the_design_file(context: Any,
                                                      atr_design_file_default: Path) -> None:
    from rclpy.parameter import Parameter

    from estimator_node.node import EstimatorNode

    bad = [Parameter("design_file", value=str(atr_design_file_default)),  # type: ignore[no-untyped-call]
           Parameter("rate_hz", value=500.0)]  # type: ignore[no-untyped-call]
    with pytest.raises(NodeConfigError, match=r"rate_hz=500.0 contradicts the design file"):
        EstimatorNode(context, parameter_overrides=bad)


@pytest.mark.multiprocess
@pytest.mark.parametrize(("module", "param", "expected"), [
    ("lqr_node.main", "rate_limit:=fast", "expected a float"),
    ("blade_sim_node.main", "duration:=2", "decimal point"),
    ("estimator_node.main", "burst_quiet:=[1]", "expected a float"),
])
def test_a_parameter_of_the_wrong_type_is_one_line_and_exit_2(
        module: str, param: str, expected: str) -> None:
    """A value rclpy refuses for its type: the node names the parameter and what it wants."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", module, "--ros-args", "-p", param],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    name = param.partition(":=")[0]
    assert f"parameter {name}" in lines[0]
    assert expected in lines[0]


def test_node_summary_file_is_strict_json(atr_design_file_default: Path, tmp_path: Path) -> None:
    """A counter that is NaN or inf (a latency never measured) is null in the summary file,
    which a strict JSON reader accepts."""
    import json

    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from estimator_node.node import EstimatorNode

    out = tmp_path / "est.json"
    ctx = Context()
    rclpy.init(context=ctx)
    node = EstimatorNode(ctx, parameter_overrides=[
        Parameter("design_file", value=str(atr_design_file_default)),  # type: ignore[no-untyped-call]
        Parameter("summary_file", value=str(out))])  # type: ignore[no-untyped-call]
    try:
        counters = node.counters()
        node.counters = lambda: {**counters, "nan": float("nan"),  # type: ignore[method-assign]
                                 "inf": np.float64("inf"), "arr": np.array([1.0, np.nan])}
        node.write_summary()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    def refuse(name: str) -> None:
        raise ValueError(name)

    data = json.loads(out.read_text(), parse_constant=refuse)
    assert (data["nan"], data["inf"], data["arr"]) == (None, None, [1.0, None])
    assert data["node"] == "estimator"

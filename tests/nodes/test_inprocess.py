"""The three nodes in one process (Context + one executor, no launch), lockstep.

The executor is the lean `blade_ros.executor.LoopExecutor` unless a test names rclpy's
SingleThreadedExecutor (``executor="rclpy"``).

The reference is :func:`blade_loop.direct.run_direct` — the same loop as direct calls with the
same seed: the nodes' sensor stream and commands must equal it bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_bringup import LoopConfig, LoopError, LoopSummary, run_in_process
from blade_loop.direct import run_direct

from ..rosenv import fifo_allowed
from .helpers import DEFAULT_NOISE, Probe, Saboteur


def _run(cfg: LoopConfig, *extra: Any) -> LoopSummary:
    return run_in_process(cfg, extra_nodes=extra)


def _run_probed(cfg: LoopConfig) -> tuple[LoopSummary, Probe]:
    """Run with a :class:`Probe` on the loop's executor; the summary and the probe."""
    probes: list[Probe] = []

    def probe(ctx: Any) -> Any:
        probes.append(Probe(ctx))
        return probes[-1].node

    return _run(cfg, probe), probes[0]


@pytest.mark.parametrize("executor", ["loop", "rclpy"])
def test_lockstep_streams_equal_run_direct(atr_design_file_default: Path, atr_plant: Any,
                                           atr_design_file_default_loaded: Any,
                                           executor: str) -> None:
    """Both executors (the lean LoopExecutor, rclpy's SingleThreadedExecutor) give run_direct's
    numbers bit for bit (rclpy's without authentication: it gives no publisher GID)."""
    steps = 300
    cfg = LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=11,
                     sim={"expected_subscribers": 2}, parameter_services=False,
                     executor=executor, authenticate=executor != "rclpy")
    out, p = _run_probed(cfg)
    ref = run_direct(atr_plant, atr_design_file_default_loaded, steps, 11, noise=DEFAULT_NOISE)
    np.testing.assert_array_equal(p.series(p.us, steps), ref.us)
    np.testing.assert_array_equal(p.series(p.ua_dot, steps), ref.ua_dot)
    assert out.sim["steps"] == steps
    assert out.sim["clamp_count"] == ref.clamp_count
    for key, value in ref.rms_node().items():
        np.testing.assert_allclose(out.sim["rms"][key], value, rtol=1e-12)
    assert out.estimator is not None
    assert out.lqr is not None
    assert out.estimator["estimates"] == steps
    assert out.estimator["predict_only"] == 0
    assert out.lqr["commands"] == steps
    assert out.lqr["watchdog_trips"] == 0
    assert out.sim["latency_samples"] == steps
    # One clock: in lockstep the bringup puts both on the plant's /clock (the last step's time)
    for node in (out.estimator, out.lqr):
        assert node["use_sim_time"]
        assert node["node_time_ns"] == (steps - 1) * 1_000_000


def test_fused_controller_equals_run_direct(atr_design_file_default: Path, atr_plant: Any,
                                           atr_design_file_default_loaded: Any) -> None:
    """The fused topology (the LQR node runs the estimator's code directly): the same
    numbers as run_direct, bit for bit, with one node less; it publishes modal_estimate only
    because the probe subscribes to it."""
    steps = 300
    cfg = LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=11, topology="fused",
                     sim={"expected_subscribers": 2}, parameter_services=False)
    out, p = _run_probed(cfg)
    ref = run_direct(atr_plant, atr_design_file_default_loaded, steps, 11, noise=DEFAULT_NOISE)
    np.testing.assert_array_equal(p.series(p.us, steps), ref.us)
    np.testing.assert_array_equal(p.series(p.ua_dot, steps), ref.ua_dot)
    assert out.estimator is None
    assert out.lqr is not None
    assert out.lqr["topology"] == "fused"
    assert out.lqr["estimator_estimates"] == steps
    assert out.lqr["estimator_predict_only"] == 0
    assert out.lqr["commands"] == steps
    assert sorted(p.estimate_steps) == list(range(steps))


def _ratios(closed: dict[str, list[float]], opened: dict[str, list[float]]) -> dict[str, float]:
    return {k: float(np.linalg.norm(opened[k]) / np.linalg.norm(closed[k])) for k in closed}


# [reduced] slow since the default run's 6 min budget ([linear] runs the same nodes)
@pytest.mark.parametrize("plant_kind", [pytest.param("reduced", marks=pytest.mark.slow), "linear"])
def test_closed_loop_lowers_node6_rms(atr_design_file_default: Path,
                                      atr_design_file_paper: Path, atr_plant: Any,
                                      plant_kind: str) -> None:
    """The paper's Fig. 10 measure: 1 s of sim time, same seed, zeta_s = 0, lockstep, in
    process (rclpy's SingleThreadedExecutor); the ratios open/closed of the RMS of |F|, |M|,
    |V|, |Omega| at node 6 are printed and equal run_direct's.

    ``plant:=reduced`` with the paper's design (its 13 modes are the plant; the paper does not
    state the plant order of its Fig. 10): >= 3x on |F| and |M| (bench_node6: 5-8x over five
    seeds).
    ``plant:=linear`` (full order) with the default design (every mode in the controller
    model, the blade's filter): node 6's |F| is dominated by modes above the design band, so
    over 1 s |F| stays at the open-loop level while |M| is halved (the 60 s run: see
    test_default_loop_is_no_worse_than_open_loop in tests/loop/test_direct.py).
    """
    from blade_model.designfile import load_design

    design = atr_design_file_paper if plant_kind == "reduced" else atr_design_file_default
    loaded = load_design(design)
    seed, steps = 0, 1000
    common: dict[str, Any] = {"duration": 1.0, "seed": seed, "parameter_services": False,
                              "executor": "rclpy", "authenticate": False,
                              "sim": {"plant": plant_kind}}
    closed = _run(LoopConfig(str(design), **common))
    opened = _run(LoopConfig(str(design), open_loop=True, **common))
    r = _ratios(closed.sim["rms"], opened.sim["rms"])
    print(f"\nnode 6 RMS (plant:={plant_kind}, lockstep, in-process, 1 s, seed {seed}, "
          f"zeta_s = 0): RMS node 6 open/closed: |F| {r['F']:.3f}x  |M| {r['M']:.3f}x  "
          f"|V| {r['V']:.3f}x  |Omega| {r['Omega']:.3f}x")
    ref_c = run_direct(atr_plant, loaded, steps, seed, noise=DEFAULT_NOISE, plant_kind=plant_kind)
    ref_o = run_direct(atr_plant, loaded, steps, seed, noise=DEFAULT_NOISE, open_loop=True,
                       plant_kind=plant_kind)
    ref = _ratios({k: v.tolist() for k, v in ref_c.rms_node().items()},
                  {k: v.tolist() for k, v in ref_o.rms_node().items()})
    for k in r:
        assert r[k] == pytest.approx(ref[k], rel=1e-12)
    assert closed.sim["clamp_count"] == 0  # the actuators stay inside +-1500 V
    if plant_kind == "reduced":
        assert r["F"] >= 3.0
        assert r["M"] >= 3.0
    else:
        assert r["M"] > 2.0
        assert r["V"] > 1.0
        assert r["Omega"] > 1.0


@pytest.mark.parametrize("keyed", [False, True], ids=["no-key", "run-key"])
def test_hostile_writer_is_rejected_and_the_loop_is_unaffected(
        atr_design_file_default: Path, atr_plant: Any, atr_design_file_default_loaded: Any,
        tmp_path: Path, keyed: bool) -> None:
    """Another participant publishes on sensor_voltages, modal_estimate and actuator_command
    (the design's digest; wrong lengths, NaN/Inf, stale steps). Without the run key its
    messages are rejected as unauthenticated and its writers banned; with the key and the
    run (an insider) as foreign writers (the legitimate ones are pinned). Nothing crashes,
    and the loop's result is exactly the undisturbed one."""
    from blade_model.designfile import load_design
    from blade_node_base.auth import read_key, write_key

    steps = 600
    holder: dict[str, Any] = {}
    key_file = write_key(tmp_path / "loop.key")
    run = "5a" * 16  # the run's identity, which the insider knows

    def probe(ctx: Any) -> Any:
        holder["probe"] = Probe(ctx)
        return holder["probe"].node

    def saboteur(ctx: Any) -> Any:
        import rclpy.node

        def active() -> bool:  # while the loop runs (afterwards its writers have left the
            return 20 < len(holder["probe"].us) < steps - 10  # graph: a keyed writer repins)

        digest = load_design(atr_design_file_default).digest
        holder["sab"] = Saboteur(ctx, digest, atr_design_file_default_loaded.Ad.shape[0], active,
                                 key=read_key(key_file) if keyed else None,
                                 run=bytes.fromhex(run) if keyed else None)
        assert isinstance(holder["sab"].node, rclpy.node.Node)
        return holder["sab"].node

    cfg = LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=5,
                     sim={"expected_subscribers": 2}, parameter_services=False,
                     key_file=str(key_file), run_nonce=run)
    out = _run(cfg, probe, saboteur)
    sent = holder["sab"].sent
    assert sum(sent.values()) >= 27, sent
    ref = run_direct(atr_plant, atr_design_file_default_loaded, steps, 5, noise=DEFAULT_NOISE)
    p = holder["probe"]
    np.testing.assert_array_equal(p.series(p.us, steps), ref.us)
    assert out.sim["steps"] == steps
    assert out.estimator is not None
    assert out.lqr is not None
    est, lqr, sim = out.estimator["rejected"], out.lqr["rejected"], out.sim["rejected"]
    print(f"\nrejected: estimator {est}, lqr {lqr}, blade_sim {sim}; sent {sent}")
    for counts in (est, lqr, sim):
        if keyed:
            assert set(counts) == {"foreign_writer"}, counts
        else:
            assert counts.get("unauthenticated", 0) == 1, counts  # then banned
            assert counts.get("banned_writer", 0) > 0, counts
            assert set(counts) == {"unauthenticated", "banned_writer"}, counts
    assert out.estimator["predict_only"] == 0
    verdict, reasons = out.verdict()
    assert verdict == "DEGRADED"
    assert any("another participant" in r for r in reasons), reasons


def test_malformed_input_from_the_pinned_writer_is_rejected(atr_design_file_default: Path) -> None:
    """Authenticated messages of the pinned writer that are malformed (wrong length, NaN/Inf,
    a stale step, a stamp that is not the step's sim time, another design): each rejected
    with its reason; a good one after them is accepted."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from blade_node_base.auth import RUN_BYTES
    from estimator_node.node import EstimatorNode

    ctx = Context()
    rclpy.init(context=ctx)
    node = EstimatorNode(ctx, parameter_overrides=[
        Parameter("design_file", value=str(atr_design_file_default)),  # type: ignore[no-untyped-call]
        Parameter("expected_subscribers", value=0)])  # type: ignore[no-untyped-call]
    try:
        codec = node.in_codec  # shares the node's run identity: the run is this one
        codec.run.value = bytes(range(RUN_BYTES))
        codec.writer = bytes(range(16))  # the pinned writer, as its message info names it
        gid = {"publisher_gid": codec.writer}
        digest = node.design.digest

        def send(k: int, us: list[float], stamp_ns: int | None = None,
                 design: str = digest) -> None:
            t = round(k * node.design.dt * 1e9) if stamp_ns is None else stamp_ns
            node._on_sensor(codec.encode({
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}}, "k": k,
                "us": us, "applied_k": -1, "applied_ua_dot": [0.0] * 24, "design": design}),
                gid)

        good = [1e-3] * 24
        send(0, good)
        send(1, good[:-1])
        send(1, [*good[:3], float("nan"), *good[4:]])
        send(0, good)  # a repeat: answered, not rejected
        send(1, good, stamp_ns=5)
        send(1, good, design="0" * 64)
        send(1, good)
        counts = node.rejections.counts
        assert counts == {"wrong_length": 1, "non_finite": 1, "stamp_mismatch": 1,
                          "foreign_design": 1}, counts
        assert node.stream.last_k == 1
        assert node.stream.estimates == 2
        assert node.status()[0] == 2  # foreign design: ERROR on diagnostics
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_design_mismatch_never_closes_the_loop(atr_design_file_default: Path,
                                               atr_design_file_zs008: Path) -> None:
    """A plant on another design (for ζs = 0.008) than the estimator and the LQR (the
    default design): its messages are rejected (no node stops on what a peer sends), the
    loop never closes, and the run's error says why. A plant's own design of another rate,
    computed from the blade, takes the same digest check (the slow
    ``test_design_mismatch_of_the_rate_never_closes_the_loop``)."""
    cfg = LoopConfig(str(atr_design_file_default), duration=0.05, parameter_services=False)
    cfg.sim = {"design_file": str(atr_design_file_zs008), "step_timeout": 2.0}
    _assert_the_loop_never_closes(cfg)


# slow since the default run's 6 min budget (a 500 Hz design computed for the plant, 14 s
# on a cold cache); covered there by test_design_mismatch_never_closes_the_loop
@pytest.mark.slow
def test_design_mismatch_of_the_rate_never_closes_the_loop(atr_design_file_default: Path
                                                           ) -> None:
    """A plant computed for 500 Hz with estimator/lqr on the 1 kHz design: its messages are
    rejected, the loop never closes, and the run's error says why."""
    cfg = LoopConfig(str(atr_design_file_default), duration=0.05, parameter_services=False)
    cfg.sim = {"design_file": "", "blade": "atr", "rate_hz": 500.0, "step_timeout": 2.0}
    _assert_the_loop_never_closes(cfg)


def _assert_the_loop_never_closes(cfg: LoopConfig) -> None:
    """The run of a plant on a design its estimator and LQR do not have: it fails, naming
    the missing first command and the rejection of the foreign design."""
    with pytest.raises(LoopError) as info:
        _run(cfg)
    text = str(info.value)
    print(f"\n{text}")
    assert "no actuator command for step 0" in text
    assert "foreign_design" in text


def test_realtime_mode_counts_deadlines_and_latency(atr_design_file_d1_zs008: Path) -> None:
    """Realtime, in process: wall-clock steps; every due command is either on time or a
    counted deadline miss; latency statistics come from every command received. Under
    SCHED_FIFO where this process may use it (the nodes report it; the previous policy is
    restored afterwards)."""
    from blade_ros.rtsched import current_priority

    prio = 11 if fifo_allowed() else 0
    out = _run(LoopConfig(str(atr_design_file_d1_zs008), mode="realtime", duration=0.5,
                          parameter_services=False, rt_priority=prio))
    s = out.sim
    assert [c["rt_priority"] for c in (s, out.estimator, out.lqr) if c] == [prio] * 3
    assert current_priority() == 0
    print(f"\nrealtime in-process 0.5 s, d = 1: deadline misses {s['deadline_misses']} of "
          f"{s['due_steps']}, late {s['late_commands']}, latency {s['latency_us']}, realtime "
          f"factor {s['realtime_factor']:.3f}, catch-up steps {s['tick_overruns']}")
    assert s["steps"] == 500
    assert s["due_steps"] == 499  # step 0 has no command due with d = 1
    assert 0 <= s["deadline_misses"] <= s["due_steps"]
    assert s["latency_samples"] > 0
    assert s["latency_us"]["p50"] <= s["latency_us"]["p99"] <= s["latency_us"]["max"]
    assert 0 < s["realtime_factor"] <= 1.01
    assert out.lqr is not None
    assert out.lqr["commands"] > 0


def test_nonlinear_plant_closes_the_loop_like_run_direct(
        atr_design_file_default: Path, atr_plant: Any,
        atr_design_file_default_loaded: Any) -> None:
    """`plant:=nonlinear`: the nodes around the nonlinear plant reproduce the direct-call
    loop with the same plant bit for bit."""
    steps = 150
    cfg = LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=4,
                     sim={"expected_subscribers": 2, "plant": "nonlinear"},
                     parameter_services=False)
    out, p = _run_probed(cfg)
    ref = run_direct(atr_plant, atr_design_file_default_loaded, steps, 4, noise=DEFAULT_NOISE,
                     plant_kind="nonlinear")
    np.testing.assert_array_equal(p.series(p.us, steps), ref.us)
    np.testing.assert_array_equal(p.series(p.ua_dot, steps), ref.ua_dot)
    assert out.sim["steps"] == steps
    assert np.all(np.isfinite(ref.node_states))


def test_stability_monitor_trips_in_process(atr_design_file_paper: Path, atr_plant: Any) -> None:
    """An unstable design closed with allow_unstable (the paper's controller on the full plant
    at zeta_s = 0): the LQR node's monitor trips before ua saturates, reports ERROR on
    diagnostics, the plant is never clamped, the run's verdict is DEGRADED; the nodes trip
    at exactly the step of the direct-call loop."""
    from blade_model.designfile import load_design
    from blade_model.feedback import StabilityMonitor

    steps = 3000
    cfg = LoopConfig(str(atr_design_file_paper), duration=steps / 1000, seed=1,
                     sim={"allow_unstable": True, "expected_subscribers": 2},
                     parameter_services=False, lqr={"diagnostics_period": 0.05})
    out, p = _run_probed(cfg)
    assert out.lqr is not None
    mon = StabilityMonitor()
    run_direct(atr_plant, load_design(atr_design_file_paper), steps, 1, noise=DEFAULT_NOISE,
                     monitor=mon)
    assert out.lqr["monitor_trips"] == 1
    assert out.lqr["monitor_trip_step"] == mon.trip_step
    assert out.lqr["max_abs_ua"] < 1500.0
    assert out.sim["clamp_count"] == 0
    errors = [d for d in p.diag if d[0].startswith("lqr") and d[1] == 2]
    assert errors
    assert "STABILITY MONITOR" in errors[0][2]
    verdict, reasons = out.verdict()
    assert verdict == "DEGRADED"
    assert "stability monitor" in reasons[0]
    assert out.sim["stability"]["stable"] is False


def test_an_unstable_design_is_refused_by_the_plant_node(atr_design_file_paper: Path) -> None:
    from blade_node_base.errors import NodeConfigError

    cfg = LoopConfig(str(atr_design_file_paper), duration=0.01, parameter_services=False)
    with pytest.raises(NodeConfigError, match=r"refusing to close the loop.*bf9.*allow_unstable"):
        _run(cfg)

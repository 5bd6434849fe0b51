"""All loop nodes (and the recorder) in this process on one executor: `run_in_process`.

The executor is `blade_ros.executor.LoopExecutor` unless ``LoopConfig.executor`` is ``rclpy``
(rclpy's SingleThreadedExecutor, kept for comparisons and tests).
"""

from __future__ import annotations

import dataclasses
import secrets
import tempfile
import time
from pathlib import Path
from typing import Any

from .config import LoopConfig
from .errors import LoopError
from .processes import check_record_output
from .summary import LoopSummary, rejections_text

__all__ = ["run_in_process"]


def _overrides(values: dict[str, Any]) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]  # type: ignore[no-untyped-call]


def run_in_process(cfg: LoopConfig, extra_nodes: tuple[Any, ...] = (),
                   context: Any = None) -> LoopSummary:
    """All nodes (+ the recorder) in this process on one executor (``cfg.executor``).

    Args:
        cfg: the run.
        extra_nodes: callables ``f(context) -> Node`` added to the executor (tests' probes).
        context: an initialised rclpy Context to use (default: a new one, shut down after).

    Raises:
        NodeConfigError: from the nodes; LoopError: timeout, a node's fatal error, a refused
        ``cfg.rt_priority``, an unusable ``cfg.record`` before any node starts
        (`blade_bringup.processes.check_record_output`), a recording that fails (e.g. a full
        disk).
    """
    from blade_node_base.auth import RUN_BYTES, write_key
    from blade_ros.dds_memory import apply_to_this_process
    from blade_ros.errors import RecorderError
    from blade_ros.rtsched import SchedulingError, realtime_priority

    if context is None:  # readers that free what a peer's oversized messages took
        apply_to_this_process(fresh_only=True)
    check_record_output(cfg.record, cfg.overwrite)
    try:
        with tempfile.TemporaryDirectory(prefix="blade-key-") as tmp, \
                realtime_priority(cfg.rt_priority):
            if cfg.key_file is None:  # the run's own key
                cfg = dataclasses.replace(cfg, key_file=str(write_key(Path(tmp) / "loop.key")))
            if cfg.run_nonce is None:  # and its own identity, whatever the key
                cfg = dataclasses.replace(cfg, run_nonce=secrets.token_hex(RUN_BYTES))
            return _run_in_process(cfg, extra_nodes, context)
    except (SchedulingError, RecorderError) as exc:  # the recorder's name the file
        raise LoopError(str(exc)) from None


def _run_in_process(cfg: LoopConfig, extra_nodes: tuple[Any, ...], context: Any
                    ) -> LoopSummary:
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from blade_ros.executor import make_executor
    from blade_ros.session import stop_on_signals
    from blade_sim_node.node import BladeSimNode
    from estimator_node.node import EstimatorNode
    from lqr_node.node import LqrNode

    own = context is None
    ctx = Context() if context is None else context
    if own:
        rclpy.init(args=["blade_loop", "--ros-args", "--log-level", cfg.log_level], context=ctx,
                   signal_handler_options=SignalHandlerOptions.NO)
    kinds = {"blade_sim": BladeSimNode, "estimator": EstimatorNode, "lqr": LqrNode}
    nodes: list[Any] = []
    rec: Any = None
    t0 = time.monotonic()
    try:
        with stop_on_signals() as stop:
            for name, values in cfg.node_parameters(in_process=True).items():
                nodes.append(kinds[name](ctx, parameter_overrides=_overrides(values),
                                         start_parameter_services=cfg.parameter_services))
            sim = nodes[0]
            executor = make_executor(ctx, cfg.executor)
            for n in nodes:
                executor.add_node(n)
            extras = [f(ctx) for f in extra_nodes]
            for n in extras:
                executor.add_node(n)
            if cfg.record:
                rec = _in_process_recorder(ctx, cfg)
                sim.compose_recorder(rec)
                executor.add_node(rec.node)
            end = time.monotonic() + cfg.wall_limit()
            shown = 0.0
            while not sim.finished and not stop["signal"]:
                executor.spin_once(timeout_sec=0.1)
                if cfg.progress is not None and time.monotonic() - shown >= 0.5:
                    shown = time.monotonic()
                    cfg.progress(sim.loop.k, sim.loop.n_steps or 0)
                if time.monotonic() > end:
                    msg = f"the loop did not finish within {cfg.wall_limit():g} s"
                    raise LoopError(msg)
            _settle(executor)
            for n in nodes[1:]:
                if n.fatal is not None:
                    raise LoopError(f"{n.get_name()}: {n.fatal}")
            if sim.fatal is not None:
                others = rejections_text({n.get_name(): n.counters() for n in nodes[1:]})
                raise LoopError(f"{sim.fatal}" + (f"; {others}" if others else ""))
            sim.finish_companions(executor)
            recorded = None if rec is None else rec.summary()
            rec = None  # destroyed by finish_companions
            if sim.fatal is not None:
                raise LoopError(str(sim.fatal))
            for n in nodes:
                n.close()
            counters = {n.get_name(): n.counters() for n in nodes}
            executor.shutdown()
            return LoopSummary(counters["blade_sim"], counters.get("estimator"),
                               counters.get("lqr"), time.monotonic() - t0,
                               cfg.record, bool(stop["signal"]), recorder=recorded)
    finally:
        for n in nodes:
            n.destroy_node()
        if rec is not None:
            rec.node.destroy_node()
        if own and ctx.ok():
            rclpy.shutdown(context=ctx)


def _settle(executor: Any, quiet: float = 0.1, limit: float = 2.0) -> None:
    """Spin until ``quiet`` seconds pass without a message (the last step's messages
    delivered), at most ``limit`` seconds. An executor that does not count its messages
    (rclpy's) waits for ``quiet`` seconds without any callback instead, which the nodes'
    10–50 ms timers never leave: the limit ends it."""
    end = time.monotonic() + limit
    counted = hasattr(executor, "messages_taken")
    last, seen = time.monotonic(), -1
    while time.monotonic() < end:
        t = time.monotonic()
        executor.spin_once(timeout_sec=quiet)
        if counted:
            if executor.messages_taken != seen:
                seen, last = executor.messages_taken, time.monotonic()
            elif time.monotonic() - last >= quiet:
                return
        elif time.monotonic() - t >= 0.9 * quiet:
            return


def _in_process_recorder(ctx: Any, cfg: LoopConfig) -> Any:
    """The recorder composed into the plant node (`blade_ros.recorder.create_recorder`)."""
    from blade_node_base.recording import admission
    from blade_ros.recorder import create_recorder
    from blade_sim_node.node import LOCAL_TOPICS

    return create_recorder(ctx, {**cfg.recorder_parameters(), "node_parameters": False,
                                 "local_topics": list(LOCAL_TOPICS)}, admission=admission)

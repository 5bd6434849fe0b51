"""Helpers of the node tests: the default noise, probes and saboteurs on the loop topics."""

from __future__ import annotations

import array
from collections.abc import Callable
from typing import Any

import numpy as np

from blade_model.noise import NoiseSpec
from blade_ros import topics

#: The nodes' default noise (blade_sim parameters): 0.01 N white on f2, f3, m1 of every
#: element, 10 V/s command noise, the blade's 1 mV sensor noise.
DEFAULT_NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


class Probe:
    """Collects the first well-formed message per step k of sensor_voltages and
    actuator_command, and every diagnostics status (in one rclpy node); ``mode``: the loop's
    (realtime loop topics are best-effort, which a reliable reader would not match)."""

    def __init__(self, context: Any, name: str = "probe", mode: str = "lockstep") -> None:
        from rclpy.node import Node

        self.node = Node(name, context=context)
        self.us: dict[int, np.ndarray[Any, Any]] = {}
        self.ua_dot: dict[int, np.ndarray[Any, Any]] = {}
        self.diag: list[tuple[str, int, str, dict[str, str]]] = []
        self.estimate_steps: list[int] = []
        self.node.create_subscription(
            topics.message_class(topics.MODAL_ESTIMATE.type_name), topics.MODAL_ESTIMATE.name,
            self._on_estimate, topics.loop_qos(topics.MODAL_ESTIMATE, mode, depth=1000))
        for spec, store, field in ((topics.SENSOR_VOLTAGES, self.us, "us"),
                                   (topics.ACTUATOR_COMMAND, self.ua_dot, "ua_dot")):
            self.node.create_subscription(topics.message_class(spec.type_name), spec.name,
                                          self._keep(store, field),
                                          topics.loop_qos(spec, mode, depth=1000))
        self.node.create_subscription(
            topics.message_class(topics.DIAGNOSTICS.type_name), topics.DIAGNOSTICS.name,
            self._on_diag, topics.qos_profile(topics.DIAGNOSTICS.qos, depth=1000))

    @staticmethod
    def _keep(store: dict[int, Any], field: str) -> Callable[[Any], None]:
        def cb(msg: Any) -> None:
            v = np.array(getattr(msg, field))
            if msg.k not in store and v.size == 24 and np.all(np.isfinite(v)):
                store[int(msg.k)] = v
        return cb

    def _on_estimate(self, msg: Any) -> None:
        self.estimate_steps.append(int(msg.k))

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            self.diag.append((st.name, st.level[0], st.message,
                              {kv.key: kv.value for kv in st.values}))

    def newest(self, store: dict[int, Any]) -> int:
        return max(store, default=-1)

    def series(self, store: dict[int, Any], steps: int) -> np.ndarray[Any, Any]:
        missing = [k for k in range(steps) if k not in store]
        assert not missing, f"{len(missing)} steps missing, first {missing[:5]}"
        return np.array([store[k] for k in range(steps)])


def f64(values: Any) -> array.array[float]:
    return array.array("d", [float(x) for x in values])


class Saboteur:
    """Publishes malformed messages (correct design digest) on the loop topics from its own
    writers: wrong length, NaN / Inf, and steps from the past, cycling through them on a
    wall-clock timer. With ``key`` and ``run`` (the run's) they carry valid authentication
    tags of its own writers — an insider of the run; without, none."""

    KINDS = ("wrong_length", "non_finite", "stale_step")

    def __init__(self, context: Any, digest: str, n_x: int, active: Callable[[], bool],
                 period: float = 0.005, key: bytes | None = None,
                 run: bytes | None = None) -> None:
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType
        from rclpy.node import Node

        from blade_node_base.auth import Authenticator
        from blade_node_base.wire import FlatCodec, RunIdentity
        from blade_ros.rcl_compat import publisher_gid

        self.node = Node("saboteur", context=context)
        self.digest = digest
        self.n_x = n_x
        specs = (topics.SENSOR_VOLTAGES, topics.MODAL_ESTIMATE, topics.ACTUATOR_COMMAND)
        self.pubs = {s.name: self.node.create_publisher(topics.message_class(s.type_name),
                                                       s.name, topics.qos_profile(s.qos))
                     for s in specs}
        self.codecs = {s.name: FlatCodec(s.type_name, None if key is None
                                         else Authenticator(key, s.name), RunIdentity(run))
                       for s in specs}
        for name, codec in self.codecs.items():  # its tags name its own writers
            codec.writer = publisher_gid(self.pubs[name])
        self.sent: dict[tuple[str, str], int] = {}
        self.active = active
        self.i = 0
        self.node.create_timer(period, self._send,
                               clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _send(self) -> None:
        if not self.active():
            return
        topic = list(self.pubs)[self.i % 3]
        kind = self.KINDS[(self.i // 3) % 3]
        self.i += 1
        n = {"sensor_voltages": 24, "modal_estimate": self.n_x, "actuator_command": 24}[topic]
        values = [1e-3] * n
        if kind == "wrong_length":
            values = values[:-1]
        elif kind == "non_finite":
            values[3] = float("nan") if self.i % 2 else float("inf")
        # k = 0: a step of the past once the loop runs (and never a future one)
        fields: dict[str, Any] = {"header": {"stamp": {"sec": 0, "nanosec": 0}}, "k": 0,
                                  "design": self.digest}
        if topic == "sensor_voltages":
            fields.update(us=values, applied_k=-1, applied_ua_dot=[0.0] * 24)
        elif topic == "modal_estimate":
            fields.update(x_hat=values, innovation_norm=0.0, covariance_trace=0.0)
        else:
            fields.update(ua_dot=values, ua=[0.0] * len(values))
        self.pubs[topic].publish(self.codecs[topic].encode(fields))
        self.sent[(topic, kind)] = self.sent.get((topic, kind), 0) + 1


class SpinThread:
    """A probe node in its own context, spun by a background thread (multi-process tests)."""

    def __init__(self, mode: str = "lockstep") -> None:
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.probe = Probe(self.ctx, mode=mode)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.probe.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self._stop = True
        self.thread.join(timeout=5)
        self.executor.shutdown()
        node: Any = self.probe.node
        node.destroy_node()
        rclpy.shutdown(context=self.ctx)


REFERENCE_SCRIPT = """
import sys, numpy as np
from blade_model.designfile import load_design
from blade_loop.direct import run_direct
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant
df = load_design(sys.argv[1])
r = run_direct(build_plant(df.blade), df, int(sys.argv[2]), int(sys.argv[3]),
               noise=NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3))
np.savez(sys.argv[4], us=r.us, ua_dot=r.ua_dot, **{k: v for k, v in r.rms_node().items()})
"""


def reference_in_child(design: Any, steps: int, seed: int, out: Any) -> dict[str, Any]:
    """run_direct in a process with the node processes' BLAS threading (`blade_bringup.processes`
    `child_environment`): OpenBLAS sums differently with another thread count."""
    import subprocess
    import sys

    from blade_bringup import child_environment

    subprocess.run([sys.executable, "-c", REFERENCE_SCRIPT, str(design), str(steps), str(seed),
                    str(out)], check=True, env=child_environment(), timeout=300)
    with np.load(out) as data:
        return {k: data[k] for k in data.files}

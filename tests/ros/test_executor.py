"""`blade_ros.executor.LoopExecutor`: every kind of entity is served, as rclpy's executor does."""

from __future__ import annotations

import array
import time
from typing import Any

import pytest

from blade_ros import topics


def _spin_until(ex: Any, done: Any, limit: float = 5.0) -> None:
    end = time.monotonic() + limit
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    assert done(), "condition not reached"


def test_subscriptions_timers_guards_services_and_events(ros_context: Any) -> None:
    from rcl_interfaces.srv import ListParameters  # type: ignore[import-untyped]
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from blade_ros.executor import LoopExecutor

    a = Node("exec_a", context=ros_context)
    b = Node("exec_b", context=ros_context)
    ex = LoopExecutor(context=ros_context)
    ex.add_node(a)
    ex.add_node(b)
    assert a.executor is ex
    cls = topics.message_class(topics.SENSOR_VOLTAGES.type_name)
    got: list[int] = []
    infos: list[Any] = []
    b.create_subscription(cls, "exec_test", lambda m: got.append(int(m.k)),
                          topics.qos_profile(topics.QosKind.LOOP))
    b.create_subscription(cls, "exec_test", lambda _m, i: infos.append(i),
                          topics.qos_profile(topics.QosKind.LOOP), raw=True)
    pub = a.create_publisher(cls, "exec_test", topics.qos_profile(topics.QosKind.LOOP))
    _spin_until(ex, lambda: pub.get_subscription_count() == 2)
    for k in range(50):  # queued before the spin: one wake-up drains them
        m = cls()
        m.k = k
        m.us = array.array("d", [0.5] * 3)
        pub.publish(m)
    _spin_until(ex, lambda: len(got) == 50 and len(infos) == 50)
    assert got == list(range(50))
    assert isinstance(infos[0], dict)
    assert "source_timestamp" in infos[0]

    # a one-shot timer destroying itself, a guard condition triggered from a callback
    fired: list[str] = []
    guard = a.create_guard_condition(lambda: fired.append("guard"))

    def once() -> None:
        fired.append("timer")
        tmr.cancel()
        a.destroy_timer(tmr)
        guard.trigger()

    tmr = a.create_timer(0.01, once)
    _spin_until(ex, lambda: fired == ["timer", "guard"])
    ex.spin_once(timeout_sec=0.05)
    assert fired == ["timer", "guard"]

    # a service (the parameter service) answered, a client's future completed
    cli = b.create_client(ListParameters, "/exec_a/list_parameters")
    assert cli.wait_for_service(timeout_sec=5.0)
    future = cli.call_async(ListParameters.Request())
    _spin_until(ex, future.done)
    assert "use_sim_time" in future.result().result.names

    # a QoS event waitable: an incompatible (best effort) publisher is reported
    events: list[Any] = []
    b.create_subscription(cls, "exec_qos", lambda _m: None,
                          topics.qos_profile(topics.QosKind.LOOP),
                          event_callbacks=SubscriptionEventCallbacks(
                              incompatible_qos=events.append))
    a.create_publisher(cls, "exec_qos", QoSProfile(  # type: ignore[no-untyped-call]
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    _spin_until(ex, lambda: bool(events))

    ex.shutdown()
    assert a.executor is None
    assert ex.spin_once(timeout_sec=0.01) == 0
    a.destroy_node()
    b.destroy_node()


def test_callback_exceptions_propagate(ros_context: Any) -> None:
    from rclpy.node import Node

    from blade_ros.executor import LoopExecutor

    n = Node("exec_raise", context=ros_context)
    ex = LoopExecutor(context=ros_context)
    ex.add_node(n)

    def boom() -> None:
        raise ValueError("from the callback")

    n.create_timer(0.005, boom)
    ex.spin_once(timeout_sec=0.0)  # (the timer is not due yet)
    time.sleep(0.01)
    with pytest.raises(ValueError, match="from the callback"):
        ex.spin_once(timeout_sec=1.0)
    ex.shutdown()
    n.destroy_node()


def test_make_executor_kinds(ros_context: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.executors import SingleThreadedExecutor

    from blade_ros.executor import EXECUTOR_ENV, LoopExecutor, make_executor

    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert isinstance(make_executor(ros_context), LoopExecutor)
    monkeypatch.setenv(EXECUTOR_ENV, "rclpy")
    assert isinstance(make_executor(ros_context), SingleThreadedExecutor)
    assert isinstance(make_executor(ros_context, "loop"), LoopExecutor)
    with pytest.raises(ValueError, match="expected 'loop' or 'rclpy'"):
        make_executor(ros_context, "events")

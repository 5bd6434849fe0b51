"""The controller's and the estimator's loop semantics without transport: step order against
stamps, gap bridging and resynchronisation of the Kalman stream, decisions with and without
an estimate, the watchdog's catch-up. Small random matrices; every expected value is computed
here independently (the filter recursion written out, the gain applied by hand)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blade_loop.checks import Rejections
from blade_loop.controller_step import ControllerStep, FusedController, Reply
from blade_loop.estimator_stream import EstimatorStream
from blade_loop.realtime import CATCH_UP_STEPS
from blade_loop.sequence import StepOrder, StepSequence, step_time_ns
from blade_model.feedback import KalmanEstimator, LqrController, StabilityMonitor, Watchdog

DT = 1e-3
N_X, N_ACT, N_S = 4, 2, 3
RNG = np.random.default_rng(7)
AD = 0.9 * np.eye(N_X) + 0.01 * RNG.standard_normal((N_X, N_X))
BD = RNG.standard_normal((N_X, N_ACT))
C = RNG.standard_normal((N_S, N_X))
M = 0.1 * RNG.standard_normal((N_X, N_S))
K = RNG.standard_normal((N_ACT, N_X))


class Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, m: str) -> None:
        self.lines.append(m)

    warning = error = info


def sequence(mode: str = "lockstep", max_jump: int = 500) -> StepSequence:
    return StepSequence("topic", mode, DT, max_jump, Rejections(lambda _m: None, 0.0), Log())


def test_step_order_against_the_stamps() -> None:
    seq = sequence("lockstep")
    assert seq.check(0, 0) is StepOrder.NEXT
    assert seq.check(1, step_time_ns(1, DT) + 1) is StepOrder.REJECTED  # not its sim time
    assert seq.check(0, 0) is StepOrder.REJECTED  # not after 0
    assert seq.check(3, step_time_ns(3, DT)) is StepOrder.NEXT  # a gap is fine
    assert seq.check(900, step_time_ns(900, DT)) is StepOrder.RESYNC  # > max_jump
    assert seq.last == 900
    assert seq.resyncs == 1
    assert seq.rejections.counts == {"stamp_mismatch": 1, "stale_step": 1}
    rt = sequence("realtime")
    assert rt.check(10, 10**9) is StepOrder.NEXT
    # 100 steps (0.1 s) in 1 ms of stamps: a poisoned index (slack 50 ms)
    assert rt.check(110, 10**9 + 10**6) is StepOrder.REJECTED
    assert rt.check(60, 10**9 + 49 * 10**6) is StepOrder.NEXT  # 50 steps in 49 ms: slack
    assert rt.rejections.counts == {"step_jump": 1}


def manual_filter(steps: list[tuple[np.ndarray[Any, Any] | None, np.ndarray[Any, Any]]]
                  ) -> np.ndarray[Any, Any]:
    """x̂ after (us or None, applied rate) steps, the first one only updating."""
    x = np.zeros(N_X)
    for i, (us, u) in enumerate(steps):
        prior = x if i == 0 else AD @ x + BD @ u
        x = prior if us is None else prior + M @ (us - C @ prior)
    return x


def test_a_gap_is_bridged_with_the_commands_that_were_due() -> None:
    d = 1
    stream = EstimatorStream(KalmanEstimator(AD, BD, C, M), d, sequence())
    us = [RNG.standard_normal(N_S) for _ in range(6)]
    rates = {j: np.full(N_ACT, j + 1.0) for j in range(6)}
    for j in range(3):
        stream.note_command(j, rates[j])  # the fused controller's own commands
    assert stream.accept(0, 0, us[0], -1, np.zeros(N_ACT)) == 0
    assert stream.accept(1, step_time_ns(1, DT), us[1], -1, np.zeros(N_ACT)) == 1
    # steps 2 and 3 lost; step 4 names the command applied over [3, 4): command 2
    assert stream.accept(4, step_time_ns(4, DT), us[4], 2, rates[2]) == 4
    # the bridged periods [1, 2) and [2, 3) had commands 0 and 1 applied (m - 1 - d)
    expect = manual_filter([(us[0], np.zeros(N_ACT)), (us[1], np.zeros(N_ACT)),
                            (None, rates[0]), (None, rates[1]), (us[4], rates[2])])
    np.testing.assert_allclose(stream.x, expect, rtol=1e-12)
    assert stream.kf.predict_only == 2
    assert stream.repeats(4)
    assert not stream.repeats(3)


def test_a_long_gap_restarts_the_filter() -> None:
    stream = EstimatorStream(KalmanEstimator(AD, BD, C, M), 0, sequence(max_jump=10))
    us = RNG.standard_normal(N_S)
    stream.accept(0, 0, us, -1, np.zeros(N_ACT))
    stream.accept(1, step_time_ns(1, DT), us, 0, np.ones(N_ACT))
    assert stream.accept(50, step_time_ns(50, DT), us, 49, np.ones(N_ACT)) == 50
    assert stream.kf.restarts == 1
    assert stream.kf.predict_only == 0
    np.testing.assert_allclose(stream.x, M @ us, rtol=1e-12)  # from x̂ = 0, update only
    assert stream.accept(51, 0, [1.0, 2.0], 50, np.ones(N_ACT)) is None  # too short
    assert stream.sequence is not None
    assert stream.sequence.rejections.counts == {"wrong_length": 1}


def controller(d: int = 0, periods: int = 5) -> ControllerStep:
    gain = K if d == 0 else np.hstack([K, np.zeros((N_ACT, d * N_ACT))])
    ctl = LqrController(gain, DT, 1500.0, 1e9, Watchdog(periods, 50, 500.0), delay_steps=d)
    return ControllerStep(ctl, StabilityMonitor(), estimate_timeout=0.5, sequence=sequence(),
                          log=Log())


def test_decisions_with_and_without_the_estimate() -> None:
    step = controller(periods=2)
    x = RNG.standard_normal(N_X)
    rate = step.estimated(0, x, 1.0, 0.0)
    assert not isinstance(rate, Reply)
    np.testing.assert_allclose(rate, -K @ x, rtol=1e-12)
    stale = step.without_estimate(1, 0.1)  # the newest estimate, 1 step old
    np.testing.assert_allclose(stale, -K @ x, rtol=1e-12)
    step.without_estimate(2, 0.2)
    assert (step.stale_commands, step.fallback_commands, step.trip_steps) == (2, 0, [])
    safe = step.without_estimate(3, 0.3)  # 3 steps old > 2 periods: the watchdog
    np.testing.assert_array_equal(safe, 0.0)  # zero rate while it holds ua
    assert (step.fallback_commands, step.trip_steps) == (1, [3])
    assert step.estimated(3, x, 1.0, 0.4) is Reply.LATE  # decided already
    assert step.late_estimates == 1
    step.estimated(4, x, 1.0, 0.5)
    assert step.recover_steps == [4]
    assert step.counters()["commands"] == 5


def test_a_repeated_estimate_asks_for_the_command_again() -> None:
    step = controller()
    x = RNG.standard_normal(N_X)
    assert not isinstance(step.on_estimate(0, 0, x, 1.0, 0.0), Reply)
    assert step.on_estimate(0, 0, x, 1.0, 0.0) is Reply.REPEAT
    assert step.on_estimate(1, step_time_ns(1, DT), x[:2], 1.0, 0.0) is None  # too short
    assert step.commands == 1


def test_overdue_steps_realtime_and_lockstep() -> None:
    step = controller(periods=5)
    assert step.overdue_realtime(1.0) is None  # no estimate yet: the plant applies zero
    step.estimated(10, np.zeros(N_X), 1.0, 0.0)
    assert step.overdue_realtime(5.5 * DT) is None  # 5 periods: still fresh
    ks = step.overdue_realtime(7.5 * DT)  # 7 behind: steps up to 17, at most 5 of them
    assert ks == range(17 - CATCH_UP_STEPS + 1, 18)
    assert step.overdue_lockstep(0.4, lambda: False) is None
    assert step.overdue_lockstep(0.6, lambda: False) == 11  # estimate_timeout 0.5 s
    assert step.overdue_lockstep(0.1, lambda: True) == 11  # the estimator left


def test_the_fused_controller_notes_its_commands_for_bridging() -> None:
    step = controller()
    fused = FusedController(EstimatorStream(KalmanEstimator(AD, BD, C, M), 0, sequence()),
                            step)
    us = RNG.standard_normal(N_S)
    rate = fused.on_sensor(0, 0, us, -1, np.zeros(N_ACT), 0.0)
    assert not isinstance(rate, Reply)
    assert rate is not None
    np.testing.assert_array_equal(fused.stream.known[0], rate)
    assert fused.on_sensor(0, 0, us, -1, np.zeros(N_ACT), 0.0) is Reply.REPEAT
    fused.without_estimate(1, 0.1)
    assert set(fused.stream.known) == {0, 1}


def test_a_tripped_monitor_commands_the_safe_state_until_rearmed() -> None:
    step = controller()
    step.monitor = StabilityMonitor(window=1, ratio=2.0, hold=1, warmup=1)
    x = np.ones(N_X)
    step.estimated(0, x, 1.0, 0.0)
    step.estimated(1, x, 1.0, 0.0)
    rate = step.estimated(2, x, 100.0, 0.0)  # 10^4 x the reference energy
    assert step.monitor.tripped
    np.testing.assert_array_equal(rate, 0.0)
    assert step.status(0, None)[0] == 2
    assert step.rearm()
    assert not step.monitor.tripped
    assert not step.rearm()


@pytest.mark.parametrize("innovation", [None, 0.0])
def test_an_open_loop_dither_only_decision_needs_no_monitor(innovation: float | None) -> None:
    step = controller()
    rate = step.estimated(0, np.zeros(N_X), innovation, 0.0)
    assert not isinstance(rate, Reply)
    np.testing.assert_array_equal(rate, 0.0)

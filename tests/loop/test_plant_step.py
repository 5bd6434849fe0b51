"""The plant's loop semantics without transport: admission, the delay line, realtime deadlines
and the safe state, the catch-up grid, the lockstep resend policy. The plant is a stand-in
whose state is just ua (integrated exactly), so every expected number is arithmetic."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blade_loop.checks import Rejections
from blade_loop.plant_step import Admission, PlantStep
from blade_loop.realtime import CATCH_UP_STEPS, RealtimeGrid
from blade_model.feedback import Watchdog

DT = 1e-3
N_ACT = 3


class FakePlant:
    """The interface of `blade_model.simplant.SimulatedPlant` with ua as its only state."""

    def __init__(self) -> None:
        self.dt, self.n_act, self.n_el = DT, N_ACT, 2
        self.ua = np.zeros(N_ACT)
        self.applied: list[np.ndarray[Any, Any]] = []
        self.clamp_count = self.slew_count = 0

    def measure(self) -> np.ndarray[Any, Any]:
        return self.ua.copy()

    def draw_disturbance(self) -> np.ndarray[Any, Any]:
        return np.zeros((self.n_el, 6))

    def node_states(self) -> np.ndarray[Any, Any]:
        return np.full((1, 12), 2.0)

    def advance(self, rate: np.ndarray[Any, Any], w: np.ndarray[Any, Any]) -> None:
        del w
        self.applied.append(np.asarray(rate))
        self.ua = self.ua + DT * np.asarray(rate)


class Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, m: str) -> None:
        self.lines.append(m)

    warning = error = info


def make(mode: str = "lockstep", d: int = 0, n: int | None = None, **kw: Any
         ) -> tuple[PlantStep, FakePlant, Rejections]:
    sim = FakePlant()
    rej = Rejections(lambda _m: None, 0.0)
    return PlantStep(sim, mode, d, n, rejections=rej, log=Log(), **kw), sim, rej  # type: ignore[arg-type]


def lockstep_step(loop: PlantStep, rate: np.ndarray[Any, Any]) -> Admission:
    loop.measure()
    loop.sent(0, 0.0)
    got = loop.offer(loop.k, rate, 0)
    if got is Admission.ACCEPTED:
        loop.advance(*loop.lockstep_command())
    return got


def test_the_delay_line_applies_command_k_minus_d() -> None:
    loop, sim, _ = make(d=2, n=6)
    applied_k = []
    for k in range(6):
        applied_k.append(loop.measure().applied_k)
        loop.sent(0, 0.0)
        assert loop.offer(k, np.full(N_ACT, float(k + 1)), 0) is Admission.ACCEPTED
        loop.advance(*loop.lockstep_command())
    # periods 0 and 1 have no command yet; period k applies command k - 2
    assert [float(a[0]) for a in sim.applied] == [0.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    assert applied_k == [-1, -1, -1, 0, 1, 2]  # step k names the command of period k-1
    assert loop.finished is False
    assert loop.k == 6
    assert loop.rms()["F"] == [2.0, 2.0, 2.0]


def test_lockstep_admission_rules() -> None:
    loop, _, rej = make()
    ok = np.ones(N_ACT)
    assert lockstep_step(loop, ok) is Admission.ACCEPTED  # step 0 applied, plant at 1
    loop.measure()
    loop.sent(0, 0.0)
    assert loop.offer(2, ok, 0) is Admission.REJECTED  # not reached
    assert loop.offer(0, ok, 0) is Admission.REPEATED  # an answer to a re-sent step 0
    assert loop.offer(1, ok[:2], 0) is Admission.REJECTED
    assert loop.offer(1, [1.0, np.nan, 1.0], 0) is Admission.REJECTED
    assert loop.offer(1, ok, 0) is Admission.ACCEPTED
    assert loop.offer(1, ok, 0) is Admission.REJECTED  # the plant no longer waits for it
    assert rej.counts == {"future_step": 1, "wrong_length": 1, "non_finite": 1,
                          "stale_step": 1}
    assert loop.repeated == 1


def test_realtime_deadlines_and_the_newest_older_command() -> None:
    loop, sim, _ = make("realtime", d=1)
    grid = loop.grid
    grid.start(0.0, round(DT * 1e9), 10**12)  # step 0's time: t = 0, wall 1e12 ns
    # command 0 arrives 0.5 ms after step 0 (before step 1, its deadline); command 1 only
    # after step 2 ran (0.6 ms after step 2's time); command 2 never
    arrivals = {1: (0, 0.5e6), 3: (1, 2.6e6)}
    for k in range(4):
        if k in arrivals:
            j, t = arrivals[k]
            assert loop.offer(j, np.full(N_ACT, j + 1.0), round(10**12 + t)) \
                is Admission.ACCEPTED
        rate, index = loop.realtime_command(k * DT)
        loop.measure()
        loop.advance(rate, index)
    # step 0: nothing due; 1: command 0 on time; 2: command 1 due, not there: command 0
    # again (a miss); 3: command 2 due, not there: the newest older, 1 (a miss)
    assert [float(a[0]) for a in sim.applied] == [0.0, 1.0, 1.0, 2.0]
    assert (loop.due_steps, loop.deadline_misses, loop.late_commands) == (3, 2, 1)
    c = loop.counters(1.0)
    assert c["on_time_fraction"] == pytest.approx(1 / 3)
    assert c["command_age_us"]["max"] == pytest.approx(1600.0)  # command 1: 2.6 - 1 ms


def test_a_command_received_after_its_deadline_is_applied_and_a_miss() -> None:
    loop, sim, _ = make("realtime", d=1)
    loop.grid.start(0.0, round(DT * 1e9), 0)
    loop.realtime_command(0.0)
    loop.measure()
    loop.advance(np.zeros(N_ACT), -1)
    # command 0 is due at step 1 (deadline 1 ms); it arrives at 1.2 ms, before the step runs
    assert loop.offer(0, np.ones(N_ACT), 1_200_000) is Admission.ACCEPTED
    rate, index = loop.realtime_command(1.3e-3)
    assert index == 0
    np.testing.assert_array_equal(rate, 1.0)
    assert (loop.deadline_misses, loop.late_applied) == (1, 1)
    del sim


def test_the_safe_state_holds_then_decays_at_its_rate_and_is_left() -> None:
    wd = Watchdog(periods=3, hold_periods=4, decay_rate=500.0)
    loop, sim, _ = make("realtime", d=1, watchdog=wd)
    loop.grid.start(0.0, round(DT * 1e9), 0)
    sim.ua = np.array([2.0, -0.3, 0.0])
    rates = []
    for k in range(12):
        if k == 1:  # command k can come once step k is out
            assert loop.offer(0, np.zeros(N_ACT), 0) is Admission.ACCEPTED
        rate, index = loop.realtime_command(k * DT)
        rates.append(rate)
        loop.measure()
        loop.advance(rate, index)
    # command 0 is fresh until step 1 + 3; from due step 4 (k = 5) the safe state: zero rate
    # for 4 periods, then ua ramps to 0 V at 500 V/s = 0.5 V per period
    assert wd.trips == 1
    assert wd.tripped
    assert loop.safe_steps == 12 - 5
    np.testing.assert_array_equal(rates[5:9], 0.0)
    np.testing.assert_allclose(rates[9], [-500.0, 300.0, 0.0])  # -0.3 V reaches 0 at once
    np.testing.assert_allclose(sim.ua, [2.0 - 3 * 0.5, 0.0, 0.0], atol=1e-12)
    assert loop.status("")[0] == 2
    assert loop.offer(11, np.zeros(N_ACT), 0) is Admission.ACCEPTED  # commands are back
    loop.realtime_command(12 * DT)
    assert not wd.tripped
    assert any("safe state left" in line for line in loop.log.lines)  # type: ignore[union-attr]


def test_publish_times_stay_bounded_without_commands() -> None:
    loop, _, _ = make("realtime", open_loop=True)
    loop.grid.start(0.0, 0, 0)
    for k in range(3000):
        loop.realtime_command(k * DT)
        loop.measure()
        loop.sent(k, 0.0)
        loop.advance(loop.zero, -1)
    assert len(loop.t_pub) <= 1001


def test_lockstep_resend_and_timeout() -> None:
    loop, _, rej = make(resend_period=0.25, step_timeout=1.0)
    loop.measure()
    loop.sent(0, 10.0)
    assert not loop.resend_due(10.2)
    assert loop.resend_due(10.3)
    assert not loop.resend_due(10.5)  # 0.2 s after the re-send
    assert loop.resend_due(10.6)
    assert loop.resent == 2
    assert loop.timeout_error(10.9) == ""
    rej.reject("unauthenticated", "x")
    error = loop.timeout_error(11.1)
    assert "no actuator command for step 0 within 1 s" in error
    assert "'unauthenticated': 1" in error


def test_the_grid_catches_up_five_steps_and_moves_by_the_rest() -> None:
    grid = RealtimeGrid(DT)
    grid.start(0.0, round(DT * 1e9), 5_000)  # the timer's next call one period away
    assert grid.t0 == 0.0
    assert grid.wall0 == 5_000
    assert grid.due(0.0, 0) == 1
    assert grid.due(0.5e-3, 1) == 0
    assert grid.due(2.2e-3, 1) == 2  # steps 1 and 2: one overrun
    assert grid.due(14.5e-3, 3) == CATCH_UP_STEPS  # 12 due: 5 run, the grid moves by 7
    assert (grid.tick_overruns, grid.skipped_periods) == (1 + 4, 7)
    assert grid.t0 == pytest.approx(7 * DT)
    assert grid.deadline_ns(8) == 5_000 + 15_000_000
    assert grid.lateness_ns(8, 15.25e-3) == 250_000

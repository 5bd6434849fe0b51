"""Faults in the plant step: the specs, what each does to the applied rates and the
measurements from its onset on, and a whole run: a controller off from the start is the
open-loop run, bit for bit (the plant draws the same noise either way)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blade_loop.direct import run_direct
from blade_loop.faults import Fault, FaultError, parse_fault
from blade_loop.plant_step import PlantStep

from .test_plant_step import DT, N_ACT, FakePlant


def test_specs_read_and_refused() -> None:
    f = parse_fault("actuator:dead:4-7@20", 24, 24)
    assert (f.kind, f.channels, f.at) == ("actuator:dead", (4, 5, 6, 7), 20.0)
    assert parse_fault(f.spec(), 24, 24) == f
    assert parse_fault("sensor:dead:3,5@1.5", 24, 24).channels == (3, 5)
    assert parse_fault("gain:0.5@10", 24, 24).gain == 0.5
    assert parse_fault("controller:off@30", 24, 24).kind == "controller:off"
    for bad, says in (("actuator:dead:4-30@1", "outside 0..23"), ("gain:-1@1", ">= 0"),
                      ("controller:off", r"KIND\[:ARGS\]@T"), ("valve:stuck:1@2", "unknown kind"),
                      ("actuator:stuck:1@-2", "T >= 0")):
        with pytest.raises(FaultError, match=says):
            parse_fault(bad, 24, 24)


def _run(faults: tuple[Fault, ...], steps: int = 6) -> tuple[FakePlant, list[Any]]:
    sim = FakePlant()
    loop = PlantStep(sim, "lockstep", 0, steps, faults=faults)  # type: ignore[arg-type]
    sim.ua = np.array([3.0, -2.0, 1.0])
    reported, us = [], []
    for k in range(steps):
        m = loop.measure()
        us.append(m.us)
        reported.append(m.applied_rate)
        loop.sent(0, 0.0)
        loop.offer(k, np.full(N_ACT, 100.0), 0)
        loop.advance(*loop.lockstep_command())
    return sim, [reported, us]


def test_each_fault_from_its_onset() -> None:
    onset = 2 * DT
    sim, (reported, _) = _run((Fault("actuator:dead", (0,), onset),
                               Fault("actuator:stuck", (1,), onset)))
    rates = np.array(sim.applied)
    np.testing.assert_array_equal(rates[:2], 100.0)  # before the onset: as commanded
    assert rates[2, 0] == pytest.approx(-(3.0 + 2 * DT * 100.0) / DT)  # to 0 V at once
    np.testing.assert_array_equal(rates[3:, 0], 0.0)  # then held at 0 V
    np.testing.assert_array_equal(rates[2:, 1], 0.0)  # stuck: its voltage kept
    np.testing.assert_array_equal(rates[:, 2], 100.0)  # the others untouched
    assert sim.ua[0] == pytest.approx(0.0, abs=1e-12)
    assert sim.ua[1] == pytest.approx(-2.0 + 2 * DT * 100.0)
    np.testing.assert_array_equal(reported[3], 100.0)  # the loop is told what it commanded
    sim, _ = _run((Fault("gain", (), onset, 0.25),))
    np.testing.assert_array_equal(np.array(sim.applied)[2:], 25.0)
    sim, _ = _run((Fault("controller:off", (), onset),))
    np.testing.assert_array_equal(np.array(sim.applied)[2:], 0.0)
    sim, (_, us) = _run((Fault("sensor:dead", (2,), onset),))
    assert us[1][2] != 0.0
    np.testing.assert_array_equal([u[2] for u in us[2:]], 0.0)


def test_a_controller_off_from_the_start_is_the_open_loop(atr_plant: Any, atr_design_zs008: Any
                                                          ) -> None:
    steps, seed = 400, 3
    atr_design = atr_design_zs008
    opened = run_direct(atr_plant, atr_design, steps, seed, open_loop=True)
    off = run_direct(atr_plant, atr_design, steps, seed,
                     faults=(Fault("controller:off", (), 0.0),))
    np.testing.assert_array_equal(off.us, opened.us)
    np.testing.assert_array_equal(off.node_states, opened.node_states)
    closed = run_direct(atr_plant, atr_design, steps, seed)
    half = run_direct(atr_plant, atr_design, steps, seed, faults=(Fault("gain", (), 0.2, 1.0),))
    np.testing.assert_array_equal(half.us, closed.us)  # gain 1: no change

"""The direct-call loop (blade_loop.direct.run_direct) on the ATR: deterministic, stable, the
closed loop below the open loop of the same seed. That the node set reproduces it bit for
bit: tests/nodes."""

from __future__ import annotations

import numpy as np
import pytest

from blade_loop.direct import run_direct
from blade_model.control import Design, spillover
from blade_model.feedback import StabilityMonitor
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant

#: The sim loop's default noise (the plant node's parameter defaults).
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


def test_direct_loop_is_deterministic_and_stable(atr_plant: Plant,
                                                 atr_design_zs008: Design) -> None:
    des = atr_design_zs008
    nz = NoiseSpec(0.01, 50.0, None, (1, 2, 3), 10.0, 1e-3)
    a = run_direct(atr_plant, des, 600, seed=7, noise=nz)
    b = run_direct(atr_plant, des, 600, seed=7, noise=nz)
    np.testing.assert_array_equal(a.us, b.us)
    assert spillover(des, atr_plant).stable
    late = np.abs(a.node_states[-200:]).max()
    assert np.isfinite(late)
    opened = run_direct(atr_plant, des, 600, seed=7, noise=nz, open_loop=True)
    assert np.linalg.norm(opened.rms_node()["M"]) > 1.5 * np.linalg.norm(a.rms_node()["M"])


@pytest.mark.slow
def test_default_loop_is_no_worse_than_open_loop(atr_design_default: Design,
                                                 atr_plant: Plant) -> None:
    """60 s on the full plant at ζs = 0 with the default design (the loop the in-process and
    multi-process nodes run, bit for bit): every node-6 RMS at or below the open loop's, no
    clamp, no monitor trip.

    In the default run: the first 10 s below, and the RMS ratios over 1 s in
    tests/nodes/test_inprocess.py::test_closed_loop_lowers_node6_rms."""
    for seed in (0, 1):
        mon = StabilityMonitor()
        closed = run_direct(atr_plant, atr_design_default, 60_000, seed, noise=NOISE, monitor=mon)
        opened = run_direct(atr_plant, atr_design_default, 60_000, seed, noise=NOISE,
                            open_loop=True)
        c, o = closed.rms_node(), opened.rms_node()
        for k in c:
            assert np.linalg.norm(c[k]) <= np.linalg.norm(o[k]), (seed, k)
        assert closed.clamp_count == 0
        assert mon.trips == 0
        assert mon.max_ratio < 3.0


def test_default_loop_first_10s_has_no_clamp_and_no_monitor_trip(
        atr_design_default: Design, atr_plant: Plant) -> None:
    """The first 10 s of the 60 s runs above (same seeds): no clamp, no monitor trip, the
    monitor's window ratio below 3. These bounds carry over exactly: run_direct draws its
    noise step by step from the seed's generator and the monitor is causal, so a 10 s run is
    the 60 s run's first 10 s (checked here on its first second), and a count or a maximum
    over a prefix is at most the whole run's.

    Closed below open loop is no such bound (the RMS over a prefix is not the whole run's),
    so it is not asserted here."""
    head = run_direct(atr_plant, atr_design_default, 1000, 0, noise=NOISE,
                      monitor=StabilityMonitor())
    for seed in (0, 1):
        mon = StabilityMonitor()
        closed = run_direct(atr_plant, atr_design_default, 10_000, seed, noise=NOISE,
                            monitor=mon)
        if seed == 0:
            np.testing.assert_array_equal(closed.us[:1000], head.us)
            np.testing.assert_array_equal(closed.ua_dot[:1000], head.ua_dot)
        assert closed.clamp_count == 0
        assert mon.trips == 0
        assert mon.max_ratio < 3.0

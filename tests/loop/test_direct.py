"""The direct-call loop (blade_loop.direct.run_direct) on the ATR: deterministic, stable, the
closed loop below the open loop of the same seed. That the node set reproduces it bit for
bit: tests/nodes."""

from __future__ import annotations

import numpy as np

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


def test_default_loop_is_no_worse_than_open_loop(atr_design_default: Design,
                                                 atr_plant: Plant) -> None:
    """60 s on the full plant at ζs = 0 with the default design (the loop the in-process and
    multi-process nodes run, bit for bit): every node-6 RMS at or below the open loop's, no
    clamp, no monitor trip."""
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

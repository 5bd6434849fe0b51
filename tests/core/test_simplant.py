"""The loop's numerics without transport: plant ZOH, limits, watchdog, estimator, delay."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from blade_loop.direct import run_direct
from blade_model.control import Design, spillover
from blade_model.feedback import KalmanEstimator, LqrController, Watchdog
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.simplant import SimulatedLinearPlant, simulated_plant

QUIET = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)


def test_plant_is_the_exact_zoh_of_the_modal_model(atr_plant: Plant) -> None:
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0)
    model = atr_plant.modal_model(None, structural_damping=0.008)
    ref = ss.cont2discrete((model.system.A, model.system.B, model.system.C, 0.0), 1e-3,
                           method="zoh")
    np.testing.assert_allclose(sim.Ad, ref[0], atol=1e-9)
    np.testing.assert_allclose(sim.Bd, ref[1], atol=1e-9 * np.abs(ref[1]).max())


def test_reduced_plant_is_the_design_model(atr_plant: Plant, atr_design_zs008: Design) -> None:
    """plant:=reduced keeps the design's 13 modes: its ZOH matrices are the design model's
    (control.design discretizes the same modal form independently), the full plant has all
    72; an unknown kind is refused by name."""
    des = atr_design_zs008
    red = simulated_plant("reduced", atr_plant, des.params, 0.008, QUIET, 0)
    full = simulated_plant("linear", atr_plant, des.params, 0.008, QUIET, 0)
    assert isinstance(red, SimulatedLinearPlant)
    assert isinstance(full, SimulatedLinearPlant)
    assert red.n_modal == 2 * des.params.modes
    assert full.n_modal == 2 * 72
    np.testing.assert_allclose(red.Ad, des.Ad, atol=1e-9)
    na = des.Bd.shape[1]  # the plant also has the disturbance inputs after u̇a
    np.testing.assert_allclose(red.Bd[:, :na], des.Bd, atol=1e-9 * np.abs(des.Bd).max())
    np.testing.assert_allclose(red.C, des.C, atol=1e-12 * np.abs(des.C).max())
    with pytest.raises(ValueError, match="plant kind 'modal'"):
        simulated_plant("modal", atr_plant, des.params, 0.008, QUIET, 0)


def test_voltage_clamp_is_exact_and_counted(atr_plant: Plant) -> None:
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.0, QUIET, seed=0)
    rate = np.full(24, 1e6)  # 1000 V per period
    sim.advance(rate, np.zeros((12, 6)))
    assert sim.clamp_count == 0
    np.testing.assert_allclose(sim.ua, 1000.0)
    applied = sim.advance(rate, np.zeros((12, 6)))
    np.testing.assert_allclose(sim.ua, 1500.0)
    np.testing.assert_allclose(applied, 5e5)
    assert sim.clamp_count == 24


def test_plant_slew_limit_applies_whatever_the_sender(atr_plant: Plant) -> None:
    """The amplifiers' slew limit at the plant (1e6 V/s, 1 ms periods): 0 -> +1500 V in one
    step becomes +1000 V; +1000 -> -1500 V becomes 0 V; each limited channel-step counted,
    before the voltage clamp (which then has nothing to do)."""
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.0, QUIET, seed=0)
    sim.rate_max = 1e6
    sim.advance(np.full(24, 1.5e6), np.zeros((12, 6)))  # asks for +1500 V in 1 ms
    np.testing.assert_allclose(sim.ua, 1000.0)
    assert sim.slew_count == 24
    applied = sim.advance(np.full(24, -2.5e6), np.zeros((12, 6)))  # asks for -1500 V
    np.testing.assert_allclose(applied, -1e6)
    np.testing.assert_allclose(sim.ua, 0.0, atol=1e-9)
    assert sim.slew_count == 48
    assert sim.clamp_count == 0
    sim.advance(np.full(24, 5e5), np.zeros((12, 6)))  # within the limit: untouched
    np.testing.assert_allclose(sim.ua, 500.0)
    assert sim.slew_count == 48


def test_controller_limits_and_watchdog() -> None:
    k = np.eye(2)
    ctl = LqrController(k, 1e-3, v_max=10.0, rate_max=5000.0)
    out = ctl.command(np.array([-1e5, 1e5]))
    np.testing.assert_allclose(out, [5000.0, -5000.0])
    assert ctl.rate_limited == 2
    for _ in range(5):
        ctl.command(np.array([-1e5, 1e5]))
    np.testing.assert_allclose(ctl.ua, [10.0, -10.0])  # voltage limit
    assert ctl.voltage_limited > 0
    wd = Watchdog(periods=3, hold_periods=2, decay_rate=1000.0)
    ctl.watchdog = wd
    assert not wd.check(10, 9)
    assert not wd.check(12, 9)
    assert wd.check(13, 9)  # more than 3 periods without an estimate
    outs = [ctl.fallback() for _ in range(3)]  # hold ...
    np.testing.assert_allclose(outs[0], 0.0)
    ctl.watchdog.since_trip = 3
    dec = ctl.fallback()  # ... then decay towards 0 V at 1000 V/s
    np.testing.assert_allclose(dec, [-1000.0, 1000.0])
    assert not wd.check(14, 14)  # recovers
    assert wd.trips == 1


def test_estimator_tracks_the_reduced_model(atr_design_zs008: Design) -> None:
    """On the design model itself (no truncation), the modal estimate converges to the state.

    ua starts at 0 V, as in every run: it is the integral of the commands, which the
    estimator knows (its estimate is corrected by the sensors only slowly, by design).
    """
    des = atr_design_zs008
    rng = np.random.default_rng(3)
    x = rng.normal(size=des.n_x) * 1e-3
    x[2 * des.kept.eigenvalues.shape[0]:] = 0.0
    est = KalmanEstimator.from_design(des)
    u = np.zeros(24)
    err0 = None
    for _ in range(400):
        est.step(des.C @ x, u)
        err = np.linalg.norm((est.x - x)[:26]) / np.linalg.norm(x[:26])
        err0 = err if err0 is None else err0
        x = des.Ad @ x + des.Bd @ u
    assert err < 1e-2 * err0
    assert np.isfinite(est.covariance_trace)
    est.step(None, u)
    assert est.predict_only == 1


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


def test_delay_aware_design_keeps_damping(atr_plant: Plant,
                                          atr_design_d1_zs008: Design) -> None:
    d1 = atr_design_d1_zs008
    assert d1.K.shape == (24, d1.n_x + 24)
    others = np.delete(d1.closed_loop_damping, d1.kept.classes.index("bf1"))
    assert others.min() >= 0.04
    assert spillover(d1, atr_plant).stable

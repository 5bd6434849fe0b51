"""The feedback at run time (blade_model.feedback): the LQR's limits, the watchdog and its
safe state, the Kalman estimator on the design model, the stability monitor (trips on an
unstable loop before saturation, re-learns after a reset)."""

from __future__ import annotations

import numpy as np

from blade_loop.direct import run_direct
from blade_model.control import Design
from blade_model.feedback import KalmanEstimator, LqrController, StabilityMonitor, Watchdog
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant

#: The sim loop's default noise (the plant node's parameter defaults).
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)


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


def test_monitor_trips_before_saturation_and_before_3x_the_open_loop(
        atr_design_paper: Design, atr_plant: Plant) -> None:
    """The paper's controller on the full plant at ζs = 0 (an unstable loop): the monitor
    trips to the safe state before ua reaches its limit and while the loads are still below
    3x the open-loop RMS of the same seed; without the monitor the loop diverges."""
    paper = atr_design_paper
    steps = 8000
    for seed in (0, 1):
        mon = StabilityMonitor()
        res = run_direct(atr_plant, paper, steps, seed, noise=NOISE, monitor=mon)
        opened = run_direct(atr_plant, paper, steps, seed, noise=NOISE, open_loop=True)
        k = mon.trip_step
        assert k is not None
        assert k < 4000
        assert np.abs(res.ua[:k]).max() < 0.5 * 1500.0
        x, xo = res.node_states[:k, 0], opened.node_states[:, 0]
        for sl in (slice(0, 3), slice(3, 6)):  # |F|, |M| over the last 100 ms before the trip
            window = np.sqrt(np.mean(np.sum(x[-100:, sl] ** 2, axis=1)))
            ref = np.sqrt(np.mean(np.sum(xo[:, sl] ** 2, axis=1)))
            assert window < 3.0 * ref
        assert np.all(res.ua_dot[k + 1:k + 40] == 0.0)  # safe state: zero rate, then decay
    off = run_direct(atr_plant, paper, steps, 0, noise=NOISE, monitor=StabilityMonitor(ratio=1e12))
    assert off.clamp_count > 0  # what the monitor prevents: the actuators saturate


def test_monitor_reset_relearns() -> None:
    mon = StabilityMonitor(window=10, warmup=2, hold=1, ratio=4.0)
    k = 0
    for _ in range(40):
        assert not mon.update(k, 1.0)
        k += 1
    while not mon.update(k, 10.0):
        k += 1
    assert mon.tripped
    assert mon.trips == 1
    assert mon.trip_step == k
    assert mon.update(k + 1, 1.0)  # stays tripped
    mon.reset()
    for j in range(30):
        assert not mon.update(k + 2 + j, 10.0)  # the new level is the new reference
    assert mon.trips == 1

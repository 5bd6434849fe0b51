"""The dither's part of the node loads: `blade_model.sampled_loop.dither_rms` (periodic steady
state, exact in the frequency domain) against time-domain simulations of the same loop.

- the sampled loop's dither input ``G_d`` is how `run_direct` commands the dither (closed loop
  with d = 0 and d = 1, open loop; 100 V RMS, inside the rate limit): node states equal to
  rounding;
- over a run from rest (``steps``) `dither_rms` is that run's RMS, to 1e-9;
- on a short-period dither (4096 samples) `dither_rms` equals the exact periodic steady state
  computed in the time domain (the initial state that repeats after one period), to 1e-6;
- the ATR case at the default period (65536): a 20 000-step `run_direct` from rest, noise off,
  lands within 5 % of it (the run covers 30 % of a period and starts with a transient: both
  move the RMS by a few per cent, measured 0.3-2 %; at 300 V the controller's 1e6 V/s rate
  limit also clips 0.1 % of the channel-steps, which moves it by < 0.1 %: the from-rest
  figure is within 0.5 %).
"""

from __future__ import annotations

import numpy as np
import pytest

from blade_loop.direct import LoopResult, run_direct
from blade_model.control import Design
from blade_model.dither import Dither, DitherSpec
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.sampled_loop import (
    combined_rms,
    dither_rms,
    loop_system,
    node_output_matrix,
    plant_model,
)

QUIET = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)
#: The exact checks: 100 V RMS keeps the commanded rate (dither + LQR) well inside the
#: controller's 1e6 V/s rate limit, so the loop is linear.
SPEC = DitherSpec(100.0, 8.0, 320.0)
#: The ATR case: 300 V RMS peaks at 1e6 V/s by itself, and the rate limit clips a few
#: channel-steps of the closed loop's commands (counted in the test; the same run at 100 V,
#: times 3, has the same node RMS to < 0.1 %).
ATR_SPEC = DitherSpec(300.0, 8.0, 320.0)
ZS = 0.008
ATR_STEPS = 20_000
RATE_MAX = 1.0e6  # run_direct's default


@pytest.fixture(scope="module")
def dither(atr_plant: Plant, atr_design_zs008: Design) -> Dither:
    """The dither `run_direct` builds for `SPEC` (default period)."""
    return Dither(SPEC, atr_plant.layout.n_actuators, atr_design_zs008.params.dt)


def _loop(des: Design, plant: Plant, closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, G_d, h) of the sampled loop and node 6."""
    pm = plant_model(plant, "linear", ZS, des.params.modes, des.filter)
    cl = loop_system(des if closed else None, pm, des.params.dt)
    h = np.zeros((12, cl.A.shape[0]))
    h[:, : pm.n_states] = node_output_matrix(plant, pm, 6)
    return cl.A, cl.G_d, h


def _simulate(a: np.ndarray, g: np.ndarray, h: np.ndarray, r: np.ndarray,
              s0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(y_k = h s_k for k < len(r), s_len(r)) of ``s_{k+1} = A s_k + G r_k``."""
    s = np.zeros(a.shape[0]) if s0 is None else s0.copy()
    y = np.empty((len(r), h.shape[0]))
    for k in range(len(r)):
        y[k] = h @ s
        s = a @ s + g @ r[k]
    return y, s


def _periodic_rms_time_domain(a: np.ndarray, g: np.ndarray, h: np.ndarray, r: np.ndarray,
                              integrators: bool) -> np.ndarray:
    """RMS over one period of the periodic steady state for the P-periodic zero-mean input r,
    in the time domain: the s_0 with s_P = s_0, ``(I − A^P) s_0 = s_P^rest`` (``integrators``:
    the open loop's ua make it singular, least squares), less the mean state over the period
    (then a fixed point of A: the zero-mean periodic solution, which the run from rest
    reaches)."""
    p, n = len(r), a.shape[0]
    _, s_rest = _simulate(a, g, h, r)
    lhs = np.eye(n) - np.linalg.matrix_power(a, p)
    s0 = np.linalg.lstsq(lhs, s_rest, rcond=None)[0] if integrators else \
        np.linalg.solve(lhs, s_rest)
    s, total = s0.copy(), np.zeros(n)
    for k in range(p):
        total += s
        s = a @ s + g @ r[k]
    s0 -= total / p
    y, s_end = _simulate(a, g, h, r, s0)
    assert np.abs(s_end - s0).max() < 1e-9 * np.abs(s0).max()  # periodic
    out: np.ndarray = np.sqrt(np.mean(y**2, axis=0))
    return out


def _check_from_rest(des: Design, plant: Plant, closed: bool, res: LoopResult,
                     dither: Dither) -> None:
    """`dither_rms(steps=n)` is the run's node-6 RMS (from rest, partial period)."""
    steps = res.node_states.shape[0]
    got = dither_rms(des if closed else None, plant, "linear", ZS, des.filter, dither,
                     des.params.dt, des.params.modes, steps=steps)
    meas = res.rms_node()
    err = max(float(np.abs(got[k] / meas[k] - 1).max()) for k in meas)
    print(f"{'closed' if closed else 'open'} loop, d = {des.params.delay_steps}, {steps} "
          f"steps from rest: dither_rms vs run_direct {err:.2g}")
    assert err < 1e-9


def test_the_sampled_loops_dither_input_is_how_run_direct_commands_it(
        atr_plant: Plant, atr_design_zs008: Design, dither: Dither) -> None:
    """``s_{k+1} = A s_k + G_d r_k`` with the dither rate r_k = (d_k − d_{k−1}) / dt gives
    run_direct's node-6 states, closed loop (the estimator knows the dither) and open loop
    (the rate alone); `dither_rms` over the run from rest is its RMS."""
    des = atr_design_zs008
    steps = 400
    r = np.array([dither.rate(k) for k in range(steps)])
    for closed in (True, False):
        res = run_direct(atr_plant, des, steps, 0, open_loop=not closed, noise=QUIET,
                         dither=SPEC)
        assert np.abs(res.ua_dot).max() < 0.5 * RATE_MAX  # linear
        ref = res.node_states[:, 0]
        y, _ = _simulate(*_loop(des, atr_plant, closed), r)
        err = np.abs(y - ref).max(axis=0) / np.abs(ref).max(axis=0).max()
        print(f"{'closed' if closed else 'open'} loop: largest difference {err.max():.2g} "
              "of the largest node value")
        assert err.max() < 1e-9
        _check_from_rest(des, atr_plant, closed, res, dither)


def test_the_dither_input_with_a_loop_delay(atr_plant: Plant, atr_design_d1_zs008: Design,
                                            dither: Dither) -> None:
    """A loop delay d = 1: the dither rate enters the register with the command (the
    identity there) and reaches plant and estimator a period later, as run_direct's
    in-flight command."""
    d1 = atr_design_d1_zs008
    steps = 300
    res = run_direct(atr_plant, d1, steps, 0, noise=QUIET, dither=SPEC)
    assert np.abs(res.ua_dot).max() < 0.5 * RATE_MAX
    r = np.array([dither.rate(k) for k in range(steps)])
    y, _ = _simulate(*_loop(d1, atr_plant, True), r)
    ref = res.node_states[:, 0]
    assert np.abs(y - ref).max() < 1e-9 * np.abs(ref).max()
    _check_from_rest(d1, atr_plant, True, res, dither)
    # and the periodic steady state with the delay (short period)
    short = Dither(SPEC, atr_plant.layout.n_actuators, d1.params.dt, period=4096)
    _check_periodic(d1, atr_plant, short, closed=True)


def _check_periodic(des: Design, plant: Plant, short: Dither, closed: bool) -> None:
    a, g, h = _loop(des, plant, closed)
    rate = (short.table - np.roll(short.table, 1, axis=0)) / short.dt  # periodic d_{k-1}
    ref = _periodic_rms_time_domain(a, g, h, rate, integrators=not closed)
    got = dither_rms(des if closed else None, plant, "linear", ZS, des.filter, short,
                     des.params.dt, des.params.modes)
    flat = np.concatenate([got[k] for k in ("F", "M", "V", "Omega")])
    assert ref.min() > 0
    err = np.abs(flat / ref - 1)
    print(f"{'closed' if closed else 'open'} loop, d = {des.params.delay_steps}: "
          f"largest relative difference {err.max():.2g}")
    assert err.max() < 1e-6


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "open"])
def test_dither_rms_is_the_periodic_steady_state(atr_plant: Plant, atr_design_zs008: Design,
                                                 closed: bool) -> None:
    """A 4096-sample period of the same spec: `dither_rms` (frequency domain) equals the
    time-domain periodic steady state to 1e-6 (measured ~1e-10)."""
    short = Dither(SPEC, atr_plant.layout.n_actuators, atr_design_zs008.params.dt, period=4096)
    _check_periodic(atr_design_zs008, atr_plant, short, closed)


# slow since the default run's 6 min budget; covered there by
# test_the_sampled_loops_dither_input_is_how_run_direct_commands_it
@pytest.mark.slow
def test_atr_run_from_rest_is_near_the_periodic_prediction(atr_plant: Plant,
                                                           atr_design_zs008: Design) -> None:
    """300 V RMS, 8-320 Hz, default period: the 20 000-step run's node-6 RMS is within 5 % of
    the periodic steady state's (loose: the run is 30 % of a period, from rest, and the rate
    limit clips a few commands), and within 0.5 % of the from-rest figure (the clipping
    only)."""
    des = atr_design_zs008
    run = run_direct(atr_plant, des, ATR_STEPS, 0, noise=QUIET, dither=ATR_SPEC)
    dth = Dither(ATR_SPEC, atr_plant.layout.n_actuators, des.params.dt)  # the run's
    pred = dither_rms(des, atr_plant, "linear", ZS, des.filter, dth, des.params.dt,
                      des.params.modes)
    rest = dither_rms(des, atr_plant, "linear", ZS, des.filter, dth, des.params.dt,
                      des.params.modes, steps=ATR_STEPS)
    meas = run.rms_node()
    assert run.clamp_count == 0
    clipped = int((np.abs(run.ua_dot) >= RATE_MAX * (1 - 1e-12)).sum())
    print(f"rate-limited channel-steps: {clipped} of {run.ua_dot.size}")
    assert clipped < 5e-3 * run.ua_dot.size  # measured 464 of 480 000
    for key in ("F", "M", "V", "Omega"):
        p, m = float(np.linalg.norm(pred[key])), float(np.linalg.norm(meas[key]))
        f = float(np.linalg.norm(rest[key]))
        print(f"{key}: periodic {p:.5g}, from rest {f:.5g}, simulated {m:.5g} "
              f"({100 * (m / p - 1):+.2f} %, {100 * (m / f - 1):+.3f} %)")
        assert m == pytest.approx(p, rel=0.05), key
        assert m == pytest.approx(f, rel=0.005), key


def test_noise_and_dither_add_in_quadrature() -> None:
    a = {"F": np.array([3.0, 0.0, 1.0])}
    b = {"F": np.array([4.0, 2.0, 0.0])}
    np.testing.assert_allclose(combined_rms(a, b)["F"], [5.0, 2.0, 1.0])

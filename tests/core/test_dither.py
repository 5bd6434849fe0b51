"""The dither (:mod:`blade_model.dither`) and the controller that adds it: the multisine's
spectrum, RMS and crest factor against its definition, the voltage it adds (the open loop's
ua is the dither exactly), and no dither in the safe state."""

from __future__ import annotations

import numpy as np
import pytest

from blade_loop.direct import run_direct
from blade_model.control import Design
from blade_model.dither import Dither, DitherSpec, check, parse_dither
from blade_model.feedback import LqrController, Watchdog, safe_rate
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant

DT = 1e-3


@pytest.mark.parametrize("tilt", [0.0, 0.4])
def test_multisine_spectrum_rms_and_crest(tilt: float) -> None:
    """Lines only in the band, amplitudes (f/f_lo)^-tilt, RMS = amplitude on the dithered
    channels, zero on the others, crest factor < 2 and the rate's < 2.6 (random phases
    alone: ~5)."""
    spec = DitherSpec(100.0, 8.0, 320.0, seed=3, channels=(0, 2, 5), tilt=tilt)
    d = Dither(spec, 6, DT, period=8192)
    f = np.fft.rfftfreq(8192, DT)
    spec_lines = np.abs(np.fft.rfft(d.table, axis=0))
    inside = (f >= 8.0) & (f <= 320.0)
    for c in (0, 2, 5):
        mag = spec_lines[:, c]
        assert np.max(mag[~inside]) < 1e-9 * np.max(mag)
        want = (f[inside] / f[inside][0]) ** (-tilt)
        np.testing.assert_allclose(mag[inside] / mag[inside][0], want, rtol=1e-9)
        assert np.sqrt(np.mean(d.table[:, c] ** 2)) == pytest.approx(100.0, rel=1e-12)
        assert np.max(np.abs(d.table[:, c])) < 2.0 * 100.0
        rate = np.diff(d.table[:, c])
        assert np.max(np.abs(rate)) < 2.6 * np.std(rate)
    assert not np.any(d.table[:, [1, 3, 4]])
    c01 = np.corrcoef(d.table[:, 0], d.table[:, 2])[0, 1]
    assert abs(c01) < 0.05  # independent phases: uncorrelated channels


def test_voltage_rate_and_period() -> None:
    d = Dither(DitherSpec(50.0, seed=1), 4, DT, period=1024)
    assert not np.any(d.voltage(-1))
    np.testing.assert_array_equal(d.voltage(5), d.voltage(5 + 1024))
    np.testing.assert_allclose(d.rate(7) * DT, d.voltage(7) - d.voltage(6), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.rate(0) * DT, d.voltage(0))
    np.testing.assert_array_equal(d.voltages(2050)[1030], d.voltage(1030))


def test_bad_specs_name_the_field() -> None:
    with pytest.raises(ValueError, match="AMP@LO-HI/TILT"):
        parse_dither("50@10")
    with pytest.raises(ValueError, match="amplitude"):
        check(DitherSpec(-1.0))
    with pytest.raises(ValueError, match="band"):
        check(DitherSpec(1.0, 300.0, 100.0))
    with pytest.raises(ValueError, match="Nyquist"):
        check(DitherSpec(1.0, 600.0), DT)
    with pytest.raises(ValueError, match="channels"):
        check(DitherSpec(1.0, channels=(7,)), DT, 4)
    assert parse_dither("350@8-320/0.4") == DitherSpec(350.0, 8.0, 320.0, tilt=0.4)
    assert not DitherSpec().on


def test_controller_adds_the_dither_voltage_and_none_in_the_safe_state() -> None:
    """Command k adds the rate that takes the added voltage from d_{k-1} to d_k: over the
    steps the controller's ua is the undithered ua plus d_k; a fallback adds none, forgets
    the dither, and the next command adds d_k in one step."""
    rng = np.random.default_rng(0)
    gain = rng.normal(size=(3, 5))
    dith = Dither(DitherSpec(20.0, seed=2), 3, DT, period=512)
    plain = LqrController(gain, DT, 1e4, 1e9)
    dithered = LqrController(gain, DT, 1e4, 1e9, dither=dith)
    for k in range(40):
        x = rng.normal(size=5)
        plain.command(x)
        dithered.command(x, k)
        np.testing.assert_allclose(dithered.ua - plain.ua, dith.voltage(k), atol=1e-9)
        np.testing.assert_array_equal(dithered.dither_voltage, dith.voltage(k))
    ua = dithered.ua.copy()
    rate = dithered.fallback(since=0)
    np.testing.assert_array_equal(rate, safe_rate(ua, 0, Watchdog(), DT))
    assert not np.any(dithered.dither_voltage)
    assert not np.any(dithered.dither_rate)
    before = dithered.ua.copy()
    x = rng.normal(size=5)
    r = dithered.command(x, 41)
    np.testing.assert_allclose(r, -gain @ x + dith.voltage(41) / DT)
    np.testing.assert_allclose(dithered.ua, before + DT * r)


def test_open_loop_ua_is_the_dither(atr_plant: Plant, atr_design_zs008: Design) -> None:
    """Open loop, no noise: the only command is the dither's rate, so the actuator voltage
    at step k + 1 is d_k exactly; the recorded dither is the generator's table."""
    spec = DitherSpec(100.0, 8.0, 320.0, seed=4)
    quiet = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)
    res = run_direct(atr_plant, atr_design_zs008, 300, 1, open_loop=True, noise=quiet, dither=spec)
    assert res.dither is not None
    table = Dither(spec, atr_plant.layout.n_actuators, atr_design_zs008.params.dt).voltages(300)
    np.testing.assert_array_equal(res.dither, table)
    np.testing.assert_allclose(res.ua[1:], table[:-1], atol=1e-9)
    assert res.clamp_count == 0

"""The anti-aliasing filter: its spelling, its frequency response against the Butterworth
closed form, and the simulated plants that carry it (checked against an augmentation built
here independently and discretized by scipy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ss

from blade_model.blade import load_blade
from blade_model.errors import BladeFileError
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.sensorchain import AntiAliasFilter, parse_filter
from blade_model.simplant import SimulatedLinearPlant, SimulatedNonlinearPlant

QUIET = NoiseSpec(0.0, None, None, (0, 1, 2, 3, 4, 5), 0.0, 0.0)


@pytest.mark.parametrize("order", range(1, 9))
def test_realization_is_scipys_bit_for_bit(order: int) -> None:
    """The filter's own state space equals scipy.signal's Butterworth zpk → ss exactly, so a
    node that no longer imports scipy.signal simulates the same numbers as before."""
    for corner in (1.0, 37.5, 300.0, 1e3 / 3, 450.0):
        a, b, c = AntiAliasFilter(order, corner).single_channel()
        z, p, k = ss.butter(order, 2 * np.pi * corner, analog=True, output="zpk")
        ra, rb, rc, rd = ss.zpk2ss(z, p, k)
        assert np.array_equal(a, ra)
        assert np.array_equal(b, rb)
        assert np.array_equal(c, rc)
        assert not np.any(rd)


def test_spelling() -> None:
    assert parse_filter("none") is None
    assert parse_filter("Butterworth:2:200") == AntiAliasFilter(2, 200.0)
    assert AntiAliasFilter(4, 312.5).spec == "butterworth:4:312.5"
    for bad in ("bessel:2:200", "butterworth:2", "butterworth:0:200", "butterworth:2:-5", ""):
        with pytest.raises(ValueError, match="butterworth:ORDER:CORNER_HZ"):
            parse_filter(bad, "--sensor-filter")


@pytest.mark.parametrize("order", [1, 2, 4])
def test_gain_is_the_butterworth_closed_form(order: int) -> None:
    """|H(j2πf)| = 1 / sqrt(1 + (f/fc)^(2n)): unity at DC, 1/√2 at the corner."""
    filt = AntiAliasFilter(order, 200.0)
    f = np.array([0.0, 50.0, 200.0, 451.0, 815.0])
    np.testing.assert_allclose(filt.gain(f), 1 / np.sqrt(1 + (f / 200.0) ** (2 * order)),
                               rtol=1e-9)


def test_blade_file_key(tmp_path: Path) -> None:
    assert load_blade("atr").sensors is not None
    text = (Path(__file__).resolve().parents[2] / "blade_model" / "blades" / "atr.yaml"
            ).read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("anti_alias: butterworth:2:200", "anti_alias: lowpass"))
    with pytest.raises(BladeFileError, match=r"bad.yaml: key 'sensors.anti_alias'"):
        load_blade(str(bad))


def test_linear_plant_with_filter_is_the_zoh_of_the_augmented_system(atr_plant: Plant) -> None:
    """Plant + filter built here by hand (every channel's 2nd-order Butterworth driven by the
    plant's sensor output), discretized by scipy: the simulated plant steps exactly so."""
    filt = AntiAliasFilter(2, 200.0)
    sim = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0, sensor_filter=filt)
    model = atr_plant.modal_model(None, structural_damping=0.008)
    a, b, c = model.system.A, model.system.B, model.system.C
    num, den = ss.butter(2, 2 * np.pi * 200.0, analog=True)
    fa, fb, fc, _ = ss.tf2ss(num, den)
    n, ns = a.shape[0], c.shape[0]
    aa = np.zeros((n + 2 * ns, n + 2 * ns))
    aa[:n, :n] = a
    ba = np.zeros((n + 2 * ns, b.shape[1]))
    ba[:n] = b
    ca = np.zeros((ns, n + 2 * ns))
    for i in range(ns):
        j = n + 2 * i
        aa[j:j + 2, j:j + 2] = fa
        aa[j:j + 2, :n] = fb @ c[i:i + 1]
        ca[i, j:j + 2] = fc[0]
    ad, bd, cd, _, _ = ss.cont2discrete((aa, ba, ca, np.zeros((ns, ba.shape[1]))), 1e-3,
                                        method="zoh")
    rng = np.random.default_rng(3)
    x = np.zeros(aa.shape[0])
    for _ in range(40):
        u = np.concatenate([rng.normal(0, 1e3, 24), rng.normal(0, 1.0, b.shape[1] - 24)])
        np.testing.assert_allclose(sim.measure(), cd @ x, rtol=1e-7, atol=1e-12)
        sim.advance(u[:24], u[24:].reshape(-1, 6))
        x = ad @ x + bd @ u
    np.testing.assert_allclose(sim.ua, x[n - 24:n], rtol=1e-9)  # ua: the plant's own states


def test_nonlinear_plant_filters_like_the_linear_one(atr_plant: Plant) -> None:
    """A small actuator ramp: the nonlinear plant's filtered sensors follow the linear
    plant's (first-order hold of the resolved signal vs the exact augmented ZOH)."""
    filt = AntiAliasFilter(2, 200.0)
    lin = SimulatedLinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0, sensor_filter=filt)
    non = SimulatedNonlinearPlant(atr_plant, 1e-3, 0.008, QUIET, seed=0, sensor_filter=filt)
    rate = np.zeros(24)
    rate[0] = 2000.0  # V/s on one channel: 2 V per step, 60 V after 30 steps
    w = np.zeros((atr_plant.disc.n_elements, 6))
    for _ in range(30):
        lin.advance(rate, w)
        non.advance(rate, w)
    a, b = lin.measure(), non.measure()
    assert np.abs(a).max() > 1e-4
    np.testing.assert_allclose(b, a, atol=0.02 * np.abs(a).max())

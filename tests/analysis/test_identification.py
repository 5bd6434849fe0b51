"""Identification on known linear systems (the frequencies within 0.5 %, the damping ratios
within 10 % input–output and 20 % output-only) and the numerical pieces."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from blade_analysis.errors import AnalysisError
from blade_analysis.identify import Settings, identify_io, identify_output_only
from blade_analysis.stabilization import (
    STABLE,
    IdentifiedMode,
    label_modes,
    mac,
    select_modes,
    stabilization,
)
from blade_analysis.subspace import correlations, era, lag_sums, moesp, moesp_gram, window_gram
from blade_analysis.synthetic import modal_truth, simulate

# Modes 12-250 Hz including ζ = 0.008 and 0.05: the range the identification must cover.
FREQ = (12.0, 31.0, 75.0, 140.0, 250.0)
ZETA = (0.008, 0.05, 0.02, 0.008, 0.05)
TRUTH = modal_truth(FREQ, ZETA, n_out=8, n_in=4, dt=1e-3, seed=0)
# IO: 4 measured white inputs, unmeasured process noise (10 % of the input), output noise
# 5 % of each output's RMS.
IO_SETTINGS = Settings(horizon=10, max_order=40)
OO_SETTINGS = Settings(ssi_max_order=40)


def _check(modes: list[IdentifiedMode], f_tol: float, z_tol: float) -> list[tuple[float, ...]]:
    """Match each true mode to the nearest identified one; return (f err, ζ err) rows."""
    f_id = np.array([m.frequency_hz for m in modes])
    out = []
    for f, z in zip(FREQ, ZETA, strict=True):
        j = int(np.argmin(np.abs(f_id - f)))
        m = modes[j]
        ef, ez = m.frequency_hz / f - 1, m.damping_ratio / z - 1
        out.append((f, m.frequency_hz, z, m.damping_ratio, ef, ez))
        assert abs(ef) < f_tol, f"mode {f} Hz identified at {m.frequency_hz:.4f} Hz"
        assert abs(ez) < z_tol, f"mode {f} Hz: ζ {m.damping_ratio:.5f} vs {z}"
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_io_identification_60s(seed: int) -> None:
    """Input–output, 60 s at 1 kHz: frequencies within 0.5 %, ζ within 10 %."""
    run = simulate(TRUTH, 60.0, seed=seed)
    res = identify_io(run.y, run.u, run.dt, IO_SETTINGS)
    rows = _check(res.modes, 0.005, 0.10)
    assert len(res.modes) == len(FREQ)  # no spurious physical mode
    for m in res.modes:
        assert np.isfinite(m.damping_ratio_std)
        assert m.damping_ratio_std > 0
    assert max(abs(r[5]) for r in rows) < 0.05  # in fact within 5 % on these seeds


def test_output_only_identification_300s() -> None:
    """Output-only, 300 s: frequencies within 0.5 %, ζ within 20 %."""
    run = simulate(TRUTH, 300.0, seed=11)
    res = identify_output_only(run.y, run.dt, OO_SETTINGS)
    _check(res.modes, 0.005, 0.20)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [12, 13, 14])
def test_output_only_identification_300s_more_seeds(seed: int) -> None:
    run = simulate(TRUTH, 300.0, seed=seed)
    _check(identify_output_only(run.y, run.dt, OO_SETTINGS).modes, 0.005, 0.20)


def test_standard_errors_cover_the_spread_over_records() -> None:
    """The segment standard error of ζ is of the size of the record-to-record scatter."""
    est, se = [], []
    for seed in (21, 22, 23, 24):
        run = simulate(TRUTH, 30.0, seed=seed)
        m = identify_io(run.y, run.u, run.dt, IO_SETTINGS).modes[0]
        est.append(m.damping_ratio)
        se.append(m.damping_ratio_std)
    scatter = float(np.std(est, ddof=1))
    assert 0.2 < float(np.mean(se)) / scatter < 5.0


def test_window_gram_is_exact() -> None:
    v = np.random.default_rng(0).normal(size=(300, 3))
    for t in (1, 4, 9):
        w = sliding_window_view(v, (t, 3))[:, 0].reshape(-1, 3 * t)
        np.testing.assert_allclose(window_gram(v, t), w.T @ w, atol=1e-10)
    s = lag_sums(v, 5, chunk=17)
    for tau in range(5):
        np.testing.assert_allclose(s[tau], v[tau:].T @ v[:300 - tau], atol=1e-10)


def test_noise_free_realizations_are_exact() -> None:
    """Without noise both realizations return the true poles."""
    run = simulate(TRUTH, 4.0, seed=3, process_noise=0.0, output_noise=0.0)
    sets = moesp(moesp_gram(run.y, run.u, 6), [10], run.dt)  # (ridge 1e-10 on the Gram)
    np.testing.assert_allclose(sets[0].frequency_hz, FREQ, rtol=1e-4)
    np.testing.assert_allclose(sets[0].damping_ratio, ZETA, rtol=2e-3)
    # impulse response → ERA (the SSI-COV realization step)
    imp = np.zeros((400, TRUTH.C.shape[0], TRUTH.B.shape[1]))
    x = TRUTH.B.copy()
    for k in range(400):
        imp[k] = TRUTH.C @ x
        x = TRUTH.A @ x
    s = era(imp, [10], TRUTH.dt, 40, 40)[0]
    np.testing.assert_allclose(s.frequency_hz, FREQ, rtol=1e-8)
    np.testing.assert_allclose(s.damping_ratio, ZETA, rtol=1e-6)


def test_stabilization_and_selection() -> None:
    run = simulate(TRUTH, 20.0, seed=5)
    sets = moesp(moesp_gram(run.y, run.u, 10), list(range(8, 41, 4)), run.dt)
    dg = stabilization(sets)
    assert all(st.shape == (len(s),) for s, st in zip(dg.sets, dg.status, strict=True))
    assert (dg.status[0] == 0).all()  # nothing to compare the first order with
    assert sum(int((st == STABLE).sum()) for st in dg.status) > 20
    modes = select_modes(dg, "io")
    assert [round(m.frequency_hz) for m in modes] == [12, 31, 75, 140, 250]
    assert "MAC > 0.98" in dg.criteria.describe()


def test_mac_and_labels() -> None:
    a = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], dtype=complex)
    np.testing.assert_allclose(mac(a, a * 1j), [[1.0, 0.25], [0.25, 1.0]])
    modes = [IdentifiedMode(10.2, 0.01, a[:, 1], 5, (1,), "io"),
             IdentifiedMode(9.9, 0.01, a[:, 0], 5, (1,), "io"),
             IdentifiedMode(30.0, 0.01, a[:, 0], 5, (1,), "io")]
    out = label_modes(modes, np.array([10.0, 10.1]), a, ("bf1", "bc1"))
    assert [m.label for m in out] == ["bc1", "bf1", None]  # shape decides, not order
    assert out[0].label_mac == pytest.approx(1.0)


def test_errors_name_the_problem() -> None:
    y = np.random.default_rng(0).normal(size=(500, 3))
    u = np.zeros((500, 2))
    with pytest.raises(AnalysisError, match="zero on every channel"):
        identify_io(y, u, 1e-3)
    with pytest.raises(AnalysisError, match="too few"):
        moesp_gram(y[:30], y[:30, :1], 10)
    with pytest.raises(AnalysisError, match="constant"):
        moesp_gram(np.ones((500, 2)), y[:, :1], 5)
    with pytest.raises(AnalysisError, match="too few"):
        correlations(y[:50], 40)

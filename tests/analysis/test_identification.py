"""Identification on known linear systems (the frequencies within 0.5 %, the damping ratios
within 10 % input–output and 20 % output-only), the calibration of the output-only
jackknife (±2σ coverage in a small Monte-Carlo), the numerical pieces, and (slow) the
issue's acceptance 2 on the ATR loop: 60 s closed- and open-loop records of three held-out
seeds identified from the sensor voltages alone."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from blade_analysis.errors import AnalysisError
from blade_analysis.identify import (
    DEFAULT_BANDS,
    Settings,
    band_plan,
    identify_io,
    identify_output_only,
)
from blade_analysis.predict import predictions
from blade_analysis.stabilization import (
    STABLE,
    IdentifiedMode,
    label_modes,
    mac,
    select_modes,
    stabilization,
)
from blade_analysis.subspace import (
    correlations,
    era,
    lag_sums,
    lowpass_decimate,
    moesp,
    moesp_gram,
    select_references,
    window_gram,
)
from blade_analysis.synthetic import modal_truth, simulate
from blade_model.closed_loop import run_direct
from blade_model.control import Design
from blade_model.plant import Plant

from .conftest import NOISE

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
    out: list[tuple[float, ...]] = []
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


# --- output-only: bands, decimation, references, jackknife calibration -------------------

#: Two modes in one band (4 outputs): the small Monte-Carlo of the jackknife's coverage.
MC_FREQ, MC_ZETA = (20.0, 47.0), (0.02, 0.01)
MC_TRUTH = modal_truth(MC_FREQ, MC_ZETA, n_out=4, n_in=2, dt=1e-3, seed=4)
MC_SETTINGS = Settings(ssi_bands=((10.0, 60.0),), ssi_max_order=40)


def test_band_plan_of_the_atr_bands() -> None:
    """Low band decimated 6× (anti-alias corner 1.25 f_hi), middle 2×, top at full rate;
    block rows from 1.5 periods of the band's lowest frequency."""
    st = Settings()
    plans = [band_plan(lo, min(hi, 450.0), 1e-3, st) for lo, hi in DEFAULT_BANDS]
    assert [p.decimation for p in plans] == [6, 2, 1]
    assert plans[0].cutoff_hz == pytest.approx(56.25)
    assert plans[2].cutoff_hz == 0.0
    assert [p.rows for p in plans] == [25, 17, 12]
    # the Hankel matrix of the low band spans > 3 periods of a 12 Hz mode
    assert (2 * plans[0].rows + 1) * plans[0].dt * 12.0 > 3.0


def test_filtered_decimated_impulse_response_keeps_the_poles() -> None:
    """Causal low-pass + decimation adds the filter's poles and keeps the system's exactly
    (ERA of the decimated impulse response of the cascade)."""
    imp = np.zeros((6000, MC_TRUTH.C.shape[0]))
    x = MC_TRUTH.B[:, 0].copy()
    for k in range(1, imp.shape[0]):
        imp[k] = MC_TRUTH.C @ x
        x = MC_TRUTH.A @ x
    q = 4
    from scipy.signal import butter, sosfilt

    sos = butter(8, 75.0 / 500.0, output="sos")
    cascade = sosfilt(sos, imp, axis=0)  # impulse response of system × filter
    np.testing.assert_allclose(lowpass_decimate(imp, q, 75.0, 1e-3),
                               sosfilt(sos, imp - imp.mean(axis=0), axis=0)[::q], atol=1e-12)
    markov = cascade[q::q][:, :, None]  # y_{q j} = C' (A'^q)^(j-1) B'', j ≥ 1
    s = era(markov[:200], [12], q * 1e-3, 60, 60)[0]
    for f, z in zip(MC_FREQ, MC_ZETA, strict=True):
        j = int(np.argmin(np.abs(s.frequency_hz - f)))
        assert s.frequency_hz[j] == pytest.approx(f, rel=1e-6)
        assert s.damping_ratio[j] == pytest.approx(z, rel=1e-4)


def test_references_span_every_mode() -> None:
    """Channel 0 sees one mode, channel 1 the other, 2 and 3 copies of 0: two references
    are channel 1 and one of the copies, never two copies."""
    run = simulate(MC_TRUTH, 10.0, seed=3)
    rng = np.random.default_rng(0)
    y = np.column_stack([run.y[:, 0], run.y[:, 1], 2 * run.y[:, 0], -run.y[:, 0]])
    y = y + 1e-3 * rng.normal(size=y.shape)
    refs = select_references(correlations(y, 20), 2)
    assert 1 in refs
    assert len(refs) == 2


def test_output_only_jackknife_covers_the_truth() -> None:
    """20 synthetic 60 s records: both modes found, RMS error of f < 0.5 % and of ζ < 25 %,
    and the jackknife ±2σ interval contains the true f and ζ in ≥ 80 % of the (mode,
    record) pairs (calibration; bench/bench_identification_mc.py does the same on the ATR
    loop). On these seeds: coverage 0.95–1.0, the z-scores' spread ≈ 0.75 (σ slightly
    conservative)."""
    cov_f, cov_z, ef, ez = [], [], [], []
    for seed in range(20):
        run = simulate(MC_TRUTH, 60.0, seed=500 + seed)
        res = identify_output_only(run.y, run.dt, MC_SETTINGS)
        f_id = np.array([m.frequency_hz for m in res.modes])
        for f, z in zip(MC_FREQ, MC_ZETA, strict=True):
            m = res.modes[int(np.argmin(np.abs(f_id - f)))]
            assert abs(m.frequency_hz / f - 1) < 0.01, f"seed {seed}: {f} Hz not found"
            assert np.isfinite(m.damping_ratio_std)
            cov_f.append(abs(m.frequency_hz - f) <= 2 * m.frequency_std_hz)
            cov_z.append(abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std)
            ef.append(m.frequency_hz / f - 1)
            ez.append(m.damping_ratio / z - 1)
    assert np.sqrt(np.mean(np.square(ef))) < 0.005
    assert np.sqrt(np.mean(np.square(ez))) < 0.25
    assert np.mean(cov_f) >= 0.8, f"f coverage {np.mean(cov_f):.2f}"
    assert np.mean(cov_z) >= 0.8, f"ζ coverage {np.mean(cov_z):.2f}"


# --- acceptance 2 (slow): ATR loop, 60 s, held-out seeds, sensor voltages only ----------

#: Seeds not used in development (development: 1, 2 and the bench's 1000-1019).
HELD_OUT = (101, 202, 303)


def _acceptance(plant: Plant, des: Design, open_loop: bool) -> list[str]:
    """Identify 60 s records of the held-out seeds output-only; return the failures of the
    issue's acceptance 2 (every design mode, |Δf| ≤ 0.5 %, |Δζ| ≤ 10 % (bf1 15 %; open
    loop 15 %), ±2σ contains the truth in ≥ 80 % of the (mode, seed) pairs) and print the
    per-mode numbers."""
    pred = predictions(plant, des)
    fails: list[str] = []
    covered: list[bool] = []
    loop = "open" if open_loop else "closed"
    for seed in HELD_OUT:
        res = run_direct(plant, des, 60_000, seed, open_loop=open_loop, noise=NOISE)
        oo = identify_output_only(res.us, des.params.dt)
        ms = label_modes(oo.modes, pred.open_frequency_hz, pred.shapes, pred.classes,
                         exclude=[pred.alias_near(m.frequency_hz, m.damping_ratio) is not None
                                  for m in oo.modes])
        found = {m.label: m for m in ms if m.label is not None}
        for c in pred.closed_classes:
            if open_loop:
                f, z = pred.open_of(c)[0], pred.structural_damping
            else:
                cl = pred.closed_of(c)
                assert cl is not None
                f, z = pred.full_closed_near(cl[0], 0.01) or cl
            m = found.get(c)
            if m is None:
                fails.append(f"{loop} seed {seed} {c}: not identified")
                print(f"{loop} {seed} {c:6s} missing (truth {f:.3f} Hz, ζ {z:.4f})")
                covered.append(False)
                continue
            ef, ez = m.frequency_hz / f - 1, m.damping_ratio / z - 1
            ok = (abs(m.frequency_hz - f) <= 2 * m.frequency_std_hz
                  and abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std)
            covered.append(ok)
            print(f"{loop} {seed} {c:6s} f {m.frequency_hz:8.3f} ({100 * ef:+.2f} %) ζ "
                  f"{m.damping_ratio:.4f} vs {z:.4f} ({100 * ez:+.1f} %, σ "
                  f"{m.damping_ratio_std:.4f}) ±2σ covers: {ok}")
            z_tol = 0.15 if open_loop or c == "bf1" else 0.10
            if abs(ef) > 0.005:
                fails.append(f"{loop} seed {seed} {c}: Δf {100 * ef:+.2f} %")
            if abs(ez) > z_tol:
                fails.append(f"{loop} seed {seed} {c}: Δζ {100 * ez:+.1f} %")
    cov = float(np.mean(covered))
    print(f"{loop}: ±2σ covers the truth in {cov:.2f} of the (mode, seed) pairs")
    if cov < 0.8:
        fails.append(f"{loop}: coverage {cov:.2f} < 0.8")
    return fails


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 16 acceptance 2 is not met yet (closed loop: "
                   "bf1, bf2, bf3, bf5, ext1 not found; open loop: bf1, ext1): the bar stays "
                   "here, and this marker goes when the test passes")
@pytest.mark.parametrize("open_loop", [False, True], ids=["closed", "open"])
def test_acceptance_2_output_only_atr_60s(atr_plant: Plant, atr_design: Design,
                                          open_loop: bool) -> None:
    """Acceptance 2 of the issue, output-only from the sensor voltages (no w, no state)."""
    fails = _acceptance(atr_plant, atr_design, open_loop)
    assert not fails, f"{len(fails)} failures:\n" + "\n".join(fails)
